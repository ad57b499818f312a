//! Same options, same bytes: per-item keyed randomness makes the folder independent of
//! how rayon schedules the frames.

mod common;

use memocc_synth::{generate, Error, Room, SynthOptions};

fn small(seed: u64) -> SynthOptions {
    SynthOptions { seed, frames: 5, width: 160, height: 120, pose_noise: Some((0.01, 0.5)), ..Default::default() }
}

fn assert_same(a: &std::path::Path, b: &std::path::Path) {
    let (fa, fb) = (common::files(a), common::files(b));
    assert_eq!(fa, fb, "the two folders hold different files");
    for f in &fa {
        assert!(std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(), "{} differs", f.display());
    }
}

#[test]
fn same_seed_gives_byte_identical_folders_on_any_thread_count() {
    let dir = common::temp_dir("determinism");
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    let noop = |_: usize, _: usize| {};
    generate(&small(7), &a, &noop).unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    one_thread.install(|| generate(&small(7), &b, &noop)).unwrap();
    assert_same(&a, &b);
    assert!(common::files(&a).len() >= 5 * 5 + 4 + 3);

    // Writing over a previous scene gives the same folder as writing a fresh one.
    generate(&small(7), &a, &noop).unwrap();
    assert_same(&a, &b);

    // A different seed: a different room, and different files.
    generate(&small(8), &c, &noop).unwrap();
    let differs = common::files(&a).iter().any(|f| std::fs::read(a.join(f)).ok() != std::fs::read(c.join(f)).ok());
    assert!(differs, "seed 8 wrote the same folder as seed 7");
    let grid = memocc_core::GridSpec::EMBODIEDSCAN;
    let (r7, r8) = (Room::generate(7, &grid), Room::generate(8, &grid));
    let key = |r: &Room| (r.inner_min, r.inner_max, r.objects.iter().map(|o| (o.class, o.bounds.min, o.bounds.max)).collect::<Vec<_>>());
    assert_ne!(key(&r7), key(&r8));
    assert_eq!(key(&r7), key(&Room::generate(7, &grid)), "Room::generate is not deterministic");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn refuses_foreign_folders_and_trims_a_previous_scene() {
    let dir = common::temp_dir("refuse");
    let foreign = dir.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let err = generate(&small(1), &foreign, &|_, _| {}).unwrap_err();
    assert!(matches!(err, Error::Refused { .. }), "{err}");
    assert!(err.to_string().contains("foreign"), "the error should name the folder: {err}");
    assert_eq!(common::files(&foreign).len(), 1, "a refused folder must be left alone");

    // A previous scene with more frames is overwritten and trimmed to the new count.
    let scene = dir.join("scene");
    generate(&SynthOptions { frames: 7, ..small(1) }, &scene, &|_, _| {}).unwrap();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    generate(&small(1), &scene, &|done, total| {
        assert!(done >= 1 && done <= total && total == 5);
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(calls.into_inner(), 5, "progress is called once per frame");
    assert!(!scene.join("color/5.jpg").exists() && !scene.join("pose/6.txt").exists(), "stale frames were kept");
    let fresh = dir.join("fresh");
    generate(&small(1), &fresh, &|_, _| {}).unwrap();
    assert_same(&scene, &fresh);

    let bad = SynthOptions { seg_noise: 1.5, ..small(1) };
    assert!(matches!(generate(&bad, &dir.join("bad"), &|_, _| {}), Err(Error::Options(_))));
    let _ = std::fs::remove_dir_all(&dir);
}
