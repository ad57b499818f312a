//! ScanNet's `intrinsic/extrinsic_{color,depth}.txt` become the colour camera's pose
//! relative to the depth camera; a matrix that is not rigid is refused, naming its file.

use std::path::PathBuf;

use memocc_io::{FrameFolder, SourceOptions};

fn folder(name: &str, color: &str, depth: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-io-extrinsics-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for sub in ["intrinsic", "depth", "pose", "color"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    // One frame's files: opening the folder lists them; nothing here loads a frame.
    for file in ["depth/0.png", "pose/0.txt", "color/0.jpg"] {
        std::fs::write(dir.join(file), "").unwrap();
    }
    std::fs::write(dir.join("intrinsic/intrinsic_depth.txt"), "500 0 320 0\n0 500 240 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    std::fs::write(dir.join("intrinsic/extrinsic_color.txt"), color).unwrap();
    std::fs::write(dir.join("intrinsic/extrinsic_depth.txt"), depth).unwrap();
    dir
}

#[test]
fn scannet_extrinsics_give_the_colour_camera_relative_to_the_depth_camera() {
    // Colour camera 2.5 cm to the right of the rig origin, depth camera at it, turned
    // 90 degrees about z: colour_from_depth = inverse(E_color) * E_depth.
    let color = "1 0 0 0.025\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let depth = "0 -1 0 0\n1 0 0 0\n0 0 1 0\n0 0 0 1\n";
    let dir = folder("ok", color, depth);
    let f = FrameFolder::open(&dir, &SourceOptions::default()).unwrap();
    let m = f.color_from_depth.0;
    let want = [[0.0, -1.0, 0.0, -0.025], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    for (r, w) in m.iter().zip(want) {
        for (a, b) in r.iter().zip(w) {
            assert!((a - b).abs() < 1e-12, "{m:?}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();

    // Without the files: registered, the identity.
    let dir = folder("none", color, depth);
    std::fs::remove_file(dir.join("intrinsic/extrinsic_color.txt")).unwrap();
    assert_eq!(FrameFolder::open(&dir, &SourceOptions::default()).unwrap().color_from_depth, memocc_core::Pose::IDENTITY);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn scannet_extrinsic_that_is_not_rigid_is_refused_with_its_file() {
    let scaled = "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    let dir = folder("bad", scaled, "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let err = FrameFolder::open(&dir, &SourceOptions::default()).unwrap_err().to_string();
    assert!(err.contains("extrinsic_color.txt") && err.contains("rigid"), "{err}");
    std::fs::write(dir.join("intrinsic/extrinsic_color.txt"), "1 0 0\n").unwrap();
    let err = FrameFolder::open(&dir, &SourceOptions::default()).unwrap_err().to_string();
    assert!(err.contains("extrinsic_color.txt") && err.contains("16 numbers"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
