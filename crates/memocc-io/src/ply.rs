//! `map.ply`: the occupied voxels as coloured cubes, binary little-endian PLY (opens in
//! MeshLab, Open3D and Blender). Each cube: 8 vertices (x, y, z float; red, green, blue,
//! label uchar) and 12 triangles.

use std::io::Write;
use std::path::Path;

use memocc_core::{class_colour, GridSpec};

use crate::{write_atomic, Result};

/// Voxel corners in the order the faces below index them.
const CORNERS: [[f32; 3]; 8] =
    [[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.], [0., 0., 1.], [1., 0., 1.], [1., 1., 1.], [0., 1., 1.]];
/// Outward-facing (counter-clockwise) triangles.
const TRIANGLES: [[u32; 3]; 12] = [
    [0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
    [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
];

/// Write every voxel whose label is occupied (1..=254) as a cube.
pub fn write_voxel_ply(path: &Path, grid: &GridSpec, labels: &[u8]) -> Result<usize> {
    let occupied: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] != 0 && labels[i] != 255).collect();
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment memocc voxel map, {} m voxels\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar label\n\
             element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
            grid.voxel,
            occupied.len() * 8,
            occupied.len() * 12
        )?;
        for &i in &occupied {
            let corner = grid.voxel_centre(grid.voxel_coords(i)).map(|c| c - 0.5 * grid.voxel);
            let [r, g, b] = class_colour(labels[i] as u32);
            for offset in CORNERS {
                for a in 0..3 {
                    w.write_all(&(corner[a] + offset[a] * grid.voxel).to_le_bytes())?;
                }
                w.write_all(&[r, g, b, labels[i]])?;
            }
        }
        for cube in 0..occupied.len() as u32 {
            for t in TRIANGLES {
                w.write_all(&[3])?;
                for v in t {
                    w.write_all(&(cube * 8 + v).to_le_bytes())?;
                }
            }
        }
        Ok(())
    })?;
    Ok(occupied.len())
}
