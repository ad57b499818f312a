//! Frames that must not be fused are refused without touching the map, on both
//! backends; the CLI's `weights prior` reproduces the shipped asset; the 7-Scenes reader
//! reads the real frames in ../shared/data.

mod support;


use memocc_core::{MapperConfig, Weights};
use memocc_io::FrameSource;
use support::*;

#[test]
fn lost_tracking_and_wrong_sizes_are_refused_and_change_nothing() {
    let config = MapperConfig::new(Room::grid(), ROOM_CLASSES, Weights::prior(ROOM_CLASSES as usize + 2));
    let room = Room::new();
    let good = render(&room, orbit(4)[0], &RenderOptions::default(), &mut Rng(1));
    let mut lost = good.clone();
    lost.camera_to_world.0[1][3] = f64::NEG_INFINITY; // ScanNet's lost-tracking pose
    let mut short = good.clone();
    short.depth.as_mut().unwrap().pop();
    for mut mapper in both_mappers(&config) {
        mapper.integrate(&good).unwrap();
        let before = (mapper.read_state().unwrap(), mapper.read_labels().unwrap());
        for (bad, why) in [(&lost, "non-finite"), (&short, "depth has")] {
            let err = mapper.integrate(bad).unwrap_err().to_string();
            assert!(err.contains(why), "{}: error '{err}' should say '{why}'", mapper.backend());
        }
        assert!(before == (mapper.read_state().unwrap(), mapper.read_labels().unwrap()), "{}: a refused frame changed the map", mapper.backend());
    }
}

#[test]
fn weights_prior_command_writes_the_shipped_asset() {
    let out = std::env::temp_dir().join(format!("memocc-prior-{}.safetensors", std::process::id()));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_memocc"))
        .args(["weights", "prior", "--classes", "80", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let written = std::fs::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    let shipped = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/weights/prior-embodiedscan80.safetensors")).unwrap();
    assert!(written == shipped, "assets/weights/prior-embodiedscan80.safetensors is stale: regenerate it with `memocc weights prior`");
}

#[test]
fn seven_scenes_reader_reads_the_real_frames() {
    let Some(dir) = shared_data("7scenes-redkitchen") else { return };
    let source = memocc_io::FrameFolder::open(&dir, &Default::default()).unwrap();
    assert_eq!(source.layout, memocc_io::Layout::SevenScenes);
    assert_eq!(source.len(), 1000);
    assert_eq!((source.intrinsics.fx, source.intrinsics.fy, source.intrinsics.cx, source.intrinsics.cy), (585.0, 585.0, 320.0, 240.0));
    let frame = source.load(0).unwrap();
    assert_eq!((frame.width, frame.height), (640, 480));
    assert!((frame.camera_to_world.0[0][3] - -0.34045634).abs() < 1e-7, "first pose t_x = {}", frame.camera_to_world.0[0][3]);
    let depth = frame.depth.unwrap();
    let valid: Vec<f32> = depth.iter().copied().filter(|&d| d > 0.0).collect();
    assert!(valid.len() > 200_000, "only {} valid depth pixels", valid.len());
    // 65535 ("no reading") must not survive as 65.535 m.
    assert!(valid.iter().all(|&d| d < 10.0), "max depth {}", valid.iter().cloned().fold(0.0, f32::max));
    let g = source.gravity.unwrap();
    assert!((g[1] - 0.904425621).abs() < 1e-9);
    // The scene frame turns gravity to -z.
    let r = source.scene_from_world().0;
    let down: Vec<f64> = (0..3).map(|i| (0..3).map(|j| r[i][j] * g[j]).sum()).collect();
    assert!(down[0].abs() < 1e-9 && down[1].abs() < 1e-9 && (down[2] + 1.0).abs() < 1e-6, "{down:?}");
}

#[test]
fn three_d_match_reads_intrinsics_from_the_folder_above() {
    let Some(dir) = shared_data("nvblox-testdata/3dmatch/seq-01") else { return };
    let source = memocc_io::FrameFolder::open(&dir, &Default::default()).unwrap();
    let names: Vec<String> = (0..source.len()).map(|i| source.frame_name(i)).collect();
    assert_eq!(names, ["frame-000000", "frame-000001", "frame-000002", "frame-000116", "frame-000422"]);
    assert!((source.intrinsics.fx - 570.342_2).abs() < 1e-4);
    let depth = source.load(0).unwrap().depth.unwrap();
    let max = depth.iter().cloned().fold(0.0, f32::max);
    assert!((max - 7.835).abs() < 1e-4, "3DMatch seq-01 frame 0 max depth is 7.835 m, read {max}");
}

#[test]
fn replica_reader_applies_the_depth_scale_and_reads_traj() {
    let Some(dir) = shared_data("nvblox-testdata/replica/office0") else { return };
    let source = memocc_io::FrameFolder::open(&dir, &Default::default()).unwrap();
    assert_eq!(source.layout, memocc_io::Layout::Replica);
    assert_eq!(source.len(), 4);
    assert_eq!(source.depth_scale, 6553.5);
    assert_eq!((source.intrinsics.fx, source.intrinsics.cx, source.intrinsics.cy), (600.0, 599.5, 339.5));
    let frame = source.load(0).unwrap();
    assert_eq!((frame.width, frame.height), (1200, 680));
    // Pose 0 is line 1 of traj.txt.
    let first_line = std::fs::read_to_string(dir.join("traj.txt")).unwrap().lines().next().unwrap().to_string();
    let v: Vec<f64> = first_line.split_whitespace().map(|t| t.parse().unwrap()).collect();
    assert_eq!(frame.camera_to_world.0[0][3], v[3]);
    assert_eq!(frame.camera_to_world.0[2][1], v[9]);
    // Raw 16-bit values over 6553.5: a synthetic office is 0.5-10 m deep, not 6553 m.
    let depth = frame.depth.unwrap();
    let valid: Vec<f32> = depth.into_iter().filter(|&d| d > 0.0).collect();
    let max = valid.iter().cloned().fold(0.0, f32::max);
    assert!(valid.len() > 500_000 && max > 1.0 && max < 10.0, "{} valid pixels, max {max} m", valid.len());
    let raw = image::open(dir.join("results/depth000000.png")).unwrap().into_luma16();
    let (x, y) = (600, 340);
    let d = source.load(0).unwrap().depth.unwrap()[(y * 1200 + x) as usize];
    assert_eq!(d, raw.get_pixel(x, y).0[0] as f32 / 6553.5);
}
