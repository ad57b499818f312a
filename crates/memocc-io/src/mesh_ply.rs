//! `mesh.ply`: the TSDF's triangle mesh as binary little-endian PLY, the layout MeshLab,
//! Open3D (`read_triangle_mesh`) and Blender import with normals and vertex colours:
//! vertex `float x y z, float nx ny nz, uchar red green blue`, face
//! `list uchar int vertex_indices` (int, not uint: some readers accept only int lists).
//! Written atomically like every other output.

use std::io::Write;
use std::path::Path;

use memocc_core::tsdf::Mesh;

use crate::{write_atomic, Error, Result};

/// Write `mesh` to `path` (temporary file, fsync, rename). `comment` goes in the header
/// (e.g. the voxel size and the frame the positions are in).
pub fn write_mesh_ply(path: &Path, mesh: &Mesh, comment: &str) -> Result<()> {
    let n = mesh.positions.len();
    if mesh.normals.len() != n || mesh.colors.len() != n {
        return Err(Error::invalid(path, format!("mesh has {n} positions, {} normals, {} colours", mesh.normals.len(), mesh.colors.len())));
    }
    if n > i32::MAX as usize {
        return Err(Error::invalid(path, format!("{n} vertices do not fit PLY int indices")));
    }
    if let Some(t) = mesh.triangles.iter().find(|t| t.iter().any(|&i| i as usize >= n)) {
        return Err(Error::invalid(path, format!("triangle {t:?} indexes past the {n} vertices")));
    }
    let comment = comment.replace(['\n', '\r'], " ");
    write_atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment memocc mesh{}{comment}\n\
             element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            if comment.is_empty() { "" } else { ": " },
            mesh.triangles.len()
        )?;
        let mut record = [0u8; 27];
        for i in 0..n {
            for (k, v) in mesh.positions[i].iter().chain(&mesh.normals[i]).enumerate() {
                record[4 * k..4 * k + 4].copy_from_slice(&v.to_le_bytes());
            }
            record[24..27].copy_from_slice(&mesh.colors[i]);
            w.write_all(&record)?;
        }
        let mut face = [3u8; 13];
        for t in &mesh.triangles {
            for (k, &v) in t.iter().enumerate() {
                face[1 + 4 * k..5 + 4 * k].copy_from_slice(&(v as i32).to_le_bytes());
            }
            w.write_all(&face)?;
        }
        Ok(())
    })
}
