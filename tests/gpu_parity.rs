//! Every pass on the GPU against its CPU twin on the same inputs (DESIGN.md section 9):
//! integers exactly, floats within 1e-5 + 1e-5 |c|. Each frame feeds the twins the
//! GPU's own inputs for that pass (read back), so a failure points at one pass.

mod support;

use memocc_core::cpu;
use memocc_core::params::PassParams;
use memocc_core::{CpuMapper, Frame, FusionMode, GateWeights, Head, LiftMode, MapperConfig, Semantics, Weights};
use memocc_gpu::Mapper;
use support::*;

const TOL: f32 = 1e-5;

/// Seeded weights with every tap and channel non-zero, so the parity test exercises the
/// whole 3x3x3 kernel, including the zero padding at the grid border.
fn random_weights(channels: usize, hidden: usize, classes: usize, head: bool, seed: u64) -> Weights {
    let mut rng = Rng(seed);
    let mut gate = |scale: f32| GateWeights {
        w1: (0..hidden * (2 * channels + 2)).map(|_| rng.range(-1.0, 1.0)).collect(),
        b1: (0..hidden).map(|_| rng.range(-0.2, 0.5)).collect(),
        w2: (0..hidden * 27).map(|_| rng.range(-scale, scale)).collect(),
        b2: 0.1,
    };
    let (write_gate, read_gate) = (gate(0.6), gate(0.6));
    let mut w = Weights::prior(channels);
    w.hidden = hidden;
    w.write_gate = write_gate;
    w.read_gate = read_gate;
    w.head = head.then(|| Head {
        w: (0..(classes + 1) * channels).map(|_| rng.range(-1.0, 1.0)).collect(),
        b: (0..=classes).map(|_| rng.range(-0.1, 0.1)).collect(),
    });
    w.meta.kind = memocc_core::WeightsKind::Trained;
    w
}

fn config(fusion: FusionMode, lift: LiftMode, weights: Weights) -> MapperConfig {
    let mut config = MapperConfig::new(Room::grid(), ROOM_CLASSES, weights);
    config.fusion = fusion;
    config.lift = lift;
    config
}

/// Which edge cases the frames actually reached (the test fails if one is missing).
#[derive(Default, Debug)]
struct Coverage {
    behind_camera: usize,
    off_image: usize,
    invalid_depth: usize,
    border_visible: usize,
    image_border: usize,
}

fn cover(p: &PassParams, depth: &[f32], obs: &[f32], cov: &mut Coverage) {
    let grid = p.grid();
    let n = grid.voxel_count();
    let c = p.channels();
    for voxel in 0..n {
        let (pixel, z) = cpu::project_voxel(p, voxel, false);
        if z < 0.0 {
            cov.behind_camera += 1;
        } else if pixel.is_none() {
            cov.off_image += 1;
        } else if depth[pixel.unwrap()] == 0.0 {
            cov.invalid_depth += 1;
        }
        if let Some(px) = pixel {
            let (w, h) = (p.image[0] as usize, p.image[1] as usize);
            let (x, y) = (px % w, px / w);
            cov.image_border += (x == 0 || y == 0 || x + 1 == w || y + 1 == h) as usize;
        }
        let [x, y, zz] = grid.voxel_coords(voxel);
        let border = x == 0 || y == 0 || zz == 0 || x + 1 == grid.dims[0] || y + 1 == grid.dims[1] || zz + 1 == grid.dims[2];
        if border && obs[c * n + voxel] > 0.0 {
            cov.border_visible += 1;
        }
    }
}

/// What the frames carry per pixel.
#[derive(Clone, Copy, PartialEq)]
enum PixelInput {
    Labels,
    /// Soft class probabilities from the labels (some pixels all zero).
    Probs,
    /// Signed features of this width: a per-class embedding plus noise.
    Features(u32),
}

fn with_input(frame: &mut Frame, input: PixelInput, rng: &mut Rng) {
    let Semantics::Labels(labels) = &frame.semantics else { return };
    let k = ROOM_CLASSES as usize;
    frame.semantics = match input {
        PixelInput::Labels => return,
        PixelInput::Probs => Semantics::Probs(
            labels
                .iter()
                .flat_map(|&l| {
                    let none = rng.uniform() < 0.05;
                    let mut p: Vec<f32> = (0..k).map(|_| if none { 0.0 } else { 0.3 * rng.uniform() / k as f32 }).collect();
                    if !none && (1..=k).contains(&(l as usize)) {
                        p[l as usize - 1] += 0.7;
                    }
                    p
                })
                .collect(),
        ),
        PixelInput::Features(dim) => Semantics::Features {
            dim,
            data: labels
                .iter()
                .flat_map(|&l| (0..dim).map(|j| ((l as u32 * 7 + j * 3) % 5) as f32 - 2.0 + 0.3 * rng.normal()).collect::<Vec<_>>())
                .collect(),
        },
    };
}

fn check_mode(ctx: &memocc_gpu::Context, config: MapperConfig, frames: usize) {
    check_input(ctx, config, frames, PixelInput::Labels)
}

fn check_input(ctx: &memocc_gpu::Context, config: MapperConfig, frames: usize, input: PixelInput) {
    let name = format!("{} ({:?} lift)", config.fusion, config.lift);
    let mut gpu = Mapper::new(ctx, config.clone()).unwrap();
    let mut reference = CpuMapper::new(config.clone()).unwrap();
    let room = Room::new();
    let mut rng = Rng(7);
    let opts = RenderOptions { depth_sigma: 0.01, label_noise: 0.2, invalid: 0.08, ..Default::default() };
    let mut cov = Coverage::default();
    for (t, pose) in orbit(frames).into_iter().enumerate() {
        let mut frame = render(&room, pose, &opts, &mut rng);
        with_input(&mut frame, input, &mut rng);
        if config.lift == LiftMode::Ray {
            frame.depth = None;
        }
        let before = gpu.read_state().unwrap();
        gpu.integrate(&frame).unwrap();
        reference.integrate(&frame).unwrap();
        let got = gpu.read_intermediates().unwrap();
        let after = gpu.read_state().unwrap();
        let p = PassParams::new(&config, &frame, t as u32);
        let depth = frame.sanitized_depth(config.depth_max);
        let labels = frame.label_ids();
        let values = frame.pixel_values();
        let pass = |what: &str| format!("{name}, frame {t}, {what}");
        let n = config.grid.voxel_count();

        if config.lift == LiftMode::Depth {
            let want = cpu::splat::splat(&p, &depth, &labels, values);
            if ctx.is_software() {
                assert_equal(&pass("splat hits"), &got.hits, &want);
            } else {
                // A real GPU may fuse a*b+c into an FMA (naga emits no NoContraction), so a
                // point on a voxel boundary can land next door: allow 0.1 % of cells.
                let differ = got.hits.iter().zip(&want).filter(|(a, b)| a != b).count();
                let cells = want.iter().filter(|&&h| h > 0).count();
                assert!(differ * 1000 <= cells, "{}: {differ} of {cells} hit cells differ", pass("splat hits"));
            }
        }
        assert_close(&pass("lift"), &got.obs, &cpu::lift::lift(&p, &depth, &labels, values, &got.hits), n, TOL, TOL);
        if config.fusion.uses_gates() {
            let w = &config.weights;
            let hidden = cpu::gates::hidden(&p, w, &got.obs, &before.memory, &before.confidence);
            assert_close(&pass("gates.hidden"), &got.hidden, &hidden, n, TOL, TOL);
            assert_close(&pass("gates.conv (alpha, beta)"), &got.gates, &cpu::gates::conv(&p, w, &got.obs, &got.hidden), n, TOL, 0.0);
        }
        let mut state = before.clone();
        let readout = cpu::fuse::fuse(&p, &got.obs, &got.gates, &mut state);
        assert_close(&pass("fuse readout"), &got.readout, &readout, n, TOL, TOL);
        assert_close(&pass("fuse memory"), &after.memory, &state.memory, n, TOL, TOL);
        assert_close(&pass("fuse confidence"), &after.confidence, &state.confidence, n, TOL, TOL);
        assert_close(&pass("fuse log-odds"), &after.aux, &state.aux, n, TOL, TOL);
        assert_close(&pass("fuse window ring"), &after.ring, &state.ring, n, TOL, TOL);
        let labels_cpu: Vec<u8> = cpu::decode::decode(&p, config.weights.head.as_ref(), &got.readout, &after.confidence, &after.aux)
            .into_iter()
            .map(|l| l as u8)
            .collect();
        assert_equal(&pass("decode"), &gpu.read_labels().unwrap(), &labels_cpu);
        cover(&p, &depth, &got.obs, &mut cov);
    }
    assert!(
        cov.behind_camera > 0
            && cov.off_image > 0
            && cov.border_visible > 0
            && cov.image_border > 0
            && (config.lift == LiftMode::Ray || cov.invalid_depth > 0),
        "{name}: the frames missed an edge case: {cov:?}"
    );
    // End to end, each side on its own state: labels agree on >= 99.9 % of voxels.
    let (g, c) = (gpu.read_labels().unwrap(), reference.read_labels());
    let same = g.iter().zip(&c).filter(|(a, b)| a == b).count();
    assert!(same as f64 >= 0.999 * g.len() as f64, "{name}: end to end, labels agree on only {same} of {} voxels", g.len());
    let truth = truth(&room, &config.grid);
    let (miou_gpu, miou_cpu) = (mean_iou(&g, &truth), mean_iou(&c, &truth));
    assert!((miou_gpu - miou_cpu).abs() <= 1e-4, "{name}: mIoU GPU {miou_gpu} vs CPU {miou_cpu}");
}

#[test]
fn every_pass_matches_its_cpu_twin_in_every_mode() {
    let Some(ctx) = gpu() else { return };
    let c = ROOM_CLASSES as usize + 2;
    let modes = [
        FusionMode::Smec,
        FusionMode::SmecNoMemory,
        FusionMode::SmecNoConfidence,
        FusionMode::SmecWriteOnly,
        FusionMode::SmecFixedBeta,
        FusionMode::Mean,
        FusionMode::Window(3),
        FusionMode::Last,
        FusionMode::Vote,
        FusionMode::Bayes,
        FusionMode::LogOdds,
    ];
    for (i, mode) in modes.into_iter().enumerate() {
        check_mode(&ctx, config(mode, LiftMode::Depth, random_weights(c, 5, ROOM_CLASSES as usize, false, 100 + i as u64)), 5);
    }
}

#[test]
fn default_prior_and_a_head_match() {
    let Some(ctx) = gpu() else { return };
    let c = ROOM_CLASSES as usize + 2;
    // 12 frames: enough views for the confidence (and so rho) to saturate.
    check_mode(&ctx, config(FusionMode::Smec, LiftMode::Depth, Weights::prior(c)), 12);
    check_mode(&ctx, config(FusionMode::Smec, LiftMode::Depth, random_weights(c, 16, ROOM_CLASSES as usize, true, 9)), 4);
}

#[test]
fn ray_lift_matches() {
    let Some(ctx) = gpu() else { return };
    let c = ROOM_CLASSES as usize + 2;
    check_mode(&ctx, config(FusionMode::Smec, LiftMode::Ray, random_weights(c, 4, ROOM_CLASSES as usize, false, 3)), 4);
    check_mode(&ctx, config(FusionMode::Mean, LiftMode::Ray, Weights::prior(c)), 3);
}

#[test]
fn probabilities_and_features_match() {
    let Some(ctx) = gpu() else { return };
    let c = ROOM_CLASSES as usize + 2;
    let k = ROOM_CLASSES as usize;
    check_input(&ctx, config(FusionMode::Smec, LiftMode::Depth, random_weights(c, 4, k, false, 21)), 4, PixelInput::Probs);
    check_input(&ctx, config(FusionMode::Vote, LiftMode::Depth, Weights::prior(c)), 3, PixelInput::Probs);
    check_input(&ctx, config(FusionMode::Mean, LiftMode::Ray, Weights::prior(c)), 3, PixelInput::Probs);
    // Five signed feature channels, mapped to classes by a head.
    let mut features = config(FusionMode::Smec, LiftMode::Depth, random_weights(5, 4, k, true, 22));
    features.features = Some(5);
    check_input(&ctx, features.clone(), 4, PixelInput::Features(5));
    features.lift = LiftMode::Ray;
    check_input(&ctx, features, 3, PixelInput::Features(5));
}
