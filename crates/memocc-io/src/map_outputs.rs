//! Every file `memocc run --out DIR` writes about a map (docs/ARCHITECTURE.md section 7), each
//! written atomically: `occupancy.npy`, `semantic.npy`, `confidence.npy`, `map.ply`,
//! `topdown.png`, `slices.png`.

use std::path::{Path, PathBuf};

use memocc_core::{ClassList, GridSpec};

use crate::npy::write_npy;
use crate::ply::write_voxel_ply;
use crate::{pictures, write_atomic, Error, Result};

/// EmbodiedScan rows `(ix, iy, iz, label)` of the occupied voxels (labels 1..=254; K+1
/// marks "occupied, class unknown"), in grid order.
pub fn occupancy_rows(grid: &GridSpec, labels: &[u8]) -> Vec<[i64; 4]> {
    (0..labels.len())
        .filter(|&i| labels[i] != 0 && labels[i] != 255)
        .map(|i| {
            let [x, y, z] = grid.voxel_coords(i);
            [x as i64, y as i64, z as i64, labels[i] as i64]
        })
        .collect()
}

pub fn write_png(path: &Path, img: &image::RgbImage) -> Result<()> {
    write_atomic(path, |w| {
        img.write_to(w, image::ImageFormat::Png).map_err(std::io::Error::other)
    })
}

/// Write the map files into `dir` (created if missing); returns the paths written.
pub fn write_map_outputs(dir: &Path, grid: &GridSpec, labels: &[u8], confidence: &[f32], classes: &ClassList, title: &str) -> Result<Vec<PathBuf>> {
    let n = grid.voxel_count();
    if labels.len() != n || confidence.len() != n {
        return Err(Error::invalid(dir, format!("map has {} labels and {} confidences for {n} voxels", labels.len(), confidence.len())));
    }
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    let dims = grid.dims.map(|d| d as u64);
    let rows = occupancy_rows(grid, labels);
    let flat: Vec<i64> = rows.iter().flatten().copied().collect();
    let paths: Vec<PathBuf> = ["occupancy.npy", "semantic.npy", "confidence.npy", "map.ply", "topdown.png", "slices.png"].iter().map(|f| dir.join(f)).collect();
    write_npy(&paths[0], &[rows.len() as u64, 4], &flat)?;
    write_npy(&paths[1], &dims, labels)?;
    write_npy(&paths[2], &dims, confidence)?;
    write_voxel_ply(&paths[3], grid, labels)?;
    write_png(&paths[4], &pictures::topdown(grid, labels, classes, title))?;
    write_png(&paths[5], &pictures::slices(grid, labels, classes, title))?;
    Ok(paths)
}
