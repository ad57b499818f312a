//! `mesh.ply` reads back as a PLY reader parses it: header, counts, records.

use memocc_core::tsdf::Mesh;
use memocc_io::mesh_ply::{read_mesh_ply, write_mesh_ply};

fn tetrahedron() -> Mesh {
    Mesh {
        positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        normals: vec![[-0.577, -0.577, -0.577], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [7, 8, 9]],
        triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    }
}

#[test]
fn mesh_ply_reads_back() {
    let dir = std::env::temp_dir().join(format!("memocc-io-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mesh.ply");
    write_mesh_ply(&path, &tetrahedron(), "voxel 0.048 m, scene frame").unwrap();
    // The file holds the mesh in its canonical order (vertices sorted by position).
    let mesh = tetrahedron().canonical();
    assert_eq!(mesh.positions, [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]);
    let bytes = std::fs::read(&path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    let lines: Vec<&str> = header.lines().collect();
    assert_eq!(&lines[..2], &["ply", "format binary_little_endian 1.0"]);
    let count = |element: &str| -> usize {
        let line = lines.iter().find(|l| l.starts_with(&format!("element {element} "))).unwrap();
        line.split_whitespace().nth(2).unwrap().parse().unwrap()
    };
    assert_eq!((count("vertex"), count("face")), (4, 4));
    let props: Vec<&str> = lines.iter().filter(|l| l.starts_with("property")).copied().collect();
    assert_eq!(
        props,
        [
            "property float x", "property float y", "property float z",
            "property float nx", "property float ny", "property float nz",
            "property uchar red", "property uchar green", "property uchar blue",
            "property list uchar int vertex_indices",
        ]
    );
    let body = &bytes[end..];
    assert_eq!(body.len(), 4 * 27 + 4 * 13);
    let f32_at = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    for (i, ((p, n), c)) in mesh.positions.iter().zip(&mesh.normals).zip(&mesh.colors).enumerate() {
        let record: Vec<f32> = (0..6).map(|k| f32_at(27 * i + 4 * k)).collect();
        assert_eq!(record, [p[0], p[1], p[2], n[0], n[1], n[2]], "vertex {i}");
        assert_eq!(&body[27 * i + 24..27 * i + 27], c, "vertex {i}");
    }
    assert_eq!(&body[24 + 27..27 + 27], &[7, 8, 9], "the colour of (0, 0, 1), vertex 1 in canonical order");
    let faces = &body[4 * 27..];
    for (i, t) in mesh.triangles.iter().enumerate() {
        let f = &faces[13 * i..13 * i + 13];
        assert_eq!(f[0], 3);
        let idx: Vec<u32> = (0..3).map(|k| i32::from_le_bytes(f[1 + 4 * k..5 + 4 * k].try_into().unwrap()) as u32).collect();
        assert_eq!(idx, t.to_vec());
    }
    // A mesh whose triangles index past its vertices is refused, and the old file stays.
    let mut bad = tetrahedron();
    bad.triangles.push([0, 1, 4]);
    assert!(write_mesh_ply(&path, &bad, "").is_err());
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    let leftovers = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(leftovers, 1, "a temporary file was left behind");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_written_mesh_reads_back_and_a_cut_or_foreign_one_is_refused() {
    let dir = std::env::temp_dir().join(format!("memocc-io-mesh-read-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mesh.ply");
    write_mesh_ply(&path, &tetrahedron(), "a test").unwrap();
    assert_eq!(read_mesh_ply(&path).unwrap(), tetrahedron().canonical());

    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
    let e = read_mesh_ply(&path).unwrap_err().to_string();
    assert!(e.contains("mesh.ply") && e.contains("bytes after the header"), "{e}");
    // A header that claims a billion vertices is refused before anything is allocated.
    let text = String::from_utf8_lossy(&bytes).replacen("element vertex 4", "element vertex 1000000000", 1);
    std::fs::write(&path, text.as_bytes()).unwrap();
    assert!(read_mesh_ply(&path).unwrap_err().to_string().contains("1000000000 vertices"));
    std::fs::write(&path, b"ply\nformat ascii 1.0\nend_header\n").unwrap();
    assert!(read_mesh_ply(&path).unwrap_err().to_string().contains("binary little-endian"));
    std::fs::remove_dir_all(&dir).unwrap();
}
