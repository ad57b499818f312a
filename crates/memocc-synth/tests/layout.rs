//! The folder: ScanNet SensReader layout plus EmbodiedScan-style ground truth, every file
//! readable by the usual tools and consistent with the scene it came from.

// Pixel and matrix loops read best with indices.
#![allow(clippy::needless_range_loop)]

mod common;

use memocc_core::GridSpec;
use memocc_io::grid_file::GridFile;
use memocc_io::npy::read_npy;
use memocc_synth::truth::{occupancy_dense, occupancy_rows, visibility};
use memocc_synth::{generate, render, scannet_intrinsics, trajectory, Room, SynthOptions};

fn luma16(path: &std::path::Path) -> Vec<u16> {
    match image::open(path).unwrap() {
        image::DynamicImage::ImageLuma16(img) => img.into_raw(),
        other => panic!("{}: {:?}, expected 16-bit grey", path.display(), other.color()),
    }
}

#[test]
fn folder_layout_and_contents() {
    let dir = common::temp_dir("layout");
    let opts = SynthOptions { seed: 3, frames: 4, width: 160, height: 120, seg_noise: 0.2, ..Default::default() };
    let info = generate(&opts, &dir, &|_, _| {}).unwrap();
    let (w, h) = (opts.width, opts.height);
    let grid = GridSpec::EMBODIEDSCAN;

    let mut expected: Vec<String> = ["intrinsic_depth", "intrinsic_color", "extrinsic_depth", "extrinsic_color"].iter().map(|n| format!("intrinsic/{n}.txt")).collect();
    expected.extend(["gt/occupancy.npy", "gt/visible_occupancy.npy", "gt/grid.json"].map(String::from));
    for i in 0..opts.frames {
        for (d, e) in [("color", "jpg"), ("depth", "png"), ("pose", "txt"), ("label-filt", "png"), ("label-pred", "png")] {
            expected.push(format!("{d}/{i}.{e}"));
        }
    }
    let mut found: Vec<String> = common::files(&dir).iter().map(|p| p.to_string_lossy().replace('\\', "/")).collect();
    expected.sort();
    found.sort();
    assert_eq!(found, expected, "the folder holds exactly the expected files");

    // Intrinsics as ScanNet writes them; extrinsics identity.
    let k = scannet_intrinsics(w, h);
    for name in ["intrinsic_depth", "intrinsic_color"] {
        let m = common::read_matrix(&dir.join(format!("intrinsic/{name}.txt")));
        let want = [[k.fx as f64, 0.0, k.cx as f64, 0.0], [0.0, k.fy as f64, k.cy as f64, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        for r in 0..4 {
            for c in 0..4 {
                assert!((m[r][c] - want[r][c]).abs() < 1e-4, "{name}[{r}][{c}] = {}", m[r][c]);
            }
        }
    }
    for name in ["extrinsic_depth", "extrinsic_color"] {
        assert_eq!(common::read_matrix(&dir.join(format!("intrinsic/{name}.txt"))), memocc_core::Pose::IDENTITY.0);
    }
    let at640 = scannet_intrinsics(640, 480);
    assert!((at640.fx - 577.87).abs() < 1e-3 && at640.cx == 319.5 && at640.cy == 239.5);

    // grid.json round-trips and describes this scene.
    let grid_file = GridFile::read(&dir.join("gt/grid.json")).unwrap();
    assert_eq!(grid_file.grid(), grid);
    assert_eq!(grid_file.scene_from_world(), memocc_core::Pose::IDENTITY);
    assert_eq!((grid_file.frames, grid_file.label_space.as_str()), (4, "embodiedscan-80"));
    let generator = grid_file.generator.clone().unwrap();
    assert_eq!(generator["name"], "memocc-synth");
    assert_eq!(generator["seed"], 3);
    let copy = dir.join("grid-copy.json");
    grid_file.write(&copy).unwrap();
    assert_eq!(GridFile::read(&copy).unwrap(), grid_file);
    std::fs::remove_file(&copy).unwrap();

    // Ground truth: numpy-compatible arrays consistent with the room.
    let room = Room::generate(opts.seed, &grid);
    let (shape, rows): (Vec<u64>, Vec<i64>) = read_npy(&dir.join("gt/occupancy.npy")).unwrap();
    assert_eq!(shape.len(), 2);
    assert_eq!(shape[1], 4);
    assert_eq!(shape[0] as usize, info.occupied_voxels);
    let want_rows: Vec<i64> = occupancy_rows(&grid, &occupancy_dense(&room, &grid)).into_iter().flatten().collect();
    assert_eq!(rows, want_rows);
    for r in rows.chunks_exact(4) {
        assert!((0..3).all(|a| r[a] >= 0 && r[a] < grid.dims[a] as i64) && (1..=80).contains(&r[3]), "row {r:?}");
    }
    let mut classes: Vec<u32> = rows.chunks_exact(4).map(|r| r[3] as u32).collect();
    classes.sort_unstable();
    classes.dedup();
    assert_eq!(classes, info.classes_present);
    let npy = std::fs::read(dir.join("gt/occupancy.npy")).unwrap();
    let header = String::from_utf8_lossy(&npy[..128.min(npy.len())]);
    assert!(npy.starts_with(b"\x93NUMPY") && header.contains("'descr': '<i8'") && header.contains("'fortran_order': False"), "{header}");
    let (vshape, masks): (Vec<u64>, Vec<bool>) = read_npy(&dir.join("gt/visible_occupancy.npy")).unwrap();
    assert_eq!(vshape, vec![4, 40, 40, 16]);

    // Per frame: files against a fresh render with the true pose.
    let poses = trajectory(&room, opts.frames, opts.seed);
    let n = grid.voxel_count();
    let (mut wrong, mut labelled) = (0u64, 0u64);
    for (i, pose) in poses.iter().enumerate() {
        let written = common::read_matrix(&dir.join(format!("pose/{i}.txt")));
        for r in 0..4 {
            for c in 0..4 {
                assert!((written[r][c] - pose.0[r][c]).abs() <= 5.1e-7, "pose {i}[{r}][{c}]");
            }
        }
        let r = render(&room, pose, &k, w, h);
        assert_eq!(luma16(&dir.join(format!("label-filt/{i}.png"))), r.labels);
        let pred = luma16(&dir.join(format!("label-pred/{i}.png")));
        labelled += r.labels.iter().filter(|&&l| l != 0).count() as u64;
        wrong += r.labels.iter().zip(&pred).filter(|(a, b)| a != b).count() as u64;
        let depth = luma16(&dir.join(format!("depth/{i}.png")));
        let valid = depth.iter().filter(|&&d| d > 0).count();
        assert!(valid > depth.len() / 2, "frame {i}: only {valid} depth readings");
        for (j, &d) in depth.iter().enumerate() {
            if d > 0 {
                let err = (d as f32 / 1000.0 - r.depth[j]).abs();
                assert!(r.depth[j] > 0.0 && err < 6.0 * memocc_synth::noise::depth_sigma(r.depth[j]) + 0.001, "frame {i} pixel {j}: {d} mm for {} m", r.depth[j]);
            }
        }
        let colour = image::open(dir.join(format!("color/{i}.jpg"))).unwrap();
        assert_eq!((colour.width(), colour.height(), colour.color()), (w, h, image::ColorType::Rgb8));
        assert_eq!(&masks[i * n..(i + 1) * n], &visibility(&r, pose, &k, &grid)[..], "frame {i}: visibility mask");
    }
    assert_eq!(info.frames, 4);
    assert!((info.label_pixel_disagreement - wrong as f64 / labelled as f64).abs() < 1e-12);
    assert!((info.label_pixel_disagreement - 0.2).abs() < 0.05, "{}", info.label_pixel_disagreement);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pose_noise_reaches_only_the_written_poses() {
    let dir = common::temp_dir("pose-noise");
    let clean = SynthOptions { seed: 5, frames: 12, width: 96, height: 72, ..Default::default() };
    let noisy = SynthOptions { pose_noise: Some((0.05, 2.0)), ..clean.clone() };
    generate(&clean, &dir.join("clean"), &|_, _| {}).unwrap();
    generate(&noisy, &dir.join("noisy"), &|_, _| {}).unwrap();
    let (mut dt, mut da) = (0.0f64, 0.0f64);
    for f in common::files(&dir.join("clean")) {
        let (a, b) = (std::fs::read(dir.join("clean").join(&f)).unwrap(), std::fs::read(dir.join("noisy").join(&f)).unwrap());
        let name = f.to_string_lossy();
        if name.starts_with("pose") {
            let (p, q) = (common::read_matrix(&dir.join("clean").join(&f)), common::read_matrix(&dir.join("noisy").join(&f)));
            dt += ((0..3).map(|r| (p[r][3] - q[r][3]).powi(2)).sum::<f64>() / 3.0).sqrt();
            let tr: f64 = (0..3).map(|c| (0..3).map(|r| p[r][c] * q[r][c]).sum::<f64>()).sum();
            da += ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        } else if !name.ends_with("grid.json") {
            assert!(a == b, "{name} changed with pose noise");
        }
    }
    let (dt, da) = (dt / 12.0, da / 12.0);
    println!("mean translation noise {dt:.3} m per axis, rotation {da:.2} degrees");
    // Per-axis sigma 0.05 m; |N(0, 2 deg)| averages 1.6 degrees.
    assert!((0.02..0.08).contains(&dt), "{dt}");
    assert!((0.8..2.6).contains(&da), "{da}");
    let _ = std::fs::remove_dir_all(&dir);
}
