//! `memocc run` on frame folders the tests write themselves (ScanNet layout with raw
//! label ids, a lost-tracking pose and an axisAlignment), on the real 7-Scenes frames,
//! and on bad input: each case names the file and the problem, a normal run skips and
//! counts, `--strict` stops, and no partial output is left behind.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use memocc_core::{Frame, Semantics};
use memocc_io::npy::read_npy;
use support::*;

const TSV: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/scannet-meta/scannetv2-labels.combined.tsv");

/// Room classes to raw ScanNet ids, as the TSV's `id` column has them (wall 1,
/// floor 3, table 4, cabinet 7, box 26).
fn raw_id(room_label: u16) -> u16 {
    match room_label {
        1 => 3,
        2 => 1,
        3 => 4,
        4 => 7,
        5 => 26,
        _ => 0,
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("memocc-run-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_matrix(path: &Path, m: &[[f64; 4]; 4]) {
    let text: String = m.iter().map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3])).collect();
    std::fs::write(path, text).unwrap();
}

fn write_png16(path: &Path, w: u32, h: u32, data: Vec<u16>) {
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, data).unwrap().save(path).unwrap();
}

/// A ScanNet export of the test room: `frames` frames, raw label ids, colour JPEGs, an
/// axisAlignment (a 90-degree turn about z, undone by `scene_from_world`).
fn scannet_fixture(name: &str, frames: usize) -> (PathBuf, Vec<Frame>) {
    let dir = temp(name);
    for sub in ["color", "depth", "pose", "intrinsic", "label-filt"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let room = Room::new();
    let mut rng = Rng(4);
    let opts = RenderOptions::default();
    let k = intrinsics(opts.width, opts.height);
    let kmat = [[k.fx as f64, 0.0, k.cx as f64, 0.0], [0.0, k.fy as f64, k.cy as f64, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    write_matrix(&dir.join("intrinsic/intrinsic_depth.txt"), &kmat);
    write_matrix(&dir.join("intrinsic/intrinsic_color.txt"), &kmat);
    // World = scene turned by -90 degrees about z; axisAlignment turns it back.
    let align = [[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let flat: Vec<String> = align.iter().flatten().map(|v| v.to_string()).collect();
    std::fs::write(dir.join(format!("{name}.txt")), format!("colorHeight = 48\naxisAlignment = {}\n", flat.join(" "))).unwrap();
    let world_from_scene = memocc_core::Pose(align).rigid_inverse();
    let mut rendered = Vec::new();
    for (i, pose) in orbit(frames).into_iter().enumerate() {
        let frame = render(&room, pose, &opts, &mut rng);
        let depth_mm: Vec<u16> = frame.depth.as_ref().unwrap().iter().map(|&d| (d * 1000.0).round() as u16).collect();
        write_png16(&dir.join(format!("depth/{i}.png")), opts.width, opts.height, depth_mm);
        let Semantics::Labels(labels) = &frame.semantics else { unreachable!() };
        write_png16(&dir.join(format!("label-filt/{i}.png")), opts.width, opts.height, labels.iter().map(|&l| raw_id(l)).collect());
        image::RgbImage::from_pixel(opts.width, opts.height, image::Rgb([120, 90, 60])).save(dir.join(format!("color/{i}.jpg"))).unwrap();
        write_matrix(&dir.join(format!("pose/{i}.txt")), &world_from_scene.mul(&pose).0);
        rendered.push(frame);
    }
    (dir, rendered)
}

fn memocc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_memocc")).args(args).env("XDG_RUNTIME_DIR", std::env::temp_dir()).output().unwrap()
}

fn run_ok(scene: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu"];
    args.extend_from_slice(extra);
    let o = memocc(&args);
    assert!(o.status.success(), "memocc {args:?} failed:\n{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap()
}

fn run_err(scene: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu"];
    args.extend_from_slice(extra);
    let o = memocc(&args);
    assert!(!o.status.success(), "memocc {args:?} should have failed");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn no_temp_files(dir: &Path) {
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp-"), "partial file {name} left in {}", dir.display());
        }
    }
}

#[test]
fn scannet_fixture_maps_with_labels_through_the_table_and_the_alignment() {
    if !Path::new(TSV).exists() {
        assert!(std::env::var("CI").is_err(), "CI needs ../shared/data");
        return eprintln!("SKIPPED: {TSV} is absent");
    }
    let (scene, _) = scannet_fixture("scene0001_00", 6);
    // Frame 2 lost tracking, as ScanNet writes it.
    std::fs::write(scene.join("pose/2.txt"), "-inf -inf -inf -inf\n".repeat(4)).unwrap();
    let out = scene.join("out");
    let grid = "-2,-2,-0.2,0.2,20,20,12";
    let summary = run_ok(&scene, &out, &["--label-map", TSV, &format!("--grid={grid}")]);
    assert_eq!(summary["frames"]["read"], 6);
    assert_eq!(summary["frames"]["fused"], 5);
    let reason = summary["frames"]["skipped_frames"][0]["reason"].as_str().unwrap();
    assert!(reason.contains("pose/2.txt") && reason.contains("non-finite"), "{reason}");

    // Through the table and the alignment, the floor is EmbodiedScan "floor" (1) at the
    // bottom of the room and the table (6) stands where the room has it.
    let (shape, semantic): (_, Vec<u8>) = read_npy(&out.join("semantic.npy")).unwrap();
    assert_eq!(shape, vec![20, 20, 12]);
    let g = Room::grid();
    // The floor (z = 0) lies on a voxel face: the TSDF geometry gives it to the voxel
    // whose centre is behind it, the layer below.
    let floor = g.voxel_of_point([0.1, -1.0, -0.05]).unwrap();
    let table = g.voxel_of_point([0.6, 0.0, 0.65]).unwrap();
    assert_eq!(semantic[g.voxel_index(floor[0], floor[1], floor[2])], 1, "floor voxel");
    assert_eq!(semantic[g.voxel_index(table[0], table[1], table[2])], 6, "table top voxel");
    let classes: std::collections::BTreeSet<u8> = semantic.iter().copied().filter(|&l| l != 0 && l != 255).collect();
    assert!(classes.is_subset(&[1, 2, 4, 6, 20, 81].into()), "{classes:?}");
    no_temp_files(&out);
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn bad_frames_are_skipped_and_counted_or_stop_a_strict_run() {
    let (scene, _) = scannet_fixture("scene0002_00", 8);
    let grid = ["--grid=-2,-2,-0.2,0.2,20,20,12", "--no-labels"];
    // One bad file of each kind (the labels are off: geometry only).
    std::fs::write(scene.join("color/1.jpg"), &std::fs::read(scene.join("color/1.jpg")).unwrap()[..200]).unwrap();
    image::GrayImage::from_pixel(64, 48, image::Luma([9])).save(scene.join("depth/3.png")).unwrap();
    std::fs::write(scene.join("pose/4.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 0\n").unwrap();
    std::fs::write(scene.join("pose/5.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 NaN\n0 0 0 1\n").unwrap();
    std::fs::remove_file(scene.join("depth/6.png")).unwrap();
    let out = scene.join("out");
    let summary = run_ok(&scene, &out, &grid);
    assert_eq!((summary["frames"]["read"].as_u64(), summary["frames"]["fused"].as_u64()), (Some(8), Some(3)));
    let reasons: Vec<String> = summary["frames"]["skipped_frames"].as_array().unwrap().iter().map(|s| s["reason"].as_str().unwrap().to_string()).collect();
    let expect = [("color/1.jpg", "decode"), ("depth/3.png", "16-bit"), ("pose/4.txt", "expected 16 numbers, found 12"), ("pose/5.txt", "non-finite"), ("depth/6.png", "missing")];
    for ((file, problem), reason) in expect.iter().zip(&reasons) {
        assert!(reason.contains(file) && reason.contains(problem), "'{reason}' should name {file} and '{problem}'");
    }
    for f in ["occupancy.npy", "semantic.npy", "confidence.npy", "map.ply", "topdown.png", "slices.png", "summary.json", "grid.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // grid.json says the grid the outputs index and the frame they are in.
    let written = read_grid_json(&out);
    assert_eq!((written["dims"].clone(), written["scene_from_world"].clone()), (serde_json::json!([20, 20, 12]), fixture_alignment()));
    no_temp_files(&out);

    // --strict stops at the first bad frame, names it, and writes nothing.
    let strict_out = scene.join("strict");
    let err = run_err(&scene, &strict_out, &[&grid[..], &["--strict"]].concat());
    assert!(err.contains("color/1.jpg") && err.contains("--strict"), "{err}");
    assert!(!strict_out.join("summary.json").exists() && !strict_out.join("occupancy.npy").exists());
    no_temp_files(&strict_out);
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn a_full_brick_pool_is_counted_in_the_summary_and_said_on_stderr() {
    let (scene, _) = scannet_fixture("scene0030_00", 4);
    let grid = "--grid=-2,-2,-0.2,0.2,20,20,12"; // 3 x 3 x 2 bricks
    let out = scene.join("out");
    let summary = run_ok(&scene, &out, &[grid, "--no-labels"]);
    let pool = &summary["brick_pool"];
    assert_eq!((pool["slots"].as_u64(), pool["grid_bricks"].as_u64(), pool["refused"].as_u64()), (Some(18), Some(18), Some(0)), "{pool}");
    assert!(pool["used"].as_u64().unwrap() > 0);
    let args = ["run", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", grid, "--no-labels", "--pool-bricks", "3"];
    let o = memocc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("brick pool (3 slots) was full") && stderr.contains("--pool-bricks"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["brick_pool"]["used"], 3);
    assert!(summary["brick_pool"]["refused"].as_u64().unwrap() > 0);
    let err = run_err(&scene, &out, &[grid, "--no-labels", "--pool-bricks", "19"]);
    assert!(err.contains("a pool of 19 brick slots: expected 1..=18"), "{err}");
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn bad_folders_and_labels_are_refused_with_the_file_named() {
    let empty = temp("empty");
    let err = run_err(&empty, &empty.join("out"), &[]);
    assert!(err.contains(empty.to_str().unwrap()) && err.contains("not a ScanNet"), "{err}");

    let (scene, _) = scannet_fixture("scene0003_00", 3);
    std::fs::remove_file(scene.join("intrinsic/intrinsic_depth.txt")).unwrap();
    let err = run_err(&scene, &scene.join("out"), &["--no-labels"]);
    assert!(err.contains("intrinsic_depth.txt"), "{err}");

    // Raw ScanNet ids without a table are refused rather than read as classes.
    let (scene, _) = scannet_fixture("scene0004_00", 3);
    let err = run_err(&scene, &scene.join("out"), &[]);
    assert!(err.contains("label-filt") && err.contains("--label-map"), "{err}");

    if Path::new(TSV).exists() {
        // A label image of the wrong shape, and an id the table does not have.
        image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(30, 30, image::Luma([4u16])).save(scene.join("label-filt/0.png")).unwrap();
        write_png16(&scene.join("label-filt/1.png"), 64, 48, vec![9999; 64 * 48]);
        let summary = run_ok(&scene, &scene.join("out"), &["--label-map", TSV, "--grid=-2,-2,-0.2,0.2,20,20,12"]);
        let reasons: Vec<&str> = summary["frames"]["skipped_frames"].as_array().unwrap().iter().map(|s| s["reason"].as_str().unwrap()).collect();
        assert!(reasons[0].contains("label-filt/0.png") && reasons[0].contains("30x30"), "{}", reasons[0]);
        assert!(reasons[1].contains("label-filt/1.png") && reasons[1].contains("9999"), "{}", reasons[1]);
        // Labels at half resolution (same aspect) are resampled, not refused.
        let half: Vec<u16> = vec![4; 32 * 24];
        write_png16(&scene.join("label-filt/0.png"), 32, 24, half);
        write_png16(&scene.join("label-filt/1.png"), 64, 48, vec![4; 64 * 48]);
        let summary = run_ok(&scene, &scene.join("out2"), &["--label-map", TSV, "--grid=-2,-2,-0.2,0.2,20,20,12"]);
        assert_eq!(summary["frames"]["fused"], 3);
    }
    std::fs::remove_dir_all(&empty).unwrap();
}

#[test]
fn seven_scenes_redkitchen_maps_all_frames_with_an_auto_grid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/7scenes-redkitchen");
    if !dir.exists() {
        assert!(std::env::var("CI").is_err(), "CI needs ../shared/data");
        return eprintln!("SKIPPED: {} is absent", dir.display());
    }
    let out = temp("redkitchen");
    let mut args = vec!["run", dir.to_str().unwrap(), "--grid", "auto", "--voxel", "0.05", "--out", out.to_str().unwrap()];
    if support::gpu().is_none() {
        args.extend(["--backend", "cpu"]);
    }
    let o = memocc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!((summary["frames"]["read"].as_u64(), summary["frames"]["fused"].as_u64()), (Some(1000), Some(1000)));
    let (shape, rows): (_, Vec<i64>) = read_npy(&out.join("occupancy.npy")).unwrap();
    let occupied = shape[0] as usize;
    assert!(occupied > 1000, "only {occupied} occupied voxels");

    // map.ply: a valid binary PLY with a cube (8 vertices) per occupied voxel, inside
    // the bounds of the depth points of the frames.
    let ply = std::fs::read(out.join("map.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&ply[..end]).unwrap();
    assert!(header.contains("format binary_little_endian 1.0"));
    assert!(header.contains(&format!("element vertex {}\n", occupied * 8)), "{header}");
    assert_eq!(ply.len() - end, occupied * 8 * 16 + occupied * 12 * 13);
    let grid = &summary["grid"];
    let voxel = grid["voxel"].as_f64().unwrap() as f32;
    let source = memocc_io::FrameFolder::open(&dir, &Default::default()).unwrap();
    let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
    for i in (0..1000).step_by(50) {
        use memocc_io::FrameSource;
        let f = source.load(i).unwrap();
        let rows_sc = source.scene_from_world().mul(&f.camera_to_world).rows_f32();
        for (p, &d) in f.depth.as_ref().unwrap().iter().enumerate().step_by(13) {
            if d > 0.0 && d <= 5.0 {
                let (x, y) = ((p % 640) as f32, (p / 640) as f32);
                let s = memocc_core::Pose::apply_rows(&rows_sc, [(x - 320.0) / 585.0 * d, (y - 240.0) / 585.0 * d, d]);
                for a in 0..3 {
                    lo[a] = lo[a].min(s[a]);
                    hi[a] = hi[a].max(s[a]);
                }
            }
        }
    }
    for v in 0..occupied * 8 {
        for a in 0..3 {
            let at = end + v * 16 + a * 4;
            let x = f32::from_le_bytes(ply[at..at + 4].try_into().unwrap());
            assert!(x >= lo[a] - 2.0 * voxel && x <= hi[a] + 2.0 * voxel, "vertex {v} axis {a} at {x} outside the points' [{}, {}]", lo[a], hi[a]);
        }
    }
    // Occupied voxels are where the points are: their rows index the auto grid.
    assert!(rows.chunks(4).all(|r| r[3] == 1), "geometry only: every occupied voxel is class 1");
    for f in ["semantic.npy", "confidence.npy", "topdown.png", "slices.png", "render.png"] {
        assert!(out.join(f).is_file());
    }
    // Geometry only: mesh.ply keeps the frames' colours (not one class colour), and it
    // reads back as written.
    let mesh = memocc_io::mesh_ply::read_mesh_ply(&out.join("mesh.ply")).unwrap();
    let brown = mesh.colors.iter().filter(|&&c| c == memocc_core::class_colour(1)).count();
    assert!(mesh.triangles.len() > 10_000 && brown * 10 < mesh.colors.len(), "{brown} of {} vertices in class 1's colour", mesh.colors.len());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn probabilities_and_features_from_npy_folders() {
    let (scene, frames) = scannet_fixture("scene0005_00", 4);
    let (w, h, k) = (64usize, 48usize, 80usize);
    // EmbodiedScan ids of the room's classes, and a feature slot for each.
    let embodied = |l: u16| [0usize, 1, 2, 6, 4, 20, 0][l as usize];
    std::fs::create_dir_all(scene.join("probs")).unwrap();
    std::fs::create_dir_all(scene.join("features")).unwrap();
    for (i, f) in frames.iter().enumerate() {
        let Semantics::Labels(labels) = &f.semantics else { unreachable!() };
        // Probabilities as (K, H, W): 0.8 on the true class, the rest spread thin.
        let mut probs = vec![0.2f32 / k as f32; k * h * w];
        for (p, &l) in labels.iter().enumerate() {
            if embodied(l) > 0 {
                probs[(embodied(l) - 1) * h * w + p] += 0.8;
            }
        }
        memocc_io::npy::write_npy(&scene.join(format!("probs/{i}.npy")), &[k as u64, h as u64, w as u64], &probs).unwrap();
        // Features as (H, W, 4): one-hot of floor, wall, table, anything else.
        let features: Vec<f32> = labels.iter().flat_map(|&l| {
            let slot = match l { 1 => 0, 2 => 1, 3 => 2, _ => 3 };
            (0..4).map(move |j| if j == slot { 2.0 } else { 0.0 })
        }).collect();
        memocc_io::npy::write_npy(&scene.join(format!("features/{i}.npy")), &[h as u64, w as u64, 4], &features).unwrap();
    }
    let grid = "--grid=-2,-2,-0.2,0.2,20,20,12";
    let g = Room::grid();
    let table = g.voxel_of_point([0.6, 0.0, 0.65]).unwrap();
    let table = g.voxel_index(table[0], table[1], table[2]);

    let summary = run_ok(&scene, &scene.join("out-probs"), &["--probs", "probs", grid]);
    assert_eq!(summary["frames"]["fused"], 4);
    let (_, semantic): (_, Vec<u8>) = read_npy(&scene.join("out-probs/semantic.npy")).unwrap();
    assert_eq!(semantic[table], 6, "probabilities put the table top in class table");

    // A head that maps the four features to floor, wall, table, box; free space (zero
    // features) falls to the empty class through the biases.
    let mut weights = memocc_core::Weights::prior(4);
    let mut head = memocc_core::Head { w: vec![0.0; 81 * 4], b: vec![0.0; 81] };
    head.b[0] = 0.5;
    for (slot, class) in [1usize, 2, 6, 20].into_iter().enumerate() {
        head.w[class * 4 + slot] = 1.0;
    }
    weights.head = Some(head);
    weights.meta.kind = memocc_core::WeightsKind::Trained;
    let weights_path = scene.join("head.safetensors");
    weights.save(&weights_path).unwrap();
    let summary = run_ok(&scene, &scene.join("out-features"), &["--features", "features", "--weights", weights_path.to_str().unwrap(), grid]);
    assert_eq!(summary["frames"]["fused"], 4);
    let (_, semantic): (_, Vec<u8>) = read_npy(&scene.join("out-features/semantic.npy")).unwrap();
    assert_eq!(semantic[table], 6, "the head maps the table's features to class table");
    let floor = g.voxel_of_point([0.1, -1.0, -0.05]).unwrap();
    assert_eq!(semantic[g.voxel_index(floor[0], floor[1], floor[2])], 1);

    // Features without a head are refused, naming the need.
    let err = run_err(&scene, &scene.join("out-nohead"), &["--features", "features", grid]);
    assert!(err.contains("head"), "{err}");
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn half_the_frames_without_depth_are_counted_and_shards_split_scene_lists() {
    let (scene, _) = scannet_fixture("scene0006_00", 6);
    for i in [1, 3, 5] {
        std::fs::remove_file(scene.join(format!("depth/{i}.png"))).unwrap();
    }
    let summary = run_ok(&scene, &scene.join("out"), &["--no-labels", "--grid=-2,-2,-0.2,0.2,20,20,12"]);
    assert_eq!((summary["frames"]["read"].as_u64(), summary["frames"]["fused"].as_u64()), (Some(6), Some(3)));
    assert_eq!(summary["frames"]["skip_reasons"]["missing: this frame has no depth image"], 3, "{}", summary["frames"]);

    // Three scenes in two shards: shard 0 takes scenes 0 and 2, shard 1 scene 1.
    let (b, _) = scannet_fixture("scene0007_00", 2);
    let (c, _) = scannet_fixture("scene0008_00", 2);
    let list = scene.join("scenes.txt");
    std::fs::write(&list, format!("# three scenes\n{}\n{}\n{}\n", scene.display(), b.display(), c.display())).unwrap();
    let out = scene.join("shards");
    for shard in ["0/2", "1/2"] {
        let o = memocc(&["run", "--scenes", list.to_str().unwrap(), "--shard", shard, "--out", out.to_str().unwrap(), "--backend", "cpu", "--no-labels", "--grid=-2,-2,-0.2,0.2,20,20,12"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stderr = String::from_utf8_lossy(&o.stderr);
        let expect = if shard == "0/2" { "2 of 3 scenes" } else { "1 of 3 scenes" };
        assert!(stderr.contains(expect), "{stderr}");
    }
    for d in [&scene, &b, &c] {
        let name = d.file_name().unwrap();
        assert!(out.join(name).join("summary.json").is_file(), "{name:?} has no output");
    }
    let o = memocc(&["run", "--scenes", list.to_str().unwrap(), "--shard", "2/2", "--out", out.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("0 <= i < n"));
    for d in [&scene, &b, &c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// grid.json of an output folder: its grid dims and its scene_from_world rows.
fn read_grid_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("grid.json")).unwrap()).unwrap()
}

/// The fixture's axisAlignment (scene_from_world) as grid.json rows.
fn fixture_alignment() -> serde_json::Value {
    serde_json::json!([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
}

#[test]
fn export_volume_writes_colour_mesh_occupancy_and_project_vote_labels() {
    let (scene, _) = scannet_fixture("scene0009_00", 4);
    let out = scene.join("volume");
    let o = memocc(&["export-volume", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu", "--no-labels", "--voxel", "0.1", "--trunc", "0.15"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let grid = read_grid_json(&out);
    assert_eq!(grid["scene_from_world"], fixture_alignment());
    let dims: Vec<u64> = grid["dims"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).collect();
    assert!(dims.iter().all(|d| d % 8 == 0), "the grid spans whole bricks: {dims:?}");
    let (shape, volume): (_, Vec<f32>) = read_npy(&out.join("volume.npy")).unwrap();
    assert_eq!(shape, [&[4u64][..], &dims].concat());
    let (shape, labels): (_, Vec<u8>) = read_npy(&out.join("labels.npy")).unwrap();
    assert_eq!(shape, dims);
    let n = labels.len();
    let occupied = (0..n).filter(|&i| volume[3 * n + i] == 1.0).count();
    assert!(occupied > 100, "only {occupied} voxels on the mesh");
    assert!((0..n).all(|i| volume[3 * n + i] == 0.0 || volume[3 * n + i] == 1.0));
    // Geometry only: project-vote labels the voxels near the surface "occupied" (1).
    let labelled = (0..n).filter(|&i| volume[3 * n + i] == 1.0 && labels[i] == 1).count();
    assert!(labelled * 2 > occupied, "{labelled} of {occupied} mesh voxels labelled occupied");
    let mut coloured = 0;
    for i in 0..n {
        if volume[i] > 0.0 {
            coloured += 1;
            // The fixture's colour images are all (120, 90, 60); JPEG moves them a little.
            for (ch, want) in [120.0, 90.0, 60.0].into_iter().enumerate() {
                assert!((volume[ch * n + i] * 255.0 - want).abs() < 6.0, "colour {ch} at {i}: {}", volume[ch * n + i] * 255.0);
            }
        }
    }
    assert!(coloured >= occupied, "{coloured} coloured voxels, {occupied} on the mesh");
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn tsdf_writes_mesh_bricks_grid_and_summary_and_refuses_bad_settings() {
    let (scene, _) = scannet_fixture("scene0010_00", 6);
    std::fs::write(scene.join("pose/2.txt"), "-inf -inf -inf -inf\n".repeat(4)).unwrap();
    // A colour image of another shape than its intrinsics (64 x 48) is refused, named;
    // one at half the size (same aspect) is resampled through its intrinsics.
    image::RgbImage::from_pixel(40, 40, image::Rgb([1, 2, 3])).save(scene.join("color/3.jpg")).unwrap();
    image::RgbImage::from_pixel(32, 24, image::Rgb([120, 90, 60])).save(scene.join("color/4.jpg")).unwrap();
    let out = scene.join("tsdf");
    let tsdf = |out: &Path, extra: &[&str]| memocc(&[&["tsdf", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--backend", "cpu"][..], extra].concat());
    let o = tsdf(&out, &["--voxel", "0.05", "--trunc", "0.1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!((summary["frames"]["read"].as_u64(), summary["frames"]["fused"].as_u64(), summary["frames"]["skipped"].as_u64()), (Some(6), Some(4), Some(2)));
    let reasons: Vec<&str> = summary["frames"]["skipped_frames"].as_array().unwrap().iter().map(|s| s["reason"].as_str().unwrap()).collect();
    assert!(reasons[0].contains("pose/2.txt") && reasons[0].contains("non-finite"), "{}", reasons[0]);
    assert!(reasons[1].contains("color/3.jpg") && reasons[1].contains("40x40"), "{}", reasons[1]);
    assert_eq!(summary["frames"]["skip_reasons"].as_object().unwrap().len(), 2);
    let bricks = summary["bricks"].as_u64().unwrap();
    assert!(bricks > 0 && summary["bytes_per_voxel"].as_f64().unwrap() > 0.0);

    // mesh.ply: a binary PLY whose header parses and whose body holds what it says.
    let ply = std::fs::read(out.join("mesh.ply")).unwrap();
    let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&ply[..end]).unwrap();
    let count = |element: &str| -> usize {
        header.lines().find_map(|l| l.strip_prefix(&format!("element {element} "))).unwrap().parse().unwrap()
    };
    let (vertices, faces) = (count("vertex"), count("face"));
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n") && vertices > 0 && faces > 0, "{header}");
    assert_eq!(ply.len() - end, vertices * 27 + faces * 13);
    assert_eq!(summary["mesh_vertices"].as_u64(), Some(vertices as u64));

    // grid.json: the bricks' bounding box at the TSDF voxel, in the scene frame.
    let grid = read_grid_json(&out);
    assert_eq!(grid["scene_from_world"], fixture_alignment());
    assert!((grid["voxel"].as_f64().unwrap() - 0.05).abs() < 1e-6);
    assert_eq!(grid["dims"], summary["grid"]["dims"]);
    let (shape, _): (_, Vec<f32>) = read_npy(&out.join("tsdf.npy")).unwrap();
    assert_eq!(shape, vec![bricks, 8, 8, 8]);
    let (shape, coords): (_, Vec<i32>) = read_npy(&out.join("brick_coords.npy")).unwrap();
    assert_eq!(shape, vec![bricks, 3]);
    let min_brick = coords.chunks(3).map(|c| c[0]).min().unwrap();
    assert!((grid["min"][0].as_f64().unwrap() - min_brick as f64 * 0.4).abs() < 1e-4);
    let (shape, _): (_, Vec<u8>) = read_npy(&out.join("color.npy")).unwrap();
    assert_eq!(shape, vec![bricks, 8, 8, 8, 3]);
    no_temp_files(&out);

    // --strict stops at the lost-tracking pose.
    let o = tsdf(&scene.join("strict"), &["--strict"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("pose/2.txt"));
    // Settings that cannot give a surface are refused before any frame is read.
    for (flags, needle) in [(["--voxel", "0"], "--voxel"), (["--voxel", "2"], "--voxel"), (["--trunc", "0.01"], "--trunc"), (["--trunc", "5"], "--trunc")] {
        let o = tsdf(&scene.join("bad"), &flags);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{flags:?}: {err}");
        assert!(!scene.join("bad/summary.json").exists());
    }
    std::fs::remove_dir_all(&scene).unwrap();
}

#[test]
fn eval_seg_counts_over_all_images_and_names_bad_files() {
    let dir = temp("eval-seg");
    let (gt, pred) = (dir.join("gt"), dir.join("pred"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    // The hand count of memocc-core's unit test: K = 3 classes of nyu40 ids 1..=3.
    let png8 = |path: PathBuf, v: &[u8]| image::GrayImage::from_raw(3, 2, v.to_vec()).unwrap().save(path).unwrap();
    png8(gt.join("a.png"), &[1, 1, 2, 2, 0, 3]);
    png8(pred.join("a.png"), &[1, 2, 2, 2, 1, 0]);
    write_png16(&gt.join("b.png"), 3, 2, vec![3, 3, 3, 1, 0, 0]);
    write_png16(&pred.join("b.png"), 3, 2, vec![3, 3, 1, 1, 2, 5]);
    let json = dir.join("seg.json");
    let o = memocc(&["eval-seg", pred.to_str().unwrap(), gt.to_str().unwrap(), "--label-space", "nyu40", "--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(j["labelled_pixels"], 9);
    assert!((j["mean_iou"].as_f64().unwrap() - (0.5 + 2.0 / 3.0 + 0.5) / 3.0).abs() < 1e-12, "{j}");
    assert!((j["pixel_accuracy"].as_f64().unwrap() - 6.0 / 9.0).abs() < 1e-12);
    let per_class = j["per_class"].as_array().unwrap();
    assert_eq!(per_class.len(), 3, "classes 1, 2, 3 (the 5 falls on void): {per_class:?}");
    assert_eq!((per_class[1]["tp"].as_u64(), per_class[1]["gt"].as_u64(), per_class[1]["pred"].as_u64()), (Some(2), Some(2), Some(3)));

    // A prediction of another size, and a missing one, are errors naming the file.
    image::GrayImage::from_raw(2, 3, vec![1; 6]).unwrap().save(pred.join("b.png")).unwrap();
    let o = memocc(&["eval-seg", pred.to_str().unwrap(), gt.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("b.png") && err.contains("2x3"), "{err}");
    std::fs::remove_file(pred.join("b.png")).unwrap();
    let o = memocc(&["eval-seg", pred.to_str().unwrap(), gt.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("b.png") && err.contains("missing"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
