//! The bank passes on the GPU against their CPU twins (docs/ARCHITECTURE.md section 9 tolerances),
//! and the whole bank cycle through both mappers: a first visit writes the room into a
//! bank, a second visit retrieves it at its first frame and warm-starts; GPU and CPU
//! retrieve the same entry, warm-start the same memory and write back the same entry.

mod support;

use std::sync::Arc;

use memocc_core::bank::{Bank, BankConfig, BankLayout, BankSession, RecallMode, RecallOptions, SceneMemory};
use memocc_core::cpu::pool::{self, ResampleParams};
use memocc_core::cpu::upsample;
use memocc_core::{CpuMapper, FusionMode, MapperConfig, Weights};
use memocc_gpu::{bank_passes, GpuMapper};
use support::*;

const TOL: f32 = 1e-5;

fn random(len: usize, rng: &mut Rng) -> Vec<f32> {
    (0..len).map(|_| rng.range(-1.0, 1.0)).collect()
}

#[test]
fn pool_and_upsample_match_their_cpu_twins() {
    let Some(ctx) = gpu() else { return };
    let mut rng = Rng(17);
    for (fine, coarse, c) in [([40u32, 40, 16], [4u32, 4, 2], 5u32), ([40, 40, 16], [10, 10, 4], 3), ([10, 7, 5], [3, 2, 2], 4), ([20, 20, 12], [5, 5, 3], 8), ([3, 1, 2], [3, 1, 2], 2)] {
        let n: usize = fine.iter().map(|&d| d as usize).product();
        let c = c as usize;
        // Observation-like input: C planes, then a visibility plane that is 0 in whole
        // cells (a cell nobody saw pools to 0) and 0/1 elsewhere.
        let mut src = random(c * n, &mut rng);
        let grid = memocc_core::GridSpec { min: [0.0; 3], voxel: 1.0, dims: fine };
        src.extend((0..n).map(|i| {
            let [x, _, _] = grid.voxel_coords(i);
            if x == 0 || rng.uniform() < 0.3 { 0.0 } else { 1.0 }
        }));
        let what = format!("{fine:?} -> {coarse:?}, C = {c}");
        for (weighted, offset) in [(true, 0u32), (false, 7)] {
            let mut p = ResampleParams::new(fine, coarse, c as u32);
            if weighted {
                p.planes[1] = c as u32;
            }
            p.planes[2] = offset;
            let got = bank_passes::pool(&ctx, &p, &src).unwrap();
            let mut want = vec![0.0; offset as usize];
            want.extend(pool::pool(&p, &src));
            assert_close(&format!("pool {what}, weighted {weighted}"), &got, &want, p.cells(), TOL, TOL);
        }
        let p = ResampleParams::new(fine, coarse, c as u32);
        let token = random(p.pooled_len(), &mut rng);
        assert_close(&format!("upsample {what}"), &bank_passes::upsample(&ctx, &p, &token, None).unwrap(), &upsample::upsample(&p, &token, None), n, TOL, TOL);
        let mut blend = p;
        blend.planes[3] = 1;
        blend.scale[3] = 0.35;
        let got = bank_passes::upsample(&ctx, &blend, &token, Some(&src)).unwrap();
        assert_close(&format!("upsample + blend {what}"), &got, &upsample::upsample(&blend, &token, Some(&src)), n, TOL, TOL);
    }
}

fn frames(seed: u64, poses: &[memocc_core::Pose]) -> Vec<memocc_core::Frame> {
    let room = Room::new();
    let mut rng = Rng(seed);
    let opts = RenderOptions { depth_sigma: 0.01, label_noise: 0.2, invalid: 0.05, ..Default::default() };
    poses.iter().map(|&p| render(&room, p, &opts, &mut rng)).collect()
}

fn config() -> MapperConfig {
    let mut config = MapperConfig::new(Room::grid(), ROOM_CLASSES, Weights::prior(ROOM_CLASSES as usize + 2));
    config.fusion = FusionMode::Smec;
    config
}

fn layout(config: &MapperConfig) -> BankLayout {
    // Tokens pooled by 2 on this small grid, so the warm start has structure to compare.
    BankLayout::new(config.grid, config.channels(), &BankConfig { token_factor: [2, 2, 2], ..Default::default() }).unwrap()
}

fn session(bank: &Arc<Bank>, config: &MapperConfig, mode: RecallMode) -> BankSession {
    BankSession::new(bank.clone(), &layout(config), RecallOptions { threshold: 0.72, tau_ret: 0.5, mode }, None).unwrap()
}

#[test]
fn gpu_and_cpu_mappers_retrieve_warm_start_and_write_back_alike() {
    let Some(ctx) = gpu() else { return };
    let config = config();
    let poses = orbit(16);
    // First visit (CPU): every other view, written into an empty bank with a second room
    // entry (the same room seen from a quarter of the views) and a decoy.
    let mut bank = Bank::new(layout(&config), 300);
    let visit = |views: Vec<memocc_core::Pose>, id: &str, bank: &mut Bank| {
        let mut m = CpuMapper::new(config.clone()).unwrap();
        m.attach_bank(session(&Arc::new(bank.clone()), &config, RecallMode::Nearest)).unwrap();
        for f in frames(5, &views) {
            m.integrate(&f).unwrap();
        }
        let mut memory: SceneMemory = m.finish_scene().unwrap();
        memory.scene_id = id.into();
        memory.apply(bank).unwrap();
    };
    visit(poses.iter().step_by(2).copied().collect(), "room", &mut bank);
    visit(poses.iter().step_by(4).copied().collect(), "room-partial", &mut bank);
    let decoy: Vec<f32> = memocc_core::bank::keys::normalized((0..256).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect()).unwrap();
    bank.insert(&decoy, vec![0.0; bank.layout().token_len()], "decoy").unwrap();
    let bank = Arc::new(bank);

    // Second visit from the other views, on both mappers.
    let second: Vec<_> = frames(9, &poses.iter().skip(1).step_by(2).copied().collect::<Vec<_>>());
    for mode in [RecallMode::Nearest, RecallMode::Mismatched] {
        let mut cpu = CpuMapper::new(config.clone()).unwrap();
        let mut gpu = GpuMapper::new(&ctx, config.clone()).unwrap();
        cpu.attach_bank(session(&bank, &config, mode)).unwrap();
        gpu.attach_bank(session(&bank, &config, mode)).unwrap();
        for (t, f) in second.iter().enumerate().take(4) {
            cpu.integrate(f).unwrap();
            gpu.integrate(f).unwrap();
            if t == 0 {
                let (rc, rg) = (cpu.bank_recall().unwrap().clone(), gpu.bank_recall().unwrap().clone());
                assert_eq!(rc.used.as_ref().map(|h| h.entry), rg.used.as_ref().map(|h| h.entry), "{mode:?}: CPU and GPU retrieved different entries");
                let (sc, sg) = (rc.nearest.as_ref().unwrap().similarity, rg.nearest.as_ref().unwrap().similarity);
                assert!((sc - sg).abs() < 1e-4, "{mode:?}: similarity CPU {sc} vs GPU {sg}");
                eprintln!("{mode:?}: nearest {:?} at {sc}, warm-started from {:?}", rc.nearest, rc.used_scene);
                match mode {
                    RecallMode::Nearest => assert!(rc.used_scene.as_deref().is_some_and(|s| s.starts_with("room")), "{mode:?}: {rc:?}"),
                    RecallMode::Mismatched => assert_eq!(rc.used_scene.as_deref(), Some("decoy")),
                }
                // After the warm start and one fused frame the memories agree.
                let n = config.grid.voxel_count();
                assert_close(&format!("{mode:?} memory after the warm-started frame"), &gpu.read_memory().unwrap(), &cpu.read_memory(), n, 1e-4, 1e-4);
                assert_close(&format!("{mode:?} confidence"), &gpu.read_confidence().unwrap(), &cpu.read_confidence(), n, 0.0, 0.0);
            }
        }
        let (lg, lc) = (gpu.read_labels().unwrap(), cpu.read_labels());
        let same = lg.iter().zip(&lc).filter(|(a, b)| a == b).count();
        assert!(same as f64 >= 0.999 * lg.len() as f64, "{mode:?}: labels agree on {same} of {}", lg.len());
        let (wc, wg) = (cpu.finish_scene().unwrap(), gpu.finish_scene().unwrap().unwrap());
        assert_eq!(wg.frames, 4);
        let cos = memocc_core::bank::keys::dot(&wc.key, &wg.key);
        assert!(cos > 1.0 - 1e-5, "{mode:?}: write-back keys differ (cosine {cos})");
        assert_close(&format!("{mode:?} written token"), &wg.token, &wc.token, wc.token.len(), 1e-4, 1e-4);
        assert!(gpu.bank_recall().is_none() && gpu.finish_scene().unwrap().is_none(), "the bank is detached after the scene");
    }
}

#[test]
fn a_bank_is_refused_where_it_cannot_work() {
    let Some(ctx) = gpu() else { return };
    let config = config();
    let bank = Arc::new(Bank::new(layout(&config), 10));
    let frame = &frames(1, &orbit(1))[0];
    for (what, mapper_config, words) in [
        ("vote", MapperConfig { fusion: FusionMode::Vote, ..config.clone() }, "fusion mode vote"),
        ("window", MapperConfig { fusion: FusionMode::Window(3), ..config.clone() }, "fusion mode window:3"),
        ("another grid", MapperConfig { grid: memocc_core::GridSpec { dims: [20, 20, 10], ..config.grid }, ..config.clone() }, "grid"),
    ] {
        mapper_config.validate().unwrap();
        let e = CpuMapper::new(mapper_config.clone()).unwrap().attach_bank(session(&bank, &config, RecallMode::Nearest)).unwrap_err().to_string();
        assert!(e.contains(words), "{what} (cpu): {e}");
        let e = GpuMapper::new(&ctx, mapper_config).unwrap().attach_bank(session(&bank, &config, RecallMode::Nearest)).unwrap_err().to_string();
        assert!(e.contains(words), "{what} (gpu): {e}");
    }
    // Too late: the scene has begun.
    let mut gpu = GpuMapper::new(&ctx, config.clone()).unwrap();
    gpu.integrate(frame).unwrap();
    let e = gpu.attach_bank(session(&bank, &config, RecallMode::Nearest)).unwrap_err().to_string();
    assert!(e.contains("before the first frame"), "{e}");
}

#[test]
fn a_snapshot_mid_scene_resumes_to_the_same_map_and_bank_entry() {
    // Both mappers, TSDF geometry and a bank: the scene split at frame 3 by a snapshot
    // through its file bytes into a fresh mapper (as `memocc run --resume` does) ends
    // as the scene run in one go: labels identical, confidence within 1e-6, the same
    // bank entry written back.
    let mut config = config();
    config.geometry = memocc_core::Geometry::tsdf_for(config.grid.voxel);
    let poses = orbit(16);
    let mut bank = Bank::new(layout(&config), 10);
    let mut first = CpuMapper::new(config.clone()).unwrap();
    first.attach_bank(session(&Arc::new(bank.clone()), &config, RecallMode::Nearest)).unwrap();
    for f in frames(5, &poses.iter().step_by(2).copied().collect::<Vec<_>>()) {
        first.integrate(&f).unwrap();
    }
    let mut memory = first.finish_scene().unwrap();
    memory.scene_id = "room".into();
    memory.apply(&mut bank).unwrap();
    let bank = Arc::new(bank);
    let second = frames(9, &poses.iter().skip(1).step_by(2).copied().collect::<Vec<_>>());
    let make = || {
        let mut mappers = both_mappers(&config);
        for m in &mut mappers {
            m.attach_bank(session(&bank, &config, RecallMode::Nearest)).unwrap();
        }
        mappers
    };
    for (mut whole, (mut before, mut after)) in make().into_iter().zip(make().into_iter().zip(make())) {
        let what = whole.backend();
        for f in &second {
            whole.integrate(f).unwrap();
        }
        for f in &second[..3] {
            before.integrate(f).unwrap();
        }
        let bytes = before.snapshot().unwrap().to_bytes();
        drop(before);
        after.restore(memocc_core::snapshot::Snapshot::from_bytes(&bytes, "snapshot").unwrap()).unwrap();
        assert_eq!(after.frames_integrated(), 3, "{what}");
        assert!(after.bank_recall().is_some_and(|r| r.used_scene.as_deref() == Some("room")), "{what}: the first frame's retrieval is restored");
        for f in &second[3..] {
            after.integrate(f).unwrap();
        }
        assert!(whole.read_labels().unwrap() == after.read_labels().unwrap(), "{what}: labels differ after the restore");
        let (cw, ca) = (whole.read_confidence().unwrap(), after.read_confidence().unwrap());
        assert_close(&format!("{what} confidence"), &ca, &cw, cw.len(), 1e-6, 0.0);
        let (mw, ma) = (whole.geometry_mesh().unwrap().unwrap(), after.geometry_mesh().unwrap().unwrap());
        assert_eq!(mw.positions.len(), ma.positions.len(), "{what}: mesh vertices");
        let (ew, ea) = (whole.finish_scene().unwrap().unwrap(), after.finish_scene().unwrap().unwrap());
        assert_eq!(ew.frames, ea.frames, "{what}");
        assert_close(&format!("{what} written key"), &ea.key, &ew.key, ew.key.len(), 1e-6, 0.0);
        assert_close(&format!("{what} written token"), &ea.token, &ew.token, ew.token.len(), 1e-6, 0.0);
    }
    // A snapshot does not go into a mapper of the other backend, of another grid, or
    // without the bank it was taken with; the refused mapper carries on unchanged.
    let mut mappers = make();
    for m in &mut mappers {
        m.integrate(&second[0]).unwrap();
    }
    if mappers.len() == 2 {
        let labels: Vec<Vec<u8>> = mappers.iter().map(|m| m.read_labels().unwrap()).collect();
        let (cpu, gpu) = (mappers[0].snapshot().unwrap(), mappers[1].snapshot().unwrap());
        let e = mappers[0].restore(gpu).unwrap_err().to_string();
        assert!(e.contains("--backend gpu"), "{e}");
        let e = mappers[1].restore(cpu).unwrap_err().to_string();
        assert!(e.contains("--backend cpu"), "{e}");
        for (m, labels) in mappers.iter().zip(&labels) {
            assert!(m.frames_integrated() == 1 && &m.read_labels().unwrap() == labels, "{}: a refused restore changed the mapper", m.backend());
        }
    }
    for m in &mut mappers {
        let what = m.backend();
        let snapshot = m.snapshot().unwrap();
        let mut bankless = both_mappers(&config).into_iter().find(|o| o.backend() == what).unwrap();
        let e = bankless.restore(snapshot.clone()).unwrap_err().to_string();
        assert!(e.contains("bank"), "{what}: {e}");
        let larger = MapperConfig { grid: memocc_core::GridSpec { dims: [40, 40, 16], ..config.grid }, ..config.clone() };
        let mut other = both_mappers(&larger).into_iter().find(|o| o.backend() == what).unwrap();
        other.attach_bank(session(&Arc::new(Bank::new(layout(&larger), 1)), &larger, RecallMode::Nearest)).unwrap();
        let e = other.restore(snapshot).unwrap_err().to_string();
        assert!(e.contains("values where this mapper holds"), "{what}: {e}");
        assert!(other.frames_integrated() == 0 && other.bank_recall().is_none(), "{what}: a refused restore changed the mapper");
    }
}
