//! The occupancy metric agrees to 1e-9 with an independent numpy implementation
//! (tests/numpy_occupancy_metric.py) on random grids with ignored voxels, absent
//! classes, unobserved and unknown-class predictions, summed over three scenes.

use std::process::Command;

use memocc_core::metrics::OccupancyCounts;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
}

/// Write a u8 .npy of shape (8, 6, 5) by hand: the test should not trust our writer.
fn write_u8_npy(path: &std::path::Path, data: &[u8]) {
    let header = "{'descr': '|u1', 'fortran_order': False, 'shape': (8, 6, 5), }";
    let mut h = header.to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((h.len() as u16).to_le_bytes());
    bytes.extend(h.as_bytes());
    bytes.extend(data);
    std::fs::write(path, bytes).unwrap();
}

fn python() -> Option<String> {
    for exe in ["python3", "python"] {
        if Command::new(exe).args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success()) {
            return Some(exe.into());
        }
    }
    assert!(std::env::var("CI").is_err(), "CI must have python3 with numpy (.ci/run installs it)");
    eprintln!("SKIPPED: no python3 with numpy");
    None
}

#[test]
fn metric_agrees_with_numpy() {
    let Some(python) = python() else { return };
    let classes = 6u32;
    let dir = std::env::temp_dir().join(format!("memocc-numpy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = Lcg(42);
    let mut counts = OccupancyCounts::new(classes);
    let mut args = vec![concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/numpy_occupancy_metric.py").to_string(), classes.to_string()];
    for scene in 0..3 {
        let n = 8 * 6 * 5;
        // Class 5 never appears in truth or prediction: its entry must be skipped.
        let gt: Vec<u8> = (0..n).map(|_| match rng.next() % 10 { 0 => 255, 1..=4 => 0, v => (v % 4 + 1) as u8 }).collect();
        let pred: Vec<u8> = (0..n).map(|_| match rng.next() % 12 { 0 => 255, 1 => 7, 2..=5 => 0, v => ((v % 4) + 1 + (v % 2)) as u8 % 5 }).collect();
        counts.add(&gt, &pred).unwrap();
        let (g, p) = (dir.join(format!("gt{scene}.npy")), dir.join(format!("pred{scene}.npy")));
        write_u8_npy(&g, &gt);
        write_u8_npy(&p, &pred);
        args.push(g.to_string_lossy().into());
        args.push(p.to_string_lossy().into());
    }
    let out = Command::new(python).args(&args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let numpy: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let close = |a: Option<f64>, b: &serde_json::Value, what: &str| match (a, b.as_f64()) {
        (None, None) => {}
        (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-9, "{what}: ours {a}, numpy {b}"),
        (a, _) => panic!("{what}: ours {a:?}, numpy {b}"),
    };
    let scores = counts.scores();
    assert!(scores[5].iou.is_none(), "absent class 5 must be skipped");
    for (j, s) in scores.iter().enumerate() {
        close(s.iou, &numpy["iou"][j], &format!("IoU {j}"));
        close(s.precision, &numpy["precision"][j], &format!("precision {j}"));
        close(s.recall, &numpy["recall"][j], &format!("recall {j}"));
        close(s.f1, &numpy["f1"][j], &format!("F1 {j}"));
    }
    close(Some(counts.mean_iou()), &numpy["mean"], "mean IoU");
    close(Some(counts.accuracy()), &numpy["accuracy"], "accuracy");
    std::fs::remove_dir_all(&dir).unwrap();
}
