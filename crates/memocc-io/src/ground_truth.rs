//! EmbodiedScan-style ground truth of a scene folder (`gt/occupancy.npy`,
//! `gt/visible_occupancy.npy`, `gt/grid.json`), as the benchmark evaluates it.

use std::path::Path;

use memocc_core::metrics::dense_ground_truth;

use crate::grid_file::GridFile;
use crate::npy::read_npy;
use crate::{Error, Result};

/// Dense labels of the scene's grid, 255 outside the union of the frames' visibility
/// masks (the mask of a whole sequence is the OR of its images' masks).
pub fn scene_ground_truth(scene: &Path, grid: &GridFile) -> Result<Vec<u8>> {
    let rows_path = scene.join("gt/occupancy.npy");
    let (shape, rows): (_, Vec<i64>) = read_npy(&rows_path)?;
    if shape.len() != 2 || shape[1] != 4 {
        return Err(Error::invalid(&rows_path, format!("expected shape (N, 4), found {shape:?}")));
    }
    let rows: Vec<[i64; 4]> = rows.chunks_exact(4).map(|r| [r[0], r[1], r[2], r[3]]).collect();
    let masks_path = scene.join("gt/visible_occupancy.npy");
    let (shape, masks): (_, Vec<bool>) = read_npy(&masks_path)?;
    let n: usize = grid.dims.iter().map(|&d| d as usize).product();
    if shape.len() != 4 || shape[1..] != grid.dims.map(|d| d as u64) {
        return Err(Error::invalid(&masks_path, format!("masks of shape {shape:?} do not fit the grid {:?}", grid.dims)));
    }
    let mut visible = vec![false; n];
    for mask in masks.chunks_exact(n) {
        for (v, &m) in visible.iter_mut().zip(mask) {
            *v |= m;
        }
    }
    dense_ground_truth(grid.dims, &rows, Some(&visible)).map_err(|e| Error::invalid(&rows_path, e.to_string()))
}
