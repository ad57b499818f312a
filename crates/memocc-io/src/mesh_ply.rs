//! `mesh.ply`: the TSDF's triangle mesh as binary little-endian PLY, the layout MeshLab,
//! Open3D (`read_triangle_mesh`) and Blender import with normals and vertex colours:
//! vertex `float x y z, float nx ny nz, uchar red green blue`, face
//! `list uchar int vertex_indices` (int, not uint: some readers accept only int lists).
//! Written atomically like every other output.

use std::io::Write;
use std::path::Path;

use memocc_core::tsdf::Mesh;

use crate::{write_atomic, Error, Result};

/// Write `mesh` to `path` (temporary file, fsync, rename) in its canonical order
/// (`Mesh::canonical`: the same file for the same mesh, whatever order the GPU made it
/// in). `comment` goes in the header (e.g. the voxel size and the frame the positions
/// are in).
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
    let mesh = &mesh.canonical();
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

/// The header lines after `comment` that [`write_mesh_ply`] writes, with the counts cut.
const VERTEX_PROPERTIES: &str = "property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n";
const FACE_PROPERTIES: &str = "property list uchar int vertex_indices\n";

/// Read a `mesh.ply` that [`write_mesh_ply`] wrote (its exact binary layout; other PLY
/// layouts are refused with the header named). Counts are checked against the file's
/// length before anything is allocated.
pub fn read_mesh_ply(path: &Path) -> Result<Mesh> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    let bad = |what: String| Error::invalid(path, what);
    let end = bytes.windows(11).position(|w| w == b"end_header\n").ok_or_else(|| bad("no PLY end_header line".into()))? + 11;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the PLY header is not text".into()))?;
    let mut lines = header.lines().filter(|l| !l.starts_with("comment"));
    let mut next = || lines.next().unwrap_or("");
    if next() != "ply" || next() != "format binary_little_endian 1.0" {
        return Err(bad("not a binary little-endian PLY (memocc reads the mesh.ply it writes)".into()));
    }
    let count = |line: &str, element: &str| -> Result<usize> {
        line.strip_prefix(&format!("element {element} ")).and_then(|n| n.trim().parse().ok()).ok_or_else(|| bad(format!("expected 'element {element} N', found '{line}'")))
    };
    let vertices = count(next(), "vertex")?;
    let rest: Vec<&str> = (0..9).map(|_| next()).collect();
    if rest.join("\n") + "\n" != VERTEX_PROPERTIES {
        return Err(bad("vertex properties other than x y z nx ny nz red green blue (float, uchar)".into()));
    }
    let faces = count(next(), "face")?;
    if format!("{}\n", next()) != FACE_PROPERTIES || next() != "end_header" {
        return Err(bad("face properties other than 'list uchar int vertex_indices'".into()));
    }
    let body = &bytes[end..];
    let expected = vertices.checked_mul(27).zip(faces.checked_mul(13)).and_then(|(v, f)| v.checked_add(f));
    if expected != Some(body.len()) {
        return Err(bad(format!("{vertices} vertices and {faces} triangles need {expected:?} bytes after the header; the file has {}", body.len())));
    }
    let f32_at = |b: &[u8], i: usize| f32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap());
    let mut mesh = Mesh::default();
    for record in body[..27 * vertices].chunks_exact(27) {
        mesh.positions.push([0, 1, 2].map(|k| f32_at(record, k)));
        mesh.normals.push([3, 4, 5].map(|k| f32_at(record, k)));
        mesh.colors.push([record[24], record[25], record[26]]);
    }
    for face in body[27 * vertices..].chunks_exact(13) {
        let t = [0, 1, 2].map(|k| i32::from_le_bytes(face[1 + 4 * k..5 + 4 * k].try_into().unwrap()));
        if face[0] != 3 || t.iter().any(|&i| i < 0 || i as usize >= vertices) {
            return Err(bad(format!("face {t:?} ({} indices) is not a triangle of the {vertices} vertices", face[0])));
        }
        mesh.triangles.push(t.map(|i| i as u32));
    }
    Ok(mesh)
}
