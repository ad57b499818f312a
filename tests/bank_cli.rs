//! `memocc run --bank` and `memocc bank ...` end to end: a first visit creates the bank,
//! a second visit of the same room retrieves it and warm-starts, `--no-bank-write`
//! leaves the file alone, a smaller capacity evicts the least recently used entry, the
//! maintenance commands work under the lock, and a corrupt or mismatching bank is
//! refused with a clear message and left as it was. Also `memocc bank table7`.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use memocc_core::Semantics;
use support::*;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-bankcli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_matrix(path: &Path, m: &[[f64; 4]; 4]) {
    std::fs::write(path, m.iter().map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3])).collect::<String>()).unwrap();
}

fn write_png16(path: &Path, w: u32, h: u32, data: Vec<u16>) {
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, data).unwrap().save(path).unwrap();
}

/// The test room as a ScanNet folder named `name`, seen from the given orbit views,
/// with class-id label images in label/ (room classes are valid EmbodiedScan ids).
fn scene(root: &Path, name: &str, views: &[memocc_core::Pose], seed: u64) -> PathBuf {
    let dir = root.join(name);
    for sub in ["color", "depth", "pose", "intrinsic", "label"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let (room, mut rng) = (Room::new(), Rng(seed));
    let opts = RenderOptions { label_noise: 0.2, ..Default::default() };
    let k = intrinsics(opts.width, opts.height);
    let kmat = [[k.fx as f64, 0.0, k.cx as f64, 0.0], [0.0, k.fy as f64, k.cy as f64, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    write_matrix(&dir.join("intrinsic/intrinsic_depth.txt"), &kmat);
    write_matrix(&dir.join("intrinsic/intrinsic_color.txt"), &kmat);
    for (i, &pose) in views.iter().enumerate() {
        let frame = render(&room, pose, &opts, &mut rng);
        write_png16(&dir.join(format!("depth/{i}.png")), opts.width, opts.height, frame.depth.unwrap().iter().map(|&d| (d * 1000.0).round() as u16).collect());
        let Semantics::Labels(labels) = frame.semantics else { unreachable!() };
        write_png16(&dir.join(format!("label/{i}.png")), opts.width, opts.height, labels);
        image::RgbImage::from_pixel(opts.width, opts.height, image::Rgb([120, 90, 60])).save(dir.join(format!("color/{i}.jpg"))).unwrap();
        write_matrix(&dir.join(format!("pose/{i}.txt")), &pose.0);
    }
    dir
}

fn memocc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap()
}

const GRID: &str = "--grid=-2,-2,-0.2,0.2,20,20,12";

fn run(scene: &Path, bank: &Path, extra: &[&str]) -> Result<serde_json::Value, String> {
    let out = scene.join("out");
    let mut args = vec!["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", "--labels", "label", GRID, "--bank", bank.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = memocc(&args);
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    Ok(summary["bank"].clone())
}

fn stdout(args: &[&str]) -> String {
    let o = memocc(args);
    assert!(o.status.success(), "memocc {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn run_with_a_bank_creates_retrieves_warm_starts_and_writes_back() {
    let root = temp("run");
    let bank = root.join("lmeb.safetensors");
    let poses = orbit(16);
    let first = scene(&root, "room-first", &poses.iter().step_by(2).copied().collect::<Vec<_>>(), 1);
    let again = scene(&root, "room-again", &poses.iter().skip(1).step_by(2).copied().collect::<Vec<_>>(), 2);

    // First visit: no file yet, so no entry to compare; the scene is written as entry 0.
    let b = run(&first, &bank, &[]).unwrap();
    assert!(b["nearest"].is_null() && b["warm_started_from"].is_null(), "{b}");
    assert_eq!((b["written"]["entry"].as_u64(), b["written"]["entries"].as_u64()), (Some(0), Some(1)), "{b}");
    // Second visit of the same room from the other views: a hit on the first, which is
    // refreshed, and a new entry.
    let b = run(&again, &bank, &[]).unwrap();
    assert_eq!(b["nearest"]["scene"], "room-first", "{b}");
    assert!(b["nearest"]["similarity"].as_f64().unwrap() >= 0.72, "{b}");
    assert_eq!(b["warm_started_from"], "room-first");
    assert_eq!((b["written"]["entry"].as_u64(), b["written"]["refreshed"].as_u64()), (Some(1), Some(0)), "{b}");

    let list = stdout(&["bank", "list", bank.to_str().unwrap()]);
    assert!(list.contains("room-first") && list.contains("room-again") && list.contains("2 of 300 entries"), "{list}");
    let show = stdout(&["bank", "show", bank.to_str().unwrap()]);
    assert!(show.contains("dims [20, 20, 12]; C = 82") && show.contains("Dk = 256") && show.contains("[5, 5, 3] cells"), "{show}");
    let entry = stdout(&["bank", "show", bank.to_str().unwrap(), "--entry", "1"]);
    assert!(entry.contains("scene room-again") && entry.contains("norm 1.0000"), "{entry}");

    // --no-bank-write retrieves but leaves the file byte for byte; a threshold above
    // every similarity misses.
    let before = std::fs::read(&bank).unwrap();
    let b = run(&again, &bank, &["--no-bank-write", "--bank-threshold", "0.9999"]).unwrap();
    assert!(b["warm_started_from"].is_null() && b["written"].is_null(), "{b}");
    assert_eq!(std::fs::read(&bank).unwrap(), before);

    // The same scene run again writes the same key (the frames' keys, not the memory,
    // make it): its entry is rewritten in place, not doubled.
    let b = run(&again, &bank, &[]).unwrap();
    assert_eq!(b["nearest"]["scene"], "room-again", "{b}");
    assert_eq!((b["written"]["entry"].as_u64(), b["written"]["entries"].as_u64()), (Some(1), Some(2)), "{b}");
    assert!(b["written"]["replaced"].is_null(), "{b}");
    // Capacity 2 with 2 entries: a third scene's write-back overwrites the least recently
    // used entry, never the one it just retrieved and refreshed.
    let third = scene(&root, "room-third", &poses.iter().skip(3).step_by(4).copied().collect::<Vec<_>>(), 5);
    let b = run(&third, &bank, &["--bank-capacity", "2"]).unwrap();
    let replaced = b["written"]["replaced"].as_str().unwrap_or_else(|| panic!("{b}")).to_string();
    assert!(["room-first", "room-again"].contains(&replaced.as_str()) && b["warm_started_from"] != replaced.as_str(), "{b}");
    assert_eq!(b["written"]["entries"].as_u64(), Some(2), "{b}");
    // A smaller capacity evicts at once, LRU first.
    let b = run(&first, &bank, &["--bank-capacity", "1"]).unwrap();
    assert_eq!(b["written"]["entries"].as_u64(), Some(1), "{b}");
    let list = stdout(&["bank", "list", bank.to_str().unwrap()]);
    assert!(list.contains("room-first") && list.contains("1 of 1 entries"), "{list}");

    // Maintenance: compact to a larger capacity, remove by scene id.
    let out = stdout(&["bank", "compact", bank.to_str().unwrap(), "--capacity", "10"]);
    assert!(out.contains("1 entries of 10 kept"), "{out}");
    let out = stdout(&["bank", "remove", bank.to_str().unwrap(), "--scene", "room-first"]);
    assert!(out.contains("removed 1 entries") && out.contains("0 remain"), "{out}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn run_refuses_a_corrupt_or_mismatching_bank_and_leaves_it_alone() {
    let root = temp("refuse");
    let poses = orbit(8);
    let room = scene(&root, "room", &poses[..3], 3);
    let bank = root.join("lmeb.safetensors");
    run(&room, &bank, &[]).unwrap();

    // Another grid: the bank's layout is named in the refusal.
    let out = room.join("out");
    let o = memocc(&["run", room.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", "--labels", "label", "--grid=-2,-2,-0.2,0.2,20,20,10", "--bank", bank.to_str().unwrap()]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("does not fit this mapper") && e.contains("grid"), "{e}");
    // A fusion mode without a memory estimate.
    let e = run(&room, &bank, &["--fusion", "vote"]).unwrap_err();
    assert!(e.contains("fusion mode vote"), "{e}");

    // A flipped byte in the header, and a NaN key: refused by name, file unchanged.
    let good = std::fs::read(&bank).unwrap();
    let header_len = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let mut nan_key = good.clone();
    nan_key[8 + header_len..8 + header_len + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut bad_header = good.clone();
    bad_header[9] = b'#';
    for (content, words) in [(bad_header, "not a readable safetensors file"), (nan_key, "entry 0 (room): key value 0 is NaN")] {
        std::fs::write(&bank, &content).unwrap();
        let e = run(&room, &bank, &[]).unwrap_err();
        assert!(e.contains(words) && e.contains("lmeb.safetensors"), "{e}");
        let o = memocc(&["bank", "list", bank.to_str().unwrap()]);
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(words));
        assert_eq!(std::fs::read(&bank).unwrap(), content, "a refused bank was modified");
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn table7_prints_the_three_settings() {
    let out = stdout(&["bank", "table7", "--rooms", "2", "--frames", "10", "--first", "2", "--width", "80", "--height", "60", "--backend", "cpu", "--seeds", "1,2"]);
    for row in ["| w/o TGI (fresh start) |", "| TGI (retrieved token) |", "| Neg-TGI (mismatched token) |", "sd over seeds", "TGI - w/o TGI: ", "w/o TGI - Neg-TGI: ", "of 4 re-entries", "TGI retrieval at the first re-entry frame"] {
        assert!(out.contains(row), "{row} missing from:\n{out}");
    }
}
