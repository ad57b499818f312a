//! The map files read back as numpy, MeshLab and image viewers would read them.

use memocc_core::{ClassList, GridSpec};
use memocc_io::npy::read_npy;
use memocc_io::{occupancy_rows, write_map_outputs};

fn small_map() -> (GridSpec, Vec<u8>, Vec<f32>) {
    let grid = GridSpec { min: [-1.0, -2.0, 0.0], voxel: 0.25, dims: [4, 3, 2] };
    let n = grid.voxel_count();
    let mut labels = vec![255u8; n];
    labels[grid.voxel_index(0, 0, 0)] = 1; // floor
    labels[grid.voxel_index(3, 2, 1)] = 3; // chair
    labels[grid.voxel_index(1, 1, 0)] = 0; // observed free
    labels[grid.voxel_index(2, 0, 1)] = 81; // occupied, class unknown
    let confidence = (0..n).map(|i| i as f32 * 0.5).collect();
    (grid, labels, confidence)
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-io-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn npy_outputs_hold_the_map() {
    let (grid, labels, confidence) = small_map();
    let dir = temp_dir("npy");
    write_map_outputs(&dir, &grid, &labels, &confidence, &ClassList::embodiedscan(), "test").unwrap();
    let (shape, rows): (_, Vec<i64>) = read_npy(&dir.join("occupancy.npy")).unwrap();
    assert_eq!(shape, vec![3, 4]);
    assert_eq!(rows, vec![0, 0, 0, 1, 2, 0, 1, 81, 3, 2, 1, 3]);
    assert_eq!(occupancy_rows(&grid, &labels).len(), 3);
    let (shape, semantic): (_, Vec<u8>) = read_npy(&dir.join("semantic.npy")).unwrap();
    assert_eq!((shape, semantic), (vec![4, 3, 2], labels));
    let (shape, conf): (_, Vec<f32>) = read_npy(&dir.join("confidence.npy")).unwrap();
    assert_eq!((shape, conf), (vec![4, 3, 2], confidence));
    // The header numpy reads: magic, version 1.0, dtype and shape.
    let bytes = std::fs::read(dir.join("semantic.npy")).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
    let header = String::from_utf8_lossy(&bytes[10..80]);
    assert!(header.contains("'descr': '|u1'") && header.contains("'shape': (4, 3, 2") && header.contains("'fortran_order': False"), "{header}");
    // No temporary files are left behind.
    assert!(std::fs::read_dir(&dir).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().contains(".tmp-")));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ply_is_binary_cubes_inside_the_grid() {
    let (grid, labels, confidence) = small_map();
    let dir = temp_dir("ply");
    write_map_outputs(&dir, &grid, &labels, &confidence, &ClassList::embodiedscan(), "test").unwrap();
    let bytes = std::fs::read(dir.join("map.ply")).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    assert!(header.contains("element vertex 24\n") && header.contains("element face 36\n"), "{header}");
    let vertex_size = 3 * 4 + 4;
    let body = &bytes[end..];
    assert_eq!(body.len(), 24 * vertex_size + 36 * (1 + 3 * 4), "body size");
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for v in 0..24 {
        for a in 0..3 {
            let at = v * vertex_size + a * 4;
            let x = f32::from_le_bytes(body[at..at + 4].try_into().unwrap());
            lo[a] = lo[a].min(x);
            hi[a] = hi[a].max(x);
        }
    }
    // The three cubes span voxel (0,0,0) to voxel (3,2,1): the whole grid here.
    assert_eq!(lo, [-1.0, -2.0, 0.0]);
    assert_eq!(hi, [0.0, -1.25, 0.5]);
    let faces = &body[24 * vertex_size..];
    for f in 0..36 {
        let face = &faces[f * 13..f * 13 + 13];
        assert_eq!(face[0], 3);
        for i in 0..3 {
            assert!(u32::from_le_bytes(face[1 + 4 * i..5 + 4 * i].try_into().unwrap()) < 24);
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn pictures_show_classes_and_legend() {
    let (grid, labels, confidence) = small_map();
    let dir = temp_dir("png");
    write_map_outputs(&dir, &grid, &labels, &confidence, &ClassList::embodiedscan(), "test").unwrap();
    let top = image::open(dir.join("topdown.png")).unwrap().to_rgb8();
    let colours: std::collections::HashSet<[u8; 3]> = top.pixels().map(|p| p.0).collect();
    for label in [1, 3, 81] {
        assert!(colours.contains(&memocc_core::class_colour(label)), "topdown lacks the colour of label {label}");
    }
    let slices = image::open(dir.join("slices.png")).unwrap().to_rgb8();
    assert!(slices.width() > top.width() / 2 && slices.height() > 40);
    std::fs::remove_dir_all(&dir).unwrap();
}
