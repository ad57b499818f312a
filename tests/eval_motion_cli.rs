//! `memocc eval-traj` and `memocc eval-depth` end to end, through the binary: a pose
//! folder against a rigidly moved copy (ATE 0 after alignment), and depth PNGs 50 mm off.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-evalcli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs the binary; panics with its output when it fails. Returns stdout.
fn memocc(args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "memocc {args:?} failed\nstdout:\n{stdout}\nstderr:\n{stderr}");
    stdout
}

/// The number on the printed line that starts with `label`.
fn printed(stdout: &str, label: &str) -> f64 {
    let line = stdout.lines().map(str::trim).find(|l| l.starts_with(label)).unwrap_or_else(|| panic!("no '{label}' line in\n{stdout}"));
    line[label.len()..].split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no number on '{line}'"))
}

/// Rotation about `axis` by `angle`, then translation `t`: row-major 4x4.
fn rigid(axis: [f64; 3], angle: f64, t: [f64; 3]) -> [[f64; 4]; 4] {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let k = axis.map(|v| v / n);
    let (s, c) = angle.sin_cos();
    let skew = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let mut m = [[0.0, 0.0, 0.0, 0.0], [0.0; 4], [0.0; 4], [0.0, 0.0, 0.0, 1.0]];
    for r in 0..3 {
        for j in 0..3 {
            m[r][j] = if r == j { c } else { 0.0 } + s * skew[r][j] + (1.0 - c) * k[r] * k[j];
        }
        m[r][3] = t[r];
    }
    m
}

fn mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..4).map(|k| a[r][k] * b[k][c]).sum()))
}

fn write_pose(path: &Path, m: &[[f64; 4]; 4]) {
    std::fs::write(path, m.iter().map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3])).collect::<String>()).unwrap();
}

#[test]
fn eval_traj_on_a_rigidly_moved_copy_prints_zero_ate_and_writes_json() {
    let root = scratch("traj");
    let (gt_dir, est_dir) = (root.join("gt/pose"), root.join("est/pose"));
    std::fs::create_dir_all(&gt_dir).unwrap();
    std::fs::create_dir_all(&est_dir).unwrap();
    let motion = rigid([0.2, -1.0, 0.4], 0.9, [1.5, -0.7, 0.3]);
    for i in 0..20 {
        let a = 0.25 * i as f64;
        let gt = rigid([0.1, 1.0, 0.2], a, [2.0 * a.cos(), 0.05 * i as f64, 1.2 * a.sin()]);
        write_pose(&gt_dir.join(format!("{i}.txt")), &gt);
        write_pose(&est_dir.join(format!("{i}.txt")), &mul(&motion, &gt));
    }
    // A ground-truth frame the estimate lacks, and one with lost tracking (ScanNet's -inf).
    write_pose(&gt_dir.join("20.txt"), &rigid([0.0, 0.0, 1.0], 0.0, [9.0, 9.0, 9.0]));
    write_pose(&est_dir.join("21.txt"), &rigid([0.0, 0.0, 1.0], 0.0, [0.0; 3]));
    std::fs::write(gt_dir.join("21.txt"), "-inf -inf -inf -inf\n".repeat(3) + "0 0 0 1\n").unwrap();
    let json = root.join("traj.json");
    let stdout = memocc(&["eval-traj".as_ref(), root.join("est").as_os_str(), gt_dir.as_os_str(), "--json".as_ref(), json.as_os_str()]);
    assert!(printed(&stdout, "ATE RMSE") < 1e-6, "ATE not ~0:\n{stdout}");
    assert!(printed(&stdout, "RPE translation RMSE") < 1e-6, "{stdout}");
    assert_eq!(printed(&stdout, "pairs"), 20.0, "{stdout}");
    assert!(stdout.contains("1 dropped (non-finite)"), "{stdout}");

    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for field in [
        "ate_rmse", "ate_mean", "ate_median", "ate_max", "rpe_translation_rmse", "rpe_rotation_rmse_deg",
        "mean_translation_error", "mean_rotation_error_deg",
    ] {
        let x = v[field].as_f64().unwrap_or_else(|| panic!("JSON lacks number '{field}': {v}"));
        // Rotations near 0 resolve to ~1e-6 degrees through acos.
        assert!(x.abs() < 1e-5, "{field} = {x}");
    }
    assert_eq!(v["pairs"].as_u64(), Some(20));
    // The alignment undoes the motion: alignment * motion = identity.
    let a: [[f64; 4]; 4] = serde_json::from_value(v["alignment"].clone()).unwrap();
    let id = mul(&a, &motion);
    for (r, row) in id.iter().enumerate() {
        for (c, x) in row.iter().enumerate() {
            assert!((x - if r == c { 1.0 } else { 0.0 }).abs() < 1e-9, "alignment * motion [{r}][{c}] = {x}");
        }
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn eval_traj_scores_tum_files_with_a_known_error() {
    // Both as TUM files 4 ms apart, the estimate taking 1.02x longer steps along z: RPE 0.02 m.
    let root = scratch("tum");
    let est_dir = root.join("est");
    std::fs::create_dir_all(&est_dir).unwrap();
    let mut tum = String::from("# timestamp tx ty tz qx qy qz qw\n");
    let mut est = String::new();
    for i in 0..10 {
        tum += &format!("{}.000 {} 0 {} 0 0 0 1\n", i, 0.3 * (i % 3) as f64, i);
        est += &format!("{}.004 {} 0 {} 0 0 0 1\n", i, 0.3 * (i % 3) as f64, 1.02 * i as f64);
    }
    std::fs::write(root.join("gt.txt"), tum).unwrap();
    std::fs::write(root.join("est.txt"), est).unwrap();
    let stdout = memocc(&["eval-traj".as_ref(), root.join("est.txt").as_os_str(), root.join("gt.txt").as_os_str()]);
    assert!((printed(&stdout, "RPE translation RMSE") - 0.02).abs() < 1e-6, "{stdout}");
    assert_eq!(printed(&stdout, "pairs"), 10.0, "{stdout}");
    // With a window narrower than the 4 ms offset nothing associates, and it says so.
    let out = Command::new(env!("CARGO_BIN_EXE_memocc"))
        .args(["eval-traj".as_ref(), root.join("est.txt").as_os_str(), root.join("gt.txt").as_os_str(), "--max-dt".as_ref(), "0.001".as_ref()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("--max-dt"), "{stderr}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn eval_depth_on_pngs_50_mm_off_prints_rmse_0_05() {
    let root = scratch("depth");
    let (est_dir, gt_dir) = (root.join("est"), root.join("gt"));
    std::fs::create_dir_all(&est_dir).unwrap();
    std::fs::create_dir_all(&gt_dir).unwrap();
    let (w, h) = (16u32, 12u32);
    for frame in 0..3u32 {
        let gt = image::ImageBuffer::from_fn(w, h, |x, y| image::Luma([if (x + y + frame) % 7 == 0 { 0u16 } else { 1000 + 40 * x as u16 + 25 * y as u16 }]));
        // The estimate: 50 mm farther everywhere, and holes of its own.
        let est = image::ImageBuffer::from_fn(w, h, |x, y| {
            let g = gt.get_pixel(x, y)[0];
            image::Luma([if g == 0 || (x * y) % 11 == 3 { if x % 2 == 0 { 0 } else { 65535 } } else { g + 50 }])
        });
        gt.save(gt_dir.join(format!("{frame}.png"))).unwrap();
        est.save(est_dir.join(format!("{frame}.png"))).unwrap();
    }
    // A frame only in the ground truth is not compared.
    image::ImageBuffer::from_pixel(w, h, image::Luma([1000u16])).save(gt_dir.join("9.png")).unwrap();
    let json = root.join("depth.json");
    let stdout = memocc(&["eval-depth".as_ref(), est_dir.as_os_str(), gt_dir.as_os_str(), "--json".as_ref(), json.as_os_str()]);
    assert!((printed(&stdout, "RMSE") - 0.05).abs() < 1e-6, "{stdout}");
    assert!((printed(&stdout, "MAE") - 0.05).abs() < 1e-6, "{stdout}");
    assert!(stdout.contains("3 compared") && stdout.contains("1 only in the ground truth"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!((v["rmse"].as_f64().unwrap() - 0.05).abs() < 1e-6, "{v}");
    assert_eq!(v["images"].as_u64(), Some(3));
    let rel = v["rel"].as_f64().unwrap();
    assert!(rel > 0.05 / 2.0 && rel < 0.05 / 1.0, "REL {rel} must lie between 0.05/2 m and 0.05/1 m for depths of 1-2 m");
    // The scales are applied: read as 1 raw unit per metre, the same maps are 50 m apart.
    let stdout = memocc(&["eval-depth".as_ref(), est_dir.as_os_str(), gt_dir.as_os_str(), "--est-scale".as_ref(), "1".as_ref(), "--gt-scale".as_ref(), "1".as_ref()]);
    assert!((printed(&stdout, "RMSE") - 50.0).abs() < 1e-3, "{stdout}");
    std::fs::remove_dir_all(&root).unwrap();
}
