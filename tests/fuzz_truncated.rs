//! Images cut short: the JPEG decoder fills in what is missing and reports success, so
//! a colour image cut in its scan used to be fused with a grey lower part. Each cut
//! image (colour JPEG, depth PNG, label PNG) is refused naming the file, and `memocc
//! run` skips and counts exactly the frame that has one, or stops under `--strict`.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use memocc_core::{Intrinsics, Pose};

const K: Intrinsics = Intrinsics { fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0 };

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-truncated-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `file` with only its first third, in `dir`.
fn cut_to_a_third(file: &Path, dir: &Path) -> PathBuf {
    let bytes = std::fs::read(file).unwrap();
    let cut = dir.join(file.file_name().unwrap());
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    cut
}

fn refusal<T>(result: memocc_io::Result<T>, file: &Path) -> String {
    let Err(e) = result else { panic!("{} was read although it is cut to a third", file.display()) };
    let e = e.to_string();
    assert!(e.contains(&*file.to_string_lossy()), "the refusal should name {}: {e}", file.display());
    e
}

#[test]
fn cut_images_are_refused_naming_the_file() {
    let Some(kitchen) = support::shared_data("7scenes-redkitchen") else { return };
    let dir = temp("images");
    // Real JPEGs end with FF D9 after their scan, and read.
    for i in (0..1000).step_by(100) {
        let path = kitchen.join(format!("frame-{i:06}.color.jpg"));
        memocc_io::read_color(&path, K, Pose::IDENTITY).unwrap_or_else(|e| panic!("{e}"));
    }
    let jpeg = cut_to_a_third(&kitchen.join("frame-000000.color.jpg"), &dir);
    let e = refusal(memocc_io::read_color(&jpeg, K, Pose::IDENTITY), &jpeg);
    assert!(e.contains("truncated JPEG"), "{e}");
    // The decoder alone takes it: the check is what refuses it.
    assert!(image::open(&jpeg).is_ok(), "the decoder now refuses a cut JPEG itself: the end-marker check could go");

    let depth = cut_to_a_third(&kitchen.join("frame-000000.depth.png"), &dir);
    let e = refusal(memocc_io::read_depth_png(&depth, 1000.0), &depth);
    assert!(e.contains("truncated PNG"), "{e}");

    let full = dir.join("full/labels.png");
    std::fs::create_dir_all(full.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_fn(640, 480, |x, y| image::Luma([((x * 7 + y * 13) % 41) as u16])).save(&full).unwrap();
    memocc_io::read_label_png(&full).unwrap();
    let labels = cut_to_a_third(&full, &dir);
    let e = refusal(memocc_io::read_label_png(&labels), &labels);
    assert!(e.contains("truncated PNG"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn memocc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap()
}

#[test]
fn a_run_skips_and_counts_the_frame_with_a_cut_colour_image() {
    let Some(kitchen) = support::shared_data("7scenes-redkitchen") else { return };
    let scene = temp("run");
    std::fs::copy(kitchen.join("camera-intrinsics.txt"), scene.join("camera-intrinsics.txt")).unwrap();
    for i in 0..4 {
        for kind in ["color.jpg", "depth.png", "pose.txt"] {
            let name = format!("frame-{i:06}.{kind}");
            std::fs::copy(kitchen.join(&name), scene.join(&name)).unwrap();
        }
    }
    let cut = cut_to_a_third(&kitchen.join("frame-000002.color.jpg"), &scene);
    let out = scene.join("out");
    let args = ["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", "--grid", "auto", "--voxel", "0.1"];
    let o = memocc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let frames = &summary["frames"];
    assert_eq!((frames["read"].as_u64(), frames["fused"].as_u64(), frames["skipped"].as_u64()), (Some(4), Some(3), Some(1)), "{frames}");
    let skipped = frames["skipped_frames"].as_array().unwrap();
    assert_eq!(skipped.len(), 1, "{frames}");
    let reason = skipped[0]["reason"].as_str().unwrap();
    assert_eq!(skipped[0]["frame"], "frame-000002");
    assert!(reason.contains(&*cut.to_string_lossy()) && reason.contains("truncated JPEG"), "{reason}");

    let strict_out = scene.join("strict");
    let o = memocc(&[&args[..3], &[strict_out.to_str().unwrap()], &args[4..], &["--strict"]].concat());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("frame-000002.color.jpg") && stderr.contains("--strict"), "{stderr}");
    assert!(!strict_out.join("summary.json").exists());
    std::fs::remove_dir_all(&scene).unwrap();
}
