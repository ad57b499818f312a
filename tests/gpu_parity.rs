//! Every pass on the GPU against its CPU twin on the same inputs (docs/ARCHITECTURE.md,
//! "Tests"): integers exactly, floats within 1e-5 + 1e-5 |c|. Each frame feeds the twins
//! the GPU's own inputs for that pass (read back), so a failure points at one pass; each
//! test is named after its pass, so `cargo test splat` runs the splat parity test.

mod support;

use memocc_core::brick_slots::SlotTable;
use memocc_core::cpu;
use memocc_core::params::PassParams;
use memocc_core::{CpuMapper, Frame, FusionMode, GateWeights, Head, LiftMode, MapperConfig, Semantics, Weights};
use memocc_gpu::GpuMapper;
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
    /// Frames whose active bricks were not the whole grid.
    sparse_frames: usize,
    /// Voxels (TSDF geometry) a surface only through the neighbour test: too few
    /// crossings, centre not inside.
    neighbour_surfaces: usize,
}

/// Equal element for element; else how many differ and the first.
fn same<T: PartialEq + std::fmt::Debug>(what: &str, a: &[T], b: &[T]) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let differ: Vec<usize> = (0..a.len()).filter(|&i| a[i] != b[i]).collect();
    if let Some(&i) = differ.first() {
        panic!("{what}: {} of {} differ, first at {i}: {:?} vs {:?}", differ.len(), a.len(), a[i], b[i]);
    }
}

/// Labels packed four to a word, as `cpu::decode` keeps them.
fn pack_labels(bytes: &[u8]) -> Vec<u32> {
    bytes.chunks(4).map(|c| c.iter().enumerate().fold(0u32, |w, (i, &b)| w | (b as u32) << (8 * i))).collect()
}

fn cover(p: &PassParams, slots: &SlotTable, depth: &[f32], obs: &[f32], cov: &mut Coverage) {
    let grid = p.grid();
    let (n, c) = (p.voxel_count(), p.channels());
    for voxel in 0..grid.voxel_count() {
        let at = grid.voxel_coords(voxel);
        let (pixel, z) = cpu::project_voxel(p, at, false);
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
        let [x, y, zz] = at;
        let border = x == 0 || y == 0 || zz == 0 || x + 1 == grid.dims[0] || y + 1 == grid.dims[1] || zz + 1 == grid.dims[2];
        if border && slots.voxel(at).is_some_and(|id| obs[c * n + id] > 0.0) {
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

/// The passes a test compares (each frame still runs them all, on both sides).
#[derive(Clone, Copy, PartialEq)]
enum Check {
    Splat,
    Lift,
    ProjectVote,
    Gates,
    Fuse,
    Decode,
    /// The TSDF geometry's surface words against the CPU mapper's own TSDF.
    Surface,
    /// Each mapper on its own state: labels and mIoU agree.
    EndToEnd,
}

const ALL_MODES: [FusionMode; 11] = [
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

/// Run `frames` frames through the GPU mapper and the CPU twins; compare the `checks`.
fn check(ctx: &memocc_gpu::Context, config: MapperConfig, frames: usize, input: PixelInput, checks: &[Check]) {
    let name = format!("{} ({:?} lift)", config.fusion, config.lift);
    let mut gpu = GpuMapper::new(ctx, config.clone()).unwrap();
    let mut reference = CpuMapper::new(config.clone()).unwrap();
    let room = Room::new();
    let mut rng = Rng(7);
    // 61 x 47: no power of two, so per-pixel passes that take pixels in runs (splat's
    // 16) end mid-row and mid-run.
    let opts = RenderOptions { width: 61, height: 47, depth_sigma: 0.01, label_noise: 0.2, invalid: 0.08, ..Default::default() };
    let mut cov = Coverage::default();
    for (t, pose) in orbit(frames).into_iter().enumerate() {
        let mut frame = render(&room, pose, &opts, &mut rng);
        with_input(&mut frame, input, &mut rng);
        if config.lift == LiftMode::Ray {
            frame.depth = None;
        }
        // By voxel id, as the twins hold them.
        let before = gpu.read_pooled_state().unwrap();
        // Per-frame buffers keep what earlier frames left where a pass does not write:
        // the twins start from the GPU's own buffers, as the GPU does.
        let prev = gpu.read_intermediates().unwrap();
        let labels_before = gpu.read_labels().unwrap();
        gpu.integrate(&frame).unwrap();
        reference.integrate(&frame).unwrap();
        let got = gpu.read_intermediates().unwrap();
        let after = gpu.read_pooled_state().unwrap();
        let p = PassParams::new(&config, &frame, t as u32);
        let depth = frame.sanitized_depth(config.depth_max);
        let labels = frame.label_ids();
        let values = frame.pixel_values();
        let pass = |what: &str| format!("{name}, frame {t}, {what}");
        let n = config.pool_voxels();
        // The twin's brick lists: the GPU's must be the same sets (a brick at the margin
        // may differ where the box test rounds the other way; no voxel depends on it).
        // Its slots from the GPU's table before the frame are the GPU's after it where
        // the lists agree (lavapipe rounds as the twin does); the twins below run on the
        // GPU's table, so that a margin brick a real GPU rounds otherwise shifts no slot.
        let mut twin_slots = prev.slots.clone();
        let bricks = cpu::active_bricks::active_bricks(&p, &mut twin_slots, &depth);
        if ctx.is_software() {
            assert_eq!(twin_slots, got.slots, "{}", pass("slot table"));
        }
        assert!(got.slots.count >= prev.slots.count && got.slots.refused == 0, "{}", pass("slot table grows"));
        let slots = &got.slots;
        for (what, gpu_list, cpu_list) in [("active", &got.bricks.active, &bricks.active), ("dilated", &got.bricks.dilated, &bricks.dilated)] {
            let differ = gpu_list.iter().filter(|b| !cpu_list.contains(b)).count() + cpu_list.iter().filter(|b| !gpu_list.contains(b)).count();
            assert!(differ * 100 <= cpu_list.len(), "{}: {differ} of {} bricks differ", pass(what), cpu_list.len());
        }
        cov.sparse_frames += (bricks.active.len() < cpu::active_bricks::brick_count(&config.grid)) as usize;
        let mut reset_obs = prev.obs.clone();
        cpu::active_bricks::reset(&p, slots, &prev.bricks.active, &mut vec![0; (config.channels() as usize + 1) * n], &mut reset_obs);

        if checks.contains(&Check::Splat) {
            assert_eq!(config.lift, LiftMode::Depth, "splat runs in depth mode only");
            // The reset left every counter zero: the splat's counts alone.
            let mut want = vec![0; got.hits.len()];
            cpu::splat::splat(&p, slots, &depth, &labels, values, &got.surface, &mut want);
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
        if checks.contains(&Check::Surface) {
            // Each mapper fuses its own TSDF (slots may differ; the words are per voxel):
            // compared in grid order.
            let cpu_inter = reference.intermediates();
            let want = cpu_inter.slots.gather(&cpu_inter.surface, 0, 0);
            assert_eq!(got.surface.len(), n, "{}", pass("surface words"));
            let got_words = slots.gather(&got.surface, 0, 0);
            let differ = got_words.iter().zip(&want).filter(|(a, b)| a != b).count();
            let marked = want.iter().filter(|&&w| w != 0).count();
            assert!(marked > 20, "{}: only {marked} voxels hold a crossing", pass("surface words"));
            // A crossing on a voxel face can land next door where a*b+c is fused.
            assert!(differ * 200 <= marked, "{}: {differ} of {marked} words differ", pass("surface words"));
            // The class evidence at the crossings the frame sees (SEEN_CROSSING; splat
            // adds the points of the other voxels) is the reference mapper's, counter by
            // counter, in grid order.
            let seen = want.iter().filter(|&&w| w & cpu::tsdf_surface::SEEN_CROSSING != 0).count();
            assert!(seen * 4 >= marked, "{}: only {seen} of {marked} marked voxels see a crossing", pass("surface evidence"));
            let planes = config.channels() as usize + 1;
            let (want_hits, got_hits) = (cpu_inter.slots.gather_planes(&cpu_inter.hits, planes, 0), slots.gather_planes(&got.hits, planes, 0));
            let cells = want_hits.iter().filter(|&&h| h > 0).count();
            let differ = want_hits.iter().zip(&got_hits).filter(|(a, b)| a != b).count();
            assert!(differ * 200 <= cells, "{}: {differ} of {cells} hit cells differ", pass("surface evidence"));
            let want = &cpu_inter.surface;
            cov.neighbour_surfaces += cpu_inter
                .slots
                .allocated_voxels()
                .filter(|&(v, at)| {
                    let word = want[v];
                    let few = word & cpu::tsdf_surface::CENTRE_INSIDE == 0 && cpu::tsdf_surface::crossings(word).iter().sum::<u32>() < p.geometry[1];
                    few && cpu::tsdf_surface::is_surface(want, &cpu_inter.slots, v, at, p.geometry[1])
                })
                .count();
        }
        if checks.contains(&Check::Lift) {
            let (mut obs, mut xsupport) = (reset_obs.clone(), prev.xsupport.clone());
            cpu::lift::lift(&p, slots, &bricks.active, &depth, &labels, values, &got.hits, &got.surface, &mut obs, &mut xsupport);
            assert_close(&pass("lift"), &got.obs, &obs, n, TOL, TOL);
            assert_equal(&pass("lift, support of x"), &got.xsupport, &xsupport);
        }
        if checks.contains(&Check::ProjectVote) {
            assert_close(&pass("project_vote"), &got.obs, &cpu::project_vote::project_vote(&p, slots, &depth, &labels, values), n, TOL, TOL);
        }
        if checks.contains(&Check::Gates) {
            assert!(config.fusion.uses_gates(), "{name} has no gates to compare");
            let w = &config.weights;
            let mut hidden = prev.hidden.clone();
            cpu::gates::hidden(&p, slots, &bricks.dilated, w, &got.obs, &got.xsupport, &before.memory, &before.support, &before.confidence, &mut hidden);
            assert_close(&pass("gates.hidden"), &got.hidden, &hidden, n, TOL, TOL);
            let mut gates = prev.gates.clone();
            cpu::gates::conv(&p, slots, &bricks.active, w, &got.obs, &got.hidden, &mut gates);
            assert_close(&pass("gates.conv (alpha, beta)"), &got.gates, &gates, n, TOL, 0.0);
        }
        if checks.contains(&Check::Fuse) {
            let mut state = before.clone();
            let mut readout = prev.readout.clone();
            cpu::fuse::fuse(&p, slots, &bricks.active, &got.obs, &got.xsupport, &got.gates, &mut state, &mut readout);
            assert_close(&pass("fuse readout"), &got.readout, &readout, n, TOL, TOL);
            assert_close(&pass("fuse memory"), &after.memory, &state.memory, n, TOL, TOL);
            assert_close(&pass("fuse confidence"), &after.confidence, &state.confidence, n, TOL, TOL);
            assert_close(&pass("fuse log-odds"), &after.aux, &state.aux, n, TOL, TOL);
            assert_close(&pass("fuse window ring"), &after.ring, &state.ring, n, TOL, TOL);
            assert_equal(&pass("fuse support"), &after.support, &state.support);
        }
        if checks.contains(&Check::Decode) {
            // The labels before, by id over this frame's table (a brick new to it reads
            // unobserved, as the GPU holds it).
            let mut words = pack_labels(&slots.scatter_planes(&labels_before, 1));
            let head = config.weights.head.as_ref();
            cpu::decode::settle(&p, slots, &prev.bricks.active, head, &before.memory, &before.support, &prev.obs, &before.confidence, &before.aux, &mut words);
            cpu::decode::decode(&p, slots, &bricks.active, head, &got.readout, &after.memory, &after.support, &got.obs, &after.confidence, &after.aux, &mut words);
            assert_equal(&pass("decode"), &gpu.read_labels().unwrap(), &slots.gather(&cpu::decode::unpack_labels(&words, n), 0, 255));
        }
        cover(&p, slots, &depth, &got.obs, &mut cov);
    }
    assert!(
        cov.behind_camera > 0
            && cov.off_image > 0
            && cov.border_visible > 0
            && cov.image_border > 0
            && (config.lift == LiftMode::Ray || cov.invalid_depth > 0)
            && (config.every_brick() || cov.sparse_frames > 0)
            && (!checks.contains(&Check::Surface) || cov.neighbour_surfaces > 0),
        "{name}: the frames missed an edge case: {cov:?}"
    );
    if checks.contains(&Check::EndToEnd) {
        let (g, c) = (gpu.read_labels().unwrap(), reference.read_labels());
        let same = g.iter().zip(&c).filter(|(a, b)| a == b).count();
        assert!(same as f64 >= 0.999 * g.len() as f64, "{name}: end to end, labels agree on only {same} of {} voxels", g.len());
        let truth = truth(&room, &config.grid);
        let (miou_gpu, miou_cpu) = (mean_iou(&g, &truth), mean_iou(&c, &truth));
        assert!((miou_gpu - miou_cpu).abs() <= 1e-4, "{name}: mIoU GPU {miou_gpu} vs CPU {miou_cpu}");
    }
}

const C: usize = ROOM_CLASSES as usize + 2;
const K: usize = ROOM_CLASSES as usize;

/// The feature-input config: five signed channels, mapped to classes by a head.
fn features_config(lift: LiftMode) -> MapperConfig {
    let mut features = config(FusionMode::Smec, lift, random_weights(5, 4, K, true, 22));
    features.features = Some(5);
    features
}

#[test]
fn splat_matches_its_cpu_twin_for_labels_probabilities_and_features() {
    let Some(ctx) = gpu() else { return };
    let only = &[Check::Splat];
    check(&ctx, config(FusionMode::Smec, LiftMode::Depth, Weights::prior(C)), 4, PixelInput::Labels, only);
    check(&ctx, config(FusionMode::Vote, LiftMode::Depth, Weights::prior(C)), 3, PixelInput::Probs, only);
    check(&ctx, features_config(LiftMode::Depth), 3, PixelInput::Features(5), only);
}

#[test]
fn lift_matches_its_cpu_twin_in_depth_and_ray_mode_for_every_input() {
    let Some(ctx) = gpu() else { return };
    let only = &[Check::Lift];
    for lift in [LiftMode::Depth, LiftMode::Ray] {
        check(&ctx, config(FusionMode::Smec, lift, random_weights(C, 4, K, false, 3)), 4, PixelInput::Labels, only);
        check(&ctx, config(FusionMode::Mean, lift, Weights::prior(C)), 3, PixelInput::Probs, only);
        check(&ctx, features_config(lift), 3, PixelInput::Features(5), only);
    }
}

/// The TSDF geometry: surface words, the lift that reads them, and the whole map.
fn tsdf_config(fusion: FusionMode, weights: Weights) -> MapperConfig {
    let mut config = config(fusion, LiftMode::Depth, weights);
    config.geometry = memocc_core::Geometry::tsdf_for(config.grid.voxel);
    config
}

#[test]
fn tsdf_surface_and_lift_match_their_cpu_twins_with_the_tsdf_geometry() {
    let Some(ctx) = gpu() else { return };
    let checks = &[Check::Surface, Check::Lift];
    check(&ctx, tsdf_config(FusionMode::Smec, Weights::prior(C)), 4, PixelInput::Labels, checks);
    check(&ctx, tsdf_config(FusionMode::Vote, Weights::prior(C)), 3, PixelInput::Probs, checks);
    let mut features = features_config(LiftMode::Depth);
    features.geometry = memocc_core::Geometry::tsdf_for(features.grid.voxel);
    check(&ctx, features, 3, PixelInput::Features(5), checks);
    for mode in [FusionMode::Smec, FusionMode::Mean, FusionMode::Vote] {
        check(&ctx, tsdf_config(mode, Weights::prior(C)), 6, PixelInput::Labels, &[Check::EndToEnd]);
    }
}

#[test]
fn project_vote_matches_its_cpu_twin_for_labels_and_probabilities() {
    let Some(ctx) = gpu() else { return };
    let checks = &[Check::ProjectVote, Check::Fuse, Check::Decode, Check::EndToEnd];
    check(&ctx, config(FusionMode::ProjectVote, LiftMode::Depth, Weights::prior(C)), 5, PixelInput::Labels, checks);
    check(&ctx, config(FusionMode::ProjectVote, LiftMode::Depth, Weights::prior(C)), 3, PixelInput::Probs, checks);
}

#[test]
fn gates_match_their_cpu_twin_in_every_gated_mode_with_random_and_prior_weights() {
    let Some(ctx) = gpu() else { return };
    for (i, mode) in ALL_MODES.into_iter().filter(|m| m.uses_gates()).enumerate() {
        check(&ctx, config(mode, LiftMode::Depth, random_weights(C, 5, K, false, 100 + i as u64)), 5, PixelInput::Labels, &[Check::Gates]);
    }
    // 12 frames: enough views for the confidence (and so rho) to saturate.
    check(&ctx, config(FusionMode::Smec, LiftMode::Depth, Weights::prior(C)), 12, PixelInput::Labels, &[Check::Gates]);
    check(&ctx, config(FusionMode::Smec, LiftMode::Ray, random_weights(C, 4, K, false, 3)), 4, PixelInput::Labels, &[Check::Gates]);
}

#[test]
fn fuse_matches_its_cpu_twin_in_every_mode() {
    let Some(ctx) = gpu() else { return };
    for (i, mode) in ALL_MODES.into_iter().enumerate() {
        check(&ctx, config(mode, LiftMode::Depth, random_weights(C, 5, K, false, 100 + i as u64)), 5, PixelInput::Labels, &[Check::Fuse]);
    }
    check(&ctx, config(FusionMode::Vote, LiftMode::Depth, Weights::prior(C)), 3, PixelInput::Probs, &[Check::Fuse]);
}

#[test]
fn decode_matches_its_cpu_twin_in_every_mode_and_with_a_head() {
    let Some(ctx) = gpu() else { return };
    for (i, mode) in ALL_MODES.into_iter().enumerate() {
        check(&ctx, config(mode, LiftMode::Depth, random_weights(C, 5, K, false, 100 + i as u64)), 5, PixelInput::Labels, &[Check::Decode]);
    }
    check(&ctx, config(FusionMode::Smec, LiftMode::Depth, random_weights(C, 16, K, true, 9)), 4, PixelInput::Labels, &[Check::Decode]);
    // EmbodiedScan's K = 80: the head's 81 logits take two walks of the support
    // (decode.wgsl's HEAD_ROWS), the second one past the image's last row.
    let embodiedscan = MapperConfig::new(Room::grid(), 80, random_weights(82, 16, 80, true, 10));
    check(&ctx, embodiedscan, 4, PixelInput::Labels, &[Check::Decode]);
    check(&ctx, features_config(LiftMode::Ray), 3, PixelInput::Features(5), &[Check::Decode]);
}

#[test]
fn gpu_and_cpu_mappers_agree_end_to_end_in_every_mode_and_input() {
    let Some(ctx) = gpu() else { return };
    for (i, mode) in ALL_MODES.into_iter().enumerate() {
        check(&ctx, config(mode, LiftMode::Depth, random_weights(C, 5, K, false, 100 + i as u64)), 5, PixelInput::Labels, &[Check::EndToEnd]);
    }
    check(&ctx, config(FusionMode::Smec, LiftMode::Depth, Weights::prior(C)), 12, PixelInput::Labels, &[Check::EndToEnd]);
    check(&ctx, config(FusionMode::Mean, LiftMode::Ray, Weights::prior(C)), 3, PixelInput::Probs, &[Check::EndToEnd]);
    check(&ctx, features_config(LiftMode::Depth), 4, PixelInput::Features(5), &[Check::EndToEnd]);
}

/// Every mapper made from one context shares its pipelines: a pass is built once per
/// setting it reads (prelude.wgsl's overrides), and a second mapper of the same
/// settings builds nothing new.
#[test]
fn pipelines_are_built_once_per_context() {
    let Some(ctx) = gpu() else { return };
    let frame = render(&Room::new(), orbit(1)[0], &RenderOptions::default(), &mut Rng(1));
    for mode in ALL_MODES {
        let mut mapper = GpuMapper::new(&ctx, config(mode, LiftMode::Depth, Weights::prior(C))).unwrap();
        mapper.integrate(&frame).unwrap();
    }
    let built = ctx.pipelines_built();
    let gated = ALL_MODES.iter().filter(|m| m.uses_gates()).count();
    assert_eq!(
        built,
        8 + 3 * ALL_MODES.len() + 2 * gated,
        "active_bricks (6 entry points), splat and lift once; fuse and decode (2) per mode; gates.hidden and gates.conv per gated mode"
    );
    let mut again = GpuMapper::new(&ctx, config(FusionMode::Smec, LiftMode::Depth, Weights::prior(C))).unwrap();
    again.integrate(&frame).unwrap();
    memocc_gpu::bank_passes::pool(&ctx, &memocc_core::cpu::pool::ResampleParams::new([4, 4, 4], [2, 2, 2], 1), &[1.0; 64]).unwrap();
    memocc_gpu::bank_passes::pool(&ctx, &memocc_core::cpu::pool::ResampleParams::new([4, 4, 4], [2, 2, 2], 1), &[1.0; 64]).unwrap();
    assert_eq!(ctx.pipelines_built(), built + 1, "a second mapper builds nothing; the pool pass once");
}

/// The sparse schedule (passes over the bricks a frame can see, and over the channels a
/// voxel holds) against the dense one (`dense_passes`: every brick and every channel,
/// every frame) of the same rule: the same map on every voxel, bit for bit, on both
/// backends, in modes that skip unseen voxels, with and without a head, on the
/// EmbodiedScan grid and on the test room's (whose bricks are cut by its far faces).
#[test]
fn sparse_passes_give_the_dense_result_on_every_voxel() {
    let Some(ctx) = gpu() else { return };
    let room = Room::new();
    let embodiedscan = memocc_core::GridSpec { min: [-2.4, -2.4, -0.3], ..memocc_core::GridSpec::EMBODIEDSCAN };
    for (grid, fusion, geometry, head) in [
        (Room::grid(), FusionMode::Smec, memocc_core::Geometry::Hits, false),
        (Room::grid(), FusionMode::Smec, memocc_core::Geometry::Hits, true),
        (Room::grid(), FusionMode::Vote, memocc_core::Geometry::tsdf_for(Room::grid().voxel), false),
        (Room::grid(), FusionMode::Mean, memocc_core::Geometry::Hits, false),
        (embodiedscan, FusionMode::Smec, memocc_core::Geometry::tsdf_for(embodiedscan.voxel), false),
        (embodiedscan, FusionMode::LogOdds, memocc_core::Geometry::Hits, false),
    ] {
        let mut sparse = config(fusion, LiftMode::Depth, random_weights(C, 5, K, head, 41));
        sparse.grid = grid;
        sparse.geometry = geometry;
        let dense = MapperConfig { dense_passes: true, ..sparse.clone() };
        let (mut gpu_sparse, mut gpu_dense) = (GpuMapper::new(&ctx, sparse.clone()).unwrap(), GpuMapper::new(&ctx, dense.clone()).unwrap());
        let (mut cpu_sparse, mut cpu_dense) = (CpuMapper::new(sparse).unwrap(), CpuMapper::new(dense).unwrap());
        let mut rng = Rng(3);
        let opts = RenderOptions { depth_sigma: 0.01, label_noise: 0.2, invalid: 0.08, ..Default::default() };
        let mut skipped = 0;
        for pose in orbit(6) {
            let frame = render(&room, pose, &opts, &mut rng);
            for m in [&mut gpu_sparse, &mut gpu_dense] {
                m.integrate(&frame).unwrap();
            }
            cpu_sparse.integrate(&frame).unwrap();
            cpu_dense.integrate(&frame).unwrap();
            skipped += memocc_core::cpu::active_bricks::brick_count(&grid) - cpu_sparse.intermediates().bricks.active.len();
            let name = format!("{fusion} on {:?}", grid.dims);
            same(&format!("{name}: GPU labels"), &gpu_sparse.read_labels().unwrap(), &gpu_dense.read_labels().unwrap());
            same(&format!("{name}: CPU labels"), &cpu_sparse.read_labels(), &cpu_dense.read_labels());
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for (what, a, b) in [("GPU", gpu_sparse.read_state().unwrap(), gpu_dense.read_state().unwrap()), ("CPU", cpu_sparse.state().clone(), cpu_dense.state().clone())] {
                same(&format!("{name}: {what} memory"), &bits(&a.memory), &bits(&b.memory));
                same(&format!("{name}: {what} confidence"), &bits(&a.confidence), &bits(&b.confidence));
                same(&format!("{name}: {what} log-odds"), &bits(&a.aux), &bits(&b.aux));
            }
        }
        assert!(skipped > 0, "{fusion} on {:?}: every frame saw every brick, so nothing was sparse", grid.dims);
    }
}
