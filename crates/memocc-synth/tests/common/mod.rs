//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh, empty temporary folder for one test (removed first if a previous run left it).
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-synth-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every file under `root`, as sorted relative paths.
pub fn files(root: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(root, &path, out);
            } else {
                out.push(path.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

/// Parse a whitespace-separated 4x4 matrix file.
pub fn read_matrix(path: &Path) -> [[f64; 4]; 4] {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "{}: expected 4 lines", path.display());
    let mut m = [[0.0; 4]; 4];
    for (r, line) in lines.iter().enumerate() {
        let v: Vec<f64> = line.split(' ').map(|t| t.parse().unwrap()).collect();
        assert_eq!(v.len(), 4, "{}: expected 4 space-separated numbers per line", path.display());
        m[r].copy_from_slice(&v);
    }
    m
}

/// Noiseless depth points of `room` seen from `poses` (label 0, the ceiling, left out)
/// that land in a voxel of `dense` holding their own label: (in their label, all).
pub fn points_in_their_label(room: &memocc_synth::Room, poses: &[memocc_core::Pose], dense: &[u16], grid: &memocc_core::GridSpec, (w, h): (u32, u32)) -> (u64, u64) {
    let k = memocc_synth::scannet_intrinsics(w, h);
    let (mut ok, mut total) = (0u64, 0u64);
    for pose in poses {
        let r = memocc_synth::render(room, pose, &k, w, h);
        for i in 0..r.depth.len() {
            // Label 0 is the ceiling, which EmbodiedScan has no class for.
            if r.depth[i] <= 0.0 || r.labels[i] == 0 {
                continue;
            }
            if let Some([x, y, z]) = grid.voxel_of_point(r.points[i]) {
                total += 1;
                ok += (dense[grid.voxel_index(x, y, z)] == r.labels[i]) as u64;
            }
        }
    }
    (ok, total)
}
