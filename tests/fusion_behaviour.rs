//! What each fusion mode promises (docs/ARCHITECTURE.md section 4), on the CPU mapper and, where
//! there is an adapter, the GPU one: convergence under label noise with the default
//! prior, untouched memory where v = 0, and each ablation's and baseline's definition
//! checked against a reference computed here from the lifted observations.

#![allow(clippy::needless_range_loop)]

mod support;

use memocc_core::cpu::sigmoid;
use memocc_core::{FusionMode, MapperConfig, Weights};
use support::*;

const C: usize = ROOM_CLASSES as usize + 2;

fn config(fusion: FusionMode) -> MapperConfig {
    let mut config = MapperConfig::new(Room::grid(), ROOM_CLASSES, Weights::prior(C));
    config.fusion = fusion;
    config
}

fn noisy() -> RenderOptions {
    RenderOptions { depth_sigma: 0.005, label_noise: 0.35, invalid: 0.03, class_flip: 0.25, ..Default::default() }
}

#[test]
fn smec_converges_toward_the_true_labels_under_label_noise() {
    let room = Room::new();
    let poses = orbit(36);
    let truth = surface_truth(&room, &Room::grid(), &poses);
    let mut finals = Vec::new();
    for fusion in [FusionMode::Smec, FusionMode::Last] {
        for mut mapper in both_mappers(&config(fusion)) {
            let mut rng = Rng(11);
            let mut watched: Vec<usize> = Vec::new();
            let mut accuracy = Vec::new();
            for (t, &pose) in poses.iter().enumerate() {
                mapper.integrate(&render(&room, pose, &noisy(), &mut rng)).unwrap();
                let labels = mapper.read_labels().unwrap();
                if t == 2 {
                    // The surface voxels the first three frames saw: their labels must improve.
                    watched = (0..truth.len()).filter(|&i| truth[i] != 0 && labels[i] != 255).collect();
                }
                if t >= 2 {
                    accuracy.push(watched.iter().filter(|&&i| labels[i] == truth[i]).count() as f64 / watched.len() as f64);
                }
            }
            eprintln!("{fusion} {}: accuracy on {} voxels seen by frame 3: {:.3?}", mapper.backend(), watched.len(), accuracy);
            let (early, late) = (accuracy[0], *accuracy.last().unwrap());
            if fusion == FusionMode::Smec {
                assert!(watched.len() > 100, "too few voxels watched");
                assert!(late >= early + 0.1 && late >= 0.85, "{}: accuracy {early:.3} at frame 3, {late:.3} at frame 36", mapper.backend());
            }
            finals.push((fusion, mapper.backend(), late));
        }
    }
    // Memory is what helps: keeping only the last observation does clearly worse.
    let smec = finals.iter().filter(|f| f.0 == FusionMode::Smec).map(|f| f.2).fold(1.0, f64::min);
    let last = finals.iter().filter(|f| f.0 == FusionMode::Last).map(|f| f.2).fold(0.0, f64::max);
    assert!(smec > last + 0.05, "smec {smec:.3} vs last {last:.3}");
}

/// v = 0 leaves h and c untouched, bit for bit, in every mode that keeps memory.
#[test]
fn unseen_voxels_keep_memory_and_confidence() {
    let room = Room::new();
    // window:N is absent by design: it forgets observations as they leave the window.
    let keeping = [
        FusionMode::Smec,
        FusionMode::SmecNoConfidence,
        FusionMode::SmecFixedBeta,
        FusionMode::SmecWriteOnly,
        FusionMode::Mean,
        FusionMode::Last,
        FusionMode::Vote,
        FusionMode::Bayes,
        FusionMode::LogOdds,
    ];
    for fusion in keeping {
        for mut mapper in both_mappers(&config(fusion)) {
            let mut rng = Rng(5);
            for pose in orbit(8) {
                mapper.integrate(&render(&room, pose, &noisy(), &mut rng)).unwrap();
            }
            let before = mapper.read_state().unwrap();
            // Many frames from a corner, facing a wall: the rest of the room is occluded
            // or out of view the whole time.
            let corner = look_at([-1.5, -1.5, 1.0], [-1.9, -1.0, 0.8]);
            let n = Room::grid().voxel_count();
            let mut seen = vec![false; n];
            for _ in 0..10 {
                mapper.integrate(&render(&room, corner, &noisy(), &mut rng)).unwrap();
                let obs = mapper.read_intermediates().unwrap().in_grid_order().obs;
                for (i, s) in seen.iter_mut().enumerate() {
                    *s |= obs[C * n + i] > 0.0;
                }
            }
            let after = mapper.read_state().unwrap();
            let unseen: Vec<usize> = (0..n).filter(|&i| !seen[i] && before.confidence[i] > 0.0).collect();
            assert!(unseen.len() > 200, "{fusion} {}: the test needs occluded memory, found {}", mapper.backend(), unseen.len());
            for &i in &unseen {
                assert_eq!(after.confidence[i].to_bits(), before.confidence[i].to_bits(), "{fusion} {}: c of voxel {i} changed", mapper.backend());
                assert_eq!(after.aux[i].to_bits(), before.aux[i].to_bits(), "{fusion} {}: log-odds of voxel {i} changed", mapper.backend());
                for k in 0..C {
                    let (a, b) = (after.memory[k * n + i], before.memory[k * n + i]);
                    assert_eq!(a.to_bits(), b.to_bits(), "{fusion} {}: h[{k}] of voxel {i} changed from {b} to {a}", mapper.backend());
                }
            }
        }
    }
}

/// Run `frames` noisy frames; after each, hand (obs, state before, state after,
/// intermediates) to `check`.
fn each_frame(fusion: FusionMode, frames: usize, mut check: impl FnMut(&str, usize, &[f32], &Snapshot, &Snapshot, &memocc_core::Intermediates)) {
    let room = Room::new();
    for mut mapper in both_mappers(&config(fusion)) {
        let mut rng = Rng(21);
        for (t, pose) in orbit(frames).into_iter().enumerate() {
            let before = Snapshot { state: mapper.read_state().unwrap(), labels: mapper.read_labels().unwrap() };
            mapper.integrate(&render(&room, pose, &noisy(), &mut rng)).unwrap();
            let after = Snapshot { state: mapper.read_state().unwrap(), labels: mapper.read_labels().unwrap() };
            let inter = mapper.read_intermediates().unwrap().in_grid_order();
            check(mapper.backend(), t, &inter.dense_obs(C), &before, &after, &inter);
        }
    }
}

struct Snapshot {
    state: memocc_core::cpu::fuse::MemoryState,
    labels: Vec<u8>,
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-5 + 1e-5 * b.abs()
}

const N: usize = 20 * 20 * 12;

#[test]
fn no_memory_reads_the_current_observation() {
    each_frame(FusionMode::SmecNoMemory, 4, |name, t, obs, _, after, inter| {
        for i in 0..C * N {
            // x where seen; lift writes no x elsewhere, and the readout there is v x = 0.
            let want = if obs[C * N + i % N] != 0.0 { obs[i] } else { 0.0 };
            assert!(close(inter.readout[i], want), "{name} frame {t}: readout {i} is {} not v x = {want}", inter.readout[i]);
        }
        assert!(after.state.memory.iter().all(|&h| h == 0.0), "{name}: memory must stay empty");
        for i in 0..N {
            assert_eq!(obs[C * N + i] == 0.0, after.labels[i] == 255, "{name} frame {t}: voxel {i} unseen now must read unobserved");
        }
    });
}

#[test]
fn fixed_beta_is_three_tenths_where_visible() {
    // gates.conv writes the seen voxels only (fuse reads no others).
    each_frame(FusionMode::SmecFixedBeta, 3, |name, t, obs, _, _, inter| {
        for i in (0..N).filter(|&i| obs[C * N + i] != 0.0) {
            let beta = inter.gates[N + i];
            assert!(close(beta, 0.3 * obs[C * N + i]), "{name} frame {t}: beta {beta} at voxel {i}, v = {}", obs[C * N + i]);
        }
    });
}

#[test]
fn prior_gates_follow_confidence_and_no_confidence_ignores_it() {
    for (fusion, use_rho) in [(FusionMode::Smec, true), (FusionMode::SmecNoConfidence, false)] {
        each_frame(fusion, 12, |name, t, obs, before, _, inter| {
            for i in (0..N).filter(|&i| obs[C * N + i] != 0.0) {
                let v = obs[C * N + i];
                let rho = if use_rho { (before.state.confidence[i] / 8.0).clamp(0.0, 1.0) } else { 0.0 };
                let (alpha, beta) = (sigmoid(2.0 - 4.0 * rho) * v, sigmoid(-3.0 + 5.0 * rho) * v);
                assert!(close(inter.gates[i], alpha), "{fusion} {name} frame {t}: alpha {} != {alpha} (rho {rho})", inter.gates[i]);
                assert!(close(inter.gates[N + i], beta), "{fusion} {name} frame {t}: beta {} != {beta} (rho {rho})", inter.gates[N + i]);
            }
        });
    }
}

#[test]
fn write_only_reads_the_memory() {
    // Where the frame sees a voxel; elsewhere fuse leaves the readout unwritten and
    // decode reads the memory itself (cpu::fuse::skips_unseen).
    each_frame(FusionMode::SmecWriteOnly, 4, |name, t, obs, _, after, inter| {
        for i in (0..C * N).filter(|&i| obs[C * N + i % N] != 0.0) {
            assert!(close(inter.readout[i], after.state.memory[i]), "{name} frame {t}: readout {i} is not h_t where seen");
        }
    });
}

/// mean, last and window:3 against their definitions over the observation history.
#[test]
fn averaging_baselines_match_their_definitions() {
    for fusion in [FusionMode::Mean, FusionMode::Last, FusionMode::Window(3)] {
        let mut history: Vec<Vec<f32>> = Vec::new();
        let mut last_name = String::new();
        each_frame(fusion, 7, |name, t, obs, before, after, _| {
            if name != last_name {
                history.clear();
                last_name = name.to_string();
            }
            history.push(obs.to_vec());
            let frames: &[Vec<f32>] = match fusion {
                FusionMode::Window(w) => &history[history.len().saturating_sub(w as usize)..],
                _ => &history,
            };
            for i in 0..N {
                let seen: Vec<&Vec<f32>> = frames.iter().filter(|o| o[C * N + i] > 0.0).collect();
                for k in 0..C {
                    let want = match fusion {
                        _ if seen.is_empty() => before.state.memory[k * N + i],
                        FusionMode::Last => seen.last().unwrap()[k * N + i],
                        _ => seen.iter().map(|o| o[k * N + i]).sum::<f32>() / seen.len() as f32,
                    };
                    let got = after.state.memory[k * N + i];
                    assert!((got - want).abs() <= 1e-5, "{fusion} {name} frame {t}: h[{k}] of voxel {i} is {got}, definition gives {want}");
                }
            }
        });
    }
}

/// Past c_max views, mean becomes a running average with weight 1 / (c_max + 1).
#[test]
fn mean_caps_its_weight_at_c_max() {
    let mut config = config(FusionMode::Mean);
    config.weights.meta.c_max = 3.0;
    let room = Room::new();
    for mut mapper in both_mappers(&config) {
        let mut rng = Rng(8);
        for (t, pose) in orbit(8).into_iter().enumerate() {
            let before = mapper.read_state().unwrap();
            mapper.integrate(&render(&room, pose, &noisy(), &mut rng)).unwrap();
            let (after, obs) = (mapper.read_state().unwrap(), mapper.read_intermediates().unwrap().in_grid_order().dense_obs(C));
            for i in 0..N {
                let v = obs[C * N + i];
                let alpha = 1.0 / (before.confidence[i] + 1.0);
                assert!(before.confidence[i] <= 3.0 && after.confidence[i] == (before.confidence[i] + v).min(3.0));
                for k in 0..C {
                    let h = before.memory[k * N + i];
                    let want = h + v * alpha * (obs[k * N + i] - h);
                    assert!((after.memory[k * N + i] - want).abs() <= 1e-5, "{} frame {t}: h[{k}] of voxel {i}", mapper.backend());
                }
            }
        }
        assert!(mapper.read_state().unwrap().confidence.contains(&3.0), "{}: some voxel must reach c_max", mapper.backend());
    }
}

/// vote is a hit histogram (w points with class shares x; a free view counts one),
/// bayes adds ln 0.9 / ln 0.1 per point, logodds adds +0.85 / -0.4 per frame clamped
/// to [-2, 3.5].
#[test]
fn counting_baselines_match_their_definitions() {
    for fusion in [FusionMode::Vote, FusionMode::Bayes, FusionMode::LogOdds] {
        each_frame(fusion, 5, |name, t, obs, before, after, inter| {
            for i in 0..N {
                let v = obs[C * N + i];
                if v == 0.0 {
                    // Unseen: nothing moves (lift wrote no x or w here).
                    assert!((0..C).all(|k| after.state.memory[k * N + i] == before.state.memory[k * N + i]), "{name} frame {t}: voxel {i} unseen but changed");
                    assert_eq!(after.state.aux[i], before.state.aux[i], "{name} frame {t}: log-odds of unseen voxel {i}");
                    continue;
                }
                let x: Vec<f32> = (0..C).map(|k| obs[k * N + i]).collect();
                let w = obs[(C + 1) * N + i];
                let total_hits = inter.hits[C * N + i] as f32 / 256.0; // points, in 1/256 units
                assert_eq!(w, if total_hits > 0.0 { total_hits } else { v }, "{name} frame {t}: weight of voxel {i}");
                for k in 0..C {
                    let add = match fusion {
                        FusionMode::Bayes => x[k] * 0.9f32.ln() + (1.0 - x[k]) * 0.1f32.ln(),
                        // Hit counts of the classes; one vote for free per free view.
                        _ if total_hits > 0.0 => inter.hits[k * N + i] as f32 / 256.0,
                        _ => x[k],
                    };
                    let add = if matches!(fusion, FusionMode::Bayes) { w * add } else { add };
                    let want = before.state.memory[k * N + i] + v * add;
                    let got = after.state.memory[k * N + i];
                    assert!((got - want).abs() <= 1e-4 * (1.0 + want.abs()), "{fusion} {name} frame {t}: h[{k}] of voxel {i} is {got}, want {want}");
                }
                if fusion == FusionMode::LogOdds {
                    let hit = x[1..].iter().sum::<f32>() > x[0];
                    let want = (before.state.aux[i] + v * if hit { 0.85 } else { -0.4 }).clamp(-2.0, 3.5);
                    assert!((after.state.aux[i] - want).abs() <= 1e-5, "{name} frame {t}: log-odds of voxel {i}");
                }
            }
        });
    }
}

/// project-vote is the seed pipeline's labelling: one voxel seen head-on by frames whose
/// depth meets its centre votes for their labels (majority wins, ties to the lower id),
/// and frames that see it well in front of their depth vote for free.
#[test]
fn project_vote_takes_the_majority_label_with_ties_to_the_lower_id() {
    use memocc_core::{GridSpec, Intrinsics, Pose, Semantics};
    let grid = GridSpec { min: [-0.05, -0.05, 0.95], voxel: 0.1, dims: [1, 1, 1] };
    // Identity pose: the camera at the origin looks along +z at the voxel centre (0, 0, 1).
    let frame = |depth: f32, label: u16| memocc_core::Frame {
        width: 8,
        height: 8,
        intrinsics: Intrinsics { fx: 8.0, fy: 8.0, cx: 3.5, cy: 3.5 },
        camera_to_world: Pose::IDENTITY,
        depth: Some(vec![depth; 64]),
        semantics: Semantics::Labels(vec![label; 64]),
        color: None,
    };
    let mut config = MapperConfig::new(grid, ROOM_CLASSES, Weights::prior(C));
    config.fusion = FusionMode::ProjectVote;
    let cases: [(&[(f32, u16)], u8); 4] = [
        (&[(1.0, 2), (1.0, 3), (1.02, 3)], 3),
        (&[(1.0, 4), (1.0, 2)], 2),
        (&[(2.0, 2), (2.0, 2), (1.0, 2)], 0),
        (&[(0.5, 2)], 255),
    ];
    for (views, want) in cases {
        for mut mapper in both_mappers(&config) {
            for &(depth, label) in views {
                mapper.integrate(&frame(depth, label)).unwrap();
            }
            assert_eq!(mapper.read_labels().unwrap(), [want], "{} after {views:?}", mapper.backend());
        }
    }
}
