//! Scenes where furniture moves between visits: frames before the move frame are the
//! static scene's, frames from it on show the moved room, and the ground truth says
//! exactly what changed.

mod common;

use std::path::Path;

use memocc_core::GridSpec;
use memocc_io::grid_file::GridFile;
use memocc_io::npy::read_npy;
use memocc_synth::geometry::Aabb;
use memocc_synth::moves::{plan, VoxelChanges};
use memocc_synth::{generate, trajectory, Error, Role, Room, SynthOptions};
use serde_json::Value;

const SEED: u64 = 4;
const FRAMES: usize = 20;

fn small(moves: usize) -> SynthOptions {
    SynthOptions { seed: SEED, frames: FRAMES, width: 64, height: 48, moves, ..Default::default() }
}

fn read(dir: &Path, file: &str) -> Vec<u8> {
    std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(file).display()))
}

fn luma16(path: &Path) -> Vec<u16> {
    match image::open(path).unwrap() {
        image::DynamicImage::ImageLuma16(img) => img.into_raw(),
        other => panic!("{}: {:?}, expected 16-bit grey", path.display(), other.color()),
    }
}

/// Dense labels from an occupancy.npy.
fn dense(path: &Path, grid: &GridSpec) -> Vec<u16> {
    let (shape, rows): (Vec<u64>, Vec<i64>) = read_npy(path).unwrap();
    assert_eq!(shape[1], 4);
    let mut out = vec![0u16; grid.voxel_count()];
    for r in rows.chunks(4) {
        out[grid.voxel_index(r[0] as u32, r[1] as u32, r[2] as u32)] = r[3] as u16;
    }
    out
}

fn aabb(v: &Value) -> Aabb {
    let p = |k: &str| -> [f32; 3] { std::array::from_fn(|a| v[k][a].as_f64().unwrap() as f32) };
    Aabb::new(p("min"), p("max"))
}

/// Does the voxel's cube reach into `b` grown by `margin`?
fn voxel_touches(grid: &GridSpec, index: usize, b: &Aabb, margin: f32) -> bool {
    let c = grid.voxel_centre(grid.voxel_coords(index));
    let h = grid.voxel / 2.0 + margin;
    (0..3).all(|a| c[a] + h >= b.min[a] && c[a] - h <= b.max[a])
}

#[test]
fn no_moves_writes_the_static_scene_and_clears_old_move_records() {
    let dir = common::temp_dir("moves-none");
    let (fresh, reused) = (dir.join("fresh"), dir.join("reused"));
    let noop = |_: usize, _: usize| {};
    let static_opts = SynthOptions { seed: SEED, frames: 6, width: 64, height: 48, ..Default::default() };
    assert_eq!(static_opts.moves, 0);
    assert_eq!(static_opts.move_frame, None);
    let info = generate(&static_opts, &fresh, &noop).unwrap();
    assert_eq!(info.moved, 0);
    assert!(!fresh.join("gt/moves.json").exists() && !fresh.join("gt/occupancy_before.npy").exists());
    let g = GridFile::read(&fresh.join("gt/grid.json")).unwrap().generator.unwrap();
    for key in ["moves", "move_frame", "moved"] {
        assert!(g.get(key).is_none(), "a static scene's grid.json has no {key:?}");
    }
    // A moving scene overwritten by the static one: the same folder as written fresh.
    generate(&SynthOptions { moves: 1, ..static_opts.clone() }, &reused, &noop).unwrap();
    assert!(reused.join("gt/moves.json").exists());
    generate(&static_opts, &reused, &noop).unwrap();
    let files = common::files(&fresh);
    assert_eq!(files, common::files(&reused));
    for f in &files {
        assert!(read(&fresh, f.to_str().unwrap()) == read(&reused, f.to_str().unwrap()), "{} differs", f.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn frames_before_the_move_are_the_static_ones_and_the_truth_records_the_change() {
    let dir = common::temp_dir("moves-frames");
    let (still, moving) = (dir.join("still"), dir.join("moving"));
    let noop = |_: usize, _: usize| {};
    let grid = GridSpec::EMBODIEDSCAN;
    generate(&small(0), &still, &noop).unwrap();
    let info = generate(&small(2), &moving, &noop).unwrap();
    assert_eq!(info.moved, 2);

    let record: Value = serde_json::from_slice(&read(&moving, "gt/moves.json")).unwrap();
    let frame = record["move_frame"].as_u64().unwrap() as usize;
    assert_eq!(frame, FRAMES / 2, "the default move frame is half the walk");
    assert_eq!(record["moved"], 2);
    assert_eq!(record["requested"], 2);
    let g = GridFile::read(&moving.join("gt/grid.json")).unwrap().generator.unwrap();
    assert_eq!((g["moves"].as_u64(), g["move_frame"].as_u64(), g["moved"].as_u64()), (Some(2), Some(frame as u64), Some(2)));

    // Before the move: the static scene, byte for byte. From it on: the same poses, and
    // the moved room in the images (some label image shows the moved class elsewhere).
    let objects = record["objects"].as_array().unwrap();
    let moved_classes: Vec<u16> = objects.iter().map(|o| o["class"].as_u64().unwrap() as u16).collect();
    let mut changed_frames = 0;
    for i in 0..FRAMES {
        let same = |d: &str, e: &str| read(&still, &format!("{d}/{i}.{e}")) == read(&moving, &format!("{d}/{i}.{e}"));
        assert!(same("pose", "txt"), "frame {i}: the walk does not depend on the moves");
        if i < frame {
            for (d, e) in [("color", "jpg"), ("depth", "png"), ("label-filt", "png"), ("label-pred", "png")] {
                assert!(same(d, e), "frame {i} (before the move): {d} differs from the static scene's");
            }
        } else {
            let (a, b) = (luma16(&still.join(format!("label-filt/{i}.png"))), luma16(&moving.join(format!("label-filt/{i}.png"))));
            let count = |l: &[u16], c: u16| l.iter().filter(|&&v| v == c).count();
            if moved_classes.iter().any(|&c| count(&a, c) != count(&b, c)) {
                changed_frames += 1;
                assert!(!same("depth", "png"), "frame {i}: labels changed but depth did not");
            }
        }
    }
    assert!(changed_frames > 0, "no frame after the move shows it");

    // Visibility: the static masks before the move, different ones after.
    let (shape, still_masks): (Vec<u64>, Vec<bool>) = read_npy(&still.join("gt/visible_occupancy.npy")).unwrap();
    let (shape2, moving_masks): (Vec<u64>, Vec<bool>) = read_npy(&moving.join("gt/visible_occupancy.npy")).unwrap();
    assert_eq!(shape, shape2);
    let n = grid.voxel_count();
    assert!(still_masks[..frame * n] == moving_masks[..frame * n], "masks before the move differ");
    assert!(still_masks[frame * n..] != moving_masks[frame * n..], "masks after the move are the static ones");

    // The truth: before = the static scene's occupancy; the final state differs from it
    // exactly as moves.json says, and only around the old and new places.
    assert!(read(&still, "gt/occupancy.npy") == read(&moving, "gt/occupancy_before.npy"));
    let (before, after) = (dense(&moving.join("gt/occupancy_before.npy"), &grid), dense(&moving.join("gt/occupancy.npy"), &grid));
    let total = VoxelChanges::between(&before, &after);
    let v = &record["voxels"];
    assert_eq!((v["vacated"].as_u64(), v["occupied"].as_u64(), v["relabelled"].as_u64()), (Some(total.vacated as u64), Some(total.occupied as u64), Some(total.relabelled as u64)));
    assert!(total.vacated > 0 && total.occupied > 0);
    let olds: Vec<Aabb> = objects.iter().map(|o| aabb(&o["old"])).collect();
    let news: Vec<Aabb> = objects.iter().map(|o| aabb(&o["new"])).collect();
    for i in 0..n {
        let (b, a) = (before[i], after[i]);
        if a == b {
            continue;
        }
        // A voxel's label is the majority of surface samples in it, so a change may
        // reach a quarter voxel (the sample spacing) past a box.
        let near = |boxes: &[Aabb]| boxes.iter().any(|x| voxel_touches(&grid, i, x, grid.voxel / 4.0));
        if a == 0 {
            assert!(near(&olds), "voxel {i} vacated away from every old place");
            assert!(moved_classes.contains(&b) || objects.iter().any(|o| o["carried"].as_array().unwrap().iter().any(|c| c["class"] == b as u64)));
        } else if b == 0 {
            assert!(near(&news), "voxel {i} newly occupied away from every new place");
        } else {
            assert!(near(&olds) || near(&news), "voxel {i} relabelled away from the moves");
        }
    }
    for (old, new) in olds.iter().zip(&news) {
        assert!(old.footprint_gap(new) > 0.0, "a move must leave its old footprint");
        assert!((old.min[2] - new.min[2]).abs() < 1e-5 && (old.max[2] - new.max[2]).abs() < 1e-5, "moves keep heights");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn moved_groups_keep_clear_of_everything_and_are_deterministic() {
    let grid = GridSpec::EMBODIEDSCAN;
    for seed in [0u64, 1, 2, 3, 5] {
        let room = Room::generate(seed, &grid);
        let poses = trajectory(&room, FRAMES, seed);
        let m = plan(&room, &poses, 3, FRAMES / 2, seed, &grid);
        assert!(!m.moves.is_empty(), "seed {seed}: nothing moved");
        let again = plan(&room, &poses, 3, FRAMES / 2, seed, &grid);
        assert_eq!(m.moves.iter().map(|x| (x.objects.clone(), x.new)).collect::<Vec<_>>(), again.moves.iter().map(|x| (x.objects.clone(), x.new)).collect::<Vec<_>>(), "seed {seed}");
        let after = &m.after;
        assert_eq!(after.objects.len(), room.objects.len(), "objects move, none appear or vanish");
        let door = room.door_zone();
        for mv in &m.moves {
            for &i in &mv.objects {
                let o = &after.objects[i];
                let b = &o.bounds;
                assert!(b.min[0] > room.inner_min[0] && b.max[0] < room.inner_max[0] && b.min[1] > room.inner_min[1] && b.max[1] < room.inner_max[1], "seed {seed}: {} outside the walls", o.name);
                assert!(door.footprint_gap(b) > 0.0, "seed {seed}: {} in front of the door", o.name);
                for (j, e) in after.objects.iter().enumerate() {
                    if mv.objects.contains(&j) || e.role == Role::Shell {
                        continue;
                    }
                    let clearance = o.shapes.iter().flat_map(|s| e.shapes.iter().map(move |t| -s.penetration(t))).fold(f32::INFINITY, f32::min);
                    assert!(clearance >= 0.03 - 1e-4, "seed {seed}: moved {} is {clearance} m from {}", o.name, e.name);
                }
            }
        }
    }
}

#[test]
fn moving_scenes_are_byte_identical_on_any_thread_count() {
    let dir = common::temp_dir("moves-determinism");
    let (a, b) = (dir.join("a"), dir.join("b"));
    let noop = |_: usize, _: usize| {};
    let opts = SynthOptions { frames: 12, move_frame: Some(4), ..small(1) };
    generate(&opts, &a, &noop).unwrap();
    rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| generate(&opts, &b, &noop)).unwrap();
    let files = common::files(&a);
    assert_eq!(files, common::files(&b));
    assert!(files.iter().any(|f| f.ends_with("moves.json")) && files.iter().any(|f| f.ends_with("occupancy_before.npy")));
    for f in &files {
        assert!(read(&a, f.to_str().unwrap()) == read(&b, f.to_str().unwrap()), "{} differs", f.display());
    }
    let record: Value = serde_json::from_slice(&read(&a, "gt/moves.json")).unwrap();
    assert_eq!(record["move_frame"], 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_move_options_are_refused() {
    let dir = common::temp_dir("moves-refused");
    for (opts, says) in [
        (SynthOptions { move_frame: Some(0), ..small(1) }, "move_frame 0"),
        (SynthOptions { move_frame: Some(FRAMES), ..small(1) }, "move_frame 20"),
        (SynthOptions { move_frame: Some(3), ..small(0) }, "without moves"),
        (SynthOptions { frames: 1, ..small(1) }, "at least 2 frames"),
    ] {
        let err = generate(&opts, &dir.join("x"), &|_, _| {}).unwrap_err();
        assert!(matches!(err, Error::Options(_)) && err.to_string().contains(says), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_final_truth_agrees_with_what_the_camera_sees_after_the_move() {
    let grid = GridSpec::EMBODIEDSCAN;
    let (w, h) = (160, 120);
    for seed in [0u64, 3] {
        let room = Room::generate(seed, &grid);
        let poses = trajectory(&room, FRAMES, seed);
        let m = plan(&room, &poses, 2, FRAMES / 2, seed, &grid);
        let dense = memocc_synth::truth::occupancy_dense(&m.after, &grid);
        let (ok, total) = common::points_in_their_label(&m.after, &poses[FRAMES / 2..], &dense, &grid, (w, h));
        let share = ok as f64 / total as f64;
        assert!(total > 50_000 && share >= 0.99, "seed {seed}: {:.2} % of {total} depth points in a voxel of their label", 100.0 * share);
    }
}
