//! The training forward pass (`memocc_core::train`) is the fusion step the mappers run:
//! fed each frame's lift output from a mapper, it gives that mapper's memory and
//! confidence after every frame, on the CPU twins and on the GPU (lavapipe), in every
//! mode with learned gates, with random gates that use every input and tap.

mod support;

use memocc_core::train::{self, Net, Sequence, Setup, Step, Variant};
use memocc_core::{FusionMode, MapperConfig, Weights};
use support::*;

const C: usize = ROOM_CLASSES as usize + 2;

fn random_gates(rng: &mut Rng) -> Weights {
    let mut w = Weights::prior(C);
    for g in [&mut w.write_gate, &mut w.read_gate] {
        g.w1.iter_mut().for_each(|a| *a = rng.range(-1.5, 1.5));
        g.b1.iter_mut().for_each(|a| *a = rng.range(-0.5, 0.5));
        g.w2.iter_mut().for_each(|a| *a = rng.range(-0.3, 0.3));
        g.b2 = rng.range(-0.5, 0.5);
    }
    w
}

#[test]
fn the_training_forward_pass_is_the_mappers_fusion_step() {
    let room = Room::new();
    let grid = Room::grid();
    let n = grid.voxel_count();
    let mut rng = Rng(17);
    let opts = RenderOptions { width: 96, height: 72, depth_sigma: 0.004, label_noise: 0.2, invalid: 0.02, ..Default::default() };
    let frames: Vec<_> = orbit(6).into_iter().map(|pose| render(&room, pose, &opts, &mut rng)).collect();
    let weights = random_gates(&mut rng);
    for (fusion, variant) in [
        (FusionMode::Smec, Variant::Smec),
        (FusionMode::SmecNoConfidence, Variant::NoConfidence),
        (FusionMode::SmecWriteOnly, Variant::WriteOnly),
        (FusionMode::SmecFixedBeta, Variant::FixedBeta(0.3)),
    ] {
        let mut config = MapperConfig::new(grid, ROOM_CLASSES, weights.clone());
        config.fusion = fusion;
        config.fixed_beta = 0.3;
        for mut mapper in both_mappers(&config) {
            let mut seq = Sequence { dims: grid.dims.map(|d| d as usize), channels: C, steps: Vec::new(), target: vec![train::IGNORE; n], h0: vec![0.0; n * C], c0: vec![0.0; n] };
            let mut states = Vec::new();
            for f in &frames {
                mapper.integrate(f).unwrap();
                let obs = mapper.read_intermediates().unwrap().in_grid_order().dense_obs(C);
                seq.steps.push(Step::from_planes(&obs, C, n));
                states.push(mapper.read_state().unwrap());
            }
            let setup = Setup { variant, tau: weights.meta.tau, c_max: weights.meta.c_max, relapse_weight: 0.0 };
            let unrolled = train::forward(&Net::<f32>::from_weights(&weights), &setup, &seq);
            let seen: f32 = seq.steps.iter().map(|s| s.v.iter().sum::<f32>()).sum();
            assert!(seen > 1000.0, "the frames see the room ({seen} voxel views)");
            let pass = format!("{fusion:?} on {}", mapper.backend());
            for (t, state) in states.iter().enumerate() {
                let memory = unrolled.memory_after(t);
                let channel_major: Vec<f32> = (0..C * n).map(|j| memory[(j % n) * C + j / n]).collect();
                assert_close(&format!("{pass}: memory after frame {t}"), &channel_major, &state.memory, n, 1e-5, 1e-5);
                assert_close(&format!("{pass}: confidence after frame {t}"), unrolled.confidence_after(t), &state.confidence, n, 1e-5, 1e-5);
            }
            let moved = states.last().unwrap().memory.iter().filter(|&&h| h != 0.0).count();
            assert!(moved > 500, "{pass}: the memory holds evidence ({moved} non-zero values)");
        }
    }
}

/// A re-entry warm-started from the bank (TGI) is the training sequence that starts from
/// `train::warm_start` of the first visit's lift outputs: the first visit mapped with
/// `mean` (whose memory is the mean evidence `warm_start` assumes), its token written
/// into a bank, the re-entry mapped by smec retrieving it.
#[test]
fn the_warm_started_training_sequence_is_the_mappers_tgi_re_entry() {
    use memocc_core::bank::{Bank, BankConfig, BankLayout, BankSession, RecallMode, RecallOptions};
    use std::sync::Arc;
    let (room, grid) = (Room::new(), Room::grid());
    let n = grid.voxel_count();
    let mut rng = Rng(23);
    let opts = RenderOptions { width: 96, height: 72, depth_sigma: 0.004, label_noise: 0.2, invalid: 0.02, ..Default::default() };
    let frames: Vec<_> = orbit(8).into_iter().map(|pose| render(&room, pose, &opts, &mut rng)).collect();
    let weights = random_gates(&mut rng);
    let mut config = MapperConfig::new(grid, ROOM_CLASSES, weights.clone());
    let layout = BankLayout::new(grid, config.channels(), &BankConfig { token_factor: [2, 2, 2], ..Default::default() }).unwrap();
    let recall = RecallOptions { threshold: -1.0, tau_ret: 0.5, mode: RecallMode::Nearest };
    let (first_visit, re_entry) = frames.split_at(5);
    let mut mean_config = config.clone();
    mean_config.fusion = FusionMode::Mean;
    let mut visit = memocc_core::CpuMapper::new(mean_config).unwrap();
    visit.attach_bank(BankSession::new(Arc::new(Bank::new(layout.clone(), 4)), &layout, recall, None).unwrap()).unwrap();
    let mut visit_steps = Vec::new();
    for f in first_visit {
        visit.integrate(f).unwrap();
        visit_steps.push(Step::from_planes(&visit.intermediates().in_grid_order().dense_obs(C), C, n));
    }
    let mut bank = Bank::new(layout.clone(), 4);
    visit.finish_scene().expect("the visit saw the room").apply(&mut bank).unwrap();
    let bank = Arc::new(bank);
    config.fusion = FusionMode::Smec;
    for mut mapper in both_mappers(&config) {
        mapper.attach_bank(BankSession::new(bank.clone(), &layout, recall, None).unwrap()).unwrap();
        let (mut steps, mut states) = (Vec::new(), Vec::new());
        for f in re_entry {
            mapper.integrate(f).unwrap();
            steps.push(Step::from_planes(&mapper.read_intermediates().unwrap().in_grid_order().dense_obs(C), C, n));
            states.push(mapper.read_state().unwrap());
        }
        assert!(mapper.bank_recall().unwrap().used.is_some(), "the re-entry warm-started");
        let h0 = train::warm_start(&layout, &visit_steps, &steps[0], 0.5);
        assert!(h0.iter().filter(|&&h| h != 0.0).count() > n, "the warm start fills the memory");
        let seq = Sequence { dims: grid.dims.map(|d| d as usize), channels: C, steps, target: vec![train::IGNORE; n], h0, c0: vec![0.0; n] };
        let setup = Setup { variant: Variant::Smec, tau: weights.meta.tau, c_max: weights.meta.c_max, relapse_weight: 0.0 };
        let unrolled = train::forward(&Net::<f32>::from_weights(&weights), &setup, &seq);
        for (t, state) in states.iter().enumerate() {
            let memory = unrolled.memory_after(t);
            let channel_major: Vec<f32> = (0..C * n).map(|j| memory[(j % n) * C + j / n]).collect();
            assert_close(&format!("{} warm re-entry: memory after frame {t}", mapper.backend()), &channel_major, &state.memory, n, 1e-5, 1e-5);
        }
    }
}
