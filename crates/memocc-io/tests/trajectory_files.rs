//! Pose folders (ScanNet, 7-Scenes) and TUM trajectory files read back what was
//! written; association by frame number and by nearest timestamp (TUM `associate.py`);
//! malformed input is refused naming the file and the line.

use std::path::{Path, PathBuf};

use memocc_core::Pose;
use memocc_io::{associate, read_trajectory};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-trajfiles-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Rotation by `angle` about `axis` (Rodrigues, built here independently of the reader).
fn pose(axis: [f64; 3], angle: f64, t: [f64; 3]) -> Pose {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let k = axis.map(|v| v / n);
    let (s, c) = angle.sin_cos();
    let mut m = Pose::IDENTITY.0;
    for r in 0..3 {
        for j in 0..3 {
            let skew = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]][r][j];
            m[r][j] = if r == j { c } else { 0.0 } + s * skew + (1.0 - c) * k[r] * k[j];
        }
        m[r][3] = t[r];
    }
    Pose(m)
}

/// Matrix to (qx, qy, qz, qw), Shepperd's method: the largest of the four squared terms
/// first, so every branch is well conditioned.
fn quaternion(p: &Pose) -> [f64; 4] {
    let m = &p.0;
    let tr = m[0][0] + m[1][1] + m[2][2];
    if tr > 0.0 {
        let s = 2.0 * (tr + 1.0).sqrt();
        [(m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s, s / 4.0]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = 2.0 * (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt();
        [s / 4.0, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s, (m[2][1] - m[1][2]) / s]
    } else if m[1][1] > m[2][2] {
        let s = 2.0 * (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt();
        [(m[0][1] + m[1][0]) / s, s / 4.0, (m[1][2] + m[2][1]) / s, (m[0][2] - m[2][0]) / s]
    } else {
        let s = 2.0 * (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt();
        [(m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, s / 4.0, (m[1][0] - m[0][1]) / s]
    }
}

/// Poses that visit every branch of the quaternion conversion (angles up to nearly pi
/// about each axis).
fn poses() -> Vec<Pose> {
    let axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.3, -0.5, 0.8], [-1.0, 2.0, 0.5]];
    (0..15).map(|i| pose(axes[i % 5], 0.2 + 0.2 * i as f64, [0.1 * i as f64, -0.3 + 0.05 * i as f64, 1.0 / (1.0 + i as f64)])).collect()
}

fn write_matrix(path: &Path, p: &Pose) {
    let text: String = p.0.iter().map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3])).collect();
    std::fs::write(path, text).unwrap();
}

fn max_abs_diff(a: &Pose, b: &Pose) -> f64 {
    a.0.iter().flatten().zip(b.0.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn pose_folders_read_back_in_frame_order() {
    let want = poses();
    let scannet = scratch("scannet");
    std::fs::create_dir_all(scannet.join("pose")).unwrap();
    // Numbered 0, 2, 4, ... 28: "10" sorts after "8" numerically, not as text.
    for (i, p) in want.iter().enumerate() {
        write_matrix(&scannet.join(format!("pose/{}.txt", 2 * i)), p);
    }
    std::fs::write(scannet.join("pose/notes.md"), "not a pose").unwrap();
    let seven = scratch("7scenes");
    for (i, p) in want.iter().enumerate() {
        write_matrix(&seven.join(format!("frame-{:06}.pose.txt", 2 * i)), p);
    }
    std::fs::write(seven.join("frame-000000.depth.png"), b"ignored").unwrap();
    // The pose folder itself, and a ScanNet scene folder read through its pose/.
    for dir in [scannet.join("pose"), scannet.clone(), seven.clone()] {
        let got = read_trajectory(&dir).unwrap();
        assert_eq!(got.len(), want.len(), "{}", dir.display());
        for (i, ((key, p), w)) in got.iter().zip(&want).enumerate() {
            assert_eq!(key, &(2 * i).to_string(), "{}: keys are frame numbers in numeric order", dir.display());
            assert_eq!(p, w, "{}: frame {key} differs", dir.display());
        }
    }
    // A ScanNet folder and a 7-Scenes folder of the same frames pair frame by frame.
    let pairs = associate(&read_trajectory(&scannet).unwrap(), &read_trajectory(&seven).unwrap(), 0.02);
    assert_eq!(pairs.len(), want.len());
    assert!(pairs.iter().zip(&want).all(|((a, b), w)| a == w && b == w));
}

#[test]
fn a_tum_file_reads_back_the_same_poses() {
    let want = poses();
    let dir = scratch("tum");
    let path = dir.join("groundtruth.txt");
    let mut text = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n\n");
    for (i, p) in want.iter().enumerate() {
        let (t, q) = (p.translation(), quaternion(p));
        // Alternate signs: q and -q are the same rotation.
        let q = if i % 2 == 1 { q.map(|v| -v) } else { q };
        text += &format!("1305031102.{:06} {} {} {} {} {} {} {}\n", 175304 + 33333 * i, t[0], t[1], t[2], q[0], q[1], q[2], q[3]);
    }
    std::fs::write(&path, text).unwrap();
    let got = read_trajectory(&path).unwrap();
    assert_eq!(got.len(), want.len());
    for (i, ((key, p), w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(key, &format!("1305031102.{:06}", 175304 + 33333 * i), "keys are the timestamps as written");
        let d = max_abs_diff(p, w);
        assert!(d < 1e-12, "line {}: quaternion round trip off by {d}", i + 4);
    }
    // The convention pinned on one case: 90 degrees about z, scalar last.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    std::fs::write(&path, format!("0.5,1,2,3,0,0,{h},{h}\n")).unwrap();
    let (key, p) = &read_trajectory(&path).unwrap()[0];
    let want = Pose([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]]);
    assert!(key == "0.5" && max_abs_diff(p, &want) < 1e-15, "{key} {p:?}");
}

#[test]
fn timestamps_pair_nearest_first_each_ground_truth_once() {
    let p = |x: f64| pose([0.0, 0.0, 1.0], 0.0, [x, 0.0, 0.0]);
    let gt: Vec<(String, Pose)> = [("10.000", 0.0), ("10.030", 1.0), ("10.050", 2.0), ("10.200", 3.0)].iter().map(|&(k, x)| (k.to_string(), p(x))).collect();
    // 10.041 is nearest 10.050 (9 ms) but 10.049 takes it (1 ms); 10.041 then falls back
    // to 10.030 (11 ms). 10.100 has nothing within 20 ms. 10.001 pairs 10.000.
    let est: Vec<(String, Pose)> = [("10.049", 20.0), ("10.041", 10.0), ("10.100", 30.0), ("10.001", 0.0)].iter().map(|&(k, x)| (k.to_string(), p(x))).collect();
    let pairs = associate(&est, &gt, 0.02);
    let got: Vec<(f64, f64)> = pairs.iter().map(|(e, g)| (e.translation()[0], g.translation()[0])).collect();
    assert_eq!(got, vec![(0.0, 0.0), (10.0, 1.0), (20.0, 2.0)], "pairs in the estimate's time order");
    assert!(associate(&est, &gt, 0.0005).is_empty(), "nothing lies within 0.5 ms");
    // Frame numbers pair only by equal number, whatever max_dt.
    let frames = |ks: &[&str]| ks.iter().enumerate().map(|(i, k)| (k.to_string(), p(i as f64))).collect::<Vec<_>>();
    let pairs = associate(&frames(&["1", "2", "3"]), &frames(&["2", "3", "4"]), 5.0);
    let got: Vec<(f64, f64)> = pairs.iter().map(|(e, g)| (e.translation()[0], g.translation()[0])).collect();
    assert_eq!(got, vec![(1.0, 0.0), (2.0, 1.0)]);
}

#[test]
fn malformed_input_is_refused_naming_the_file_and_line() {
    let dir = scratch("bad");
    let path = dir.join("traj.txt");
    let cases = [
        ("# header\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", "line 3", "expected 8 fields"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n", "line 2", "'zero' is not a number"),
        ("1.0 0 0 0 0 0 0 0\n", "line 1", "quaternion"),
        ("# nothing\n\n", "traj.txt", "no poses"),
    ];
    for (text, line, problem) in cases {
        std::fs::write(&path, text).unwrap();
        let m = read_trajectory(&path).unwrap_err().to_string();
        assert!(m.contains("traj.txt") && m.contains(line) && m.contains(problem), "'{m}' should name traj.txt, {line} and '{problem}'");
    }
    let folder = scratch("badfolder");
    std::fs::write(folder.join("3.txt"), "1 0 0 0\n0 1 0 0\n0 0 1\n").unwrap();
    let m = read_trajectory(&folder).unwrap_err().to_string();
    assert!(m.contains("3.txt") && m.contains("expected 16 numbers"), "{m}");
    let m = read_trajectory(&scratch("empty")).unwrap_err().to_string();
    assert!(m.contains("no pose files"), "{m}");
    assert!(read_trajectory(&dir.join("absent.txt")).is_err());
    // Lost tracking is read as written (the caller drops and counts it), not refused.
    std::fs::write(folder.join("3.txt"), "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n0 0 0 1\n").unwrap();
    assert!(!read_trajectory(&folder).unwrap()[0].1.is_finite());
}
