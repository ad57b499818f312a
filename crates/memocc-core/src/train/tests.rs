//! The backward pass against central differences (f64), on a small random grid with
//! voxels at the border, unseen voxels, memory from before the first step and a
//! confidence that moves rho; every variant, with and without a head.

use super::*;
use crate::weights::Head;
use crate::Weights;

/// A small deterministic generator (xorshift64*), uniform in [0, 1).
struct Rand(u64);

impl Rand {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) / (1u64 << 24) as f32
    }
    fn sym(&mut self, scale: f32) -> f32 {
        (2.0 * self.next() - 1.0) * scale
    }
}

const DIMS: [usize; 3] = [4, 3, 3];
const C: usize = 5;
const H: usize = 3;

fn sequence(rng: &mut Rand, steps: usize, classes: usize) -> Sequence {
    let n: usize = DIMS.iter().product();
    let steps = (0..steps)
        .map(|_| {
            let v: Vec<f32> = (0..n).map(|_| if rng.next() < 0.7 { 1.0 } else { 0.0 }).collect();
            let mut x = vec![0.0; n * C];
            for i in 0..n {
                if v[i] != 0.0 {
                    // Shares of one or two channels (a distribution, as lift writes).
                    let (a, b) = ((rng.next() * C as f32) as usize % C, (rng.next() * C as f32) as usize % C);
                    let share = rng.next();
                    x[i * C + a] += share;
                    x[i * C + b] += 1.0 - share;
                }
            }
            let planes: Vec<f32> = (0..C).flat_map(|k| (0..n).map(move |i| (k, i))).map(|(k, i)| x[i * C + k]).chain(v.iter().copied()).collect();
            Step::from_planes(&planes, C, n)
        })
        .collect();
    let target = (0..n).map(|i| if i % 7 == 3 { IGNORE } else { (rng.next() * (classes + 1) as f32) as u16 % (classes as u16 + 1) }).collect();
    let h0 = (0..n * C).map(|i| if i % 3 == 0 { rng.next() * 0.5 } else { 0.0 }).collect();
    let c0 = (0..n).map(|_| (rng.next() * 12.0).floor()).collect();
    Sequence { dims: DIMS, channels: C, steps, target, h0, c0 }
}

fn random_weights(rng: &mut Rand, head: bool) -> Weights {
    let mut w = Weights::prior(C);
    w.hidden = H;
    for g in [&mut w.write_gate, &mut w.read_gate] {
        g.w1 = (0..H * (2 * C + 2)).map(|_| rng.sym(1.0)).collect();
        g.b1 = (0..H).map(|_| rng.sym(0.5)).collect();
        g.w2 = (0..H * 27).map(|_| rng.sym(0.4)).collect();
        g.b2 = rng.sym(0.5);
    }
    let outputs = C - 1; // free + K classes, K = C - 2
    w.head = head.then(|| Head { w: (0..outputs * C).map(|_| rng.sym(1.0)).collect(), b: (0..outputs).map(|_| rng.sym(0.5)).collect() });
    w
}

fn check(variant: Variant, head: bool, seed: u64) {
    check_with(variant, head, seed, 0.0);
}

fn check_with(variant: Variant, head: bool, seed: u64, relapse_weight: f32) {
    let mut rng = Rand(seed);
    let weights = random_weights(&mut rng, head);
    let seq = sequence(&mut rng, 3, C - 2);
    let setup = Setup { variant, tau: 8.0, c_max: 64.0, relapse_weight };
    let net: Net<f64> = Net::from_weights(&weights);
    let unrolled = forward(&net, &setup, &seq);
    assert!(unrolled.loss().is_finite() && unrolled.loss() > 0.0);
    let analytic = backward(&net, &setup, &seq, &unrolled).flat();
    let flat = net.flat();
    let eps = 1e-6;
    let mut worst = (0.0f64, 0usize, 0.0, 0.0);
    let mut nonzero = 0;
    for p in 0..flat.len() {
        let loss_at = |delta: f64| {
            let mut moved = net.clone();
            let mut f = flat.clone();
            f[p] += delta;
            moved.set_flat(&f);
            forward(&moved, &setup, &seq).loss()
        };
        let numeric = (loss_at(eps) - loss_at(-eps)) / (2.0 * eps);
        // Relative, with a floor: central differences carry ~1e-9 of rounding.
        let err = (numeric - analytic[p]).abs() / (1e-3 + analytic[p].abs().max(numeric.abs()));
        nonzero += (analytic[p] != 0.0) as usize;
        if err > worst.0 {
            worst = (err, p, analytic[p], numeric);
        }
    }
    assert!(worst.0 < 1e-4, "{variant:?}, head {head}: parameter {} analytic {} numeric {} (relative error {})", worst.1, worst.2, worst.3, worst.0);
    // Unused parameters have no gradient (the read gate with a fixed beta, or where the
    // readout is the memory); the rest do.
    let used = if matches!(variant, Variant::FixedBeta(_) | Variant::WriteOnly) { flat.len() - (H * (2 * C + 2) + H + 27 * H + 1) } else { flat.len() };
    // (A unit dead at every voxel has none either.)
    assert!(nonzero * 2 >= used, "{variant:?}: only {nonzero} of {used} parameters have a gradient");
}

#[test]
fn every_gradient_matches_central_differences() {
    for (i, variant) in [Variant::Smec, Variant::NoConfidence, Variant::WriteOnly, Variant::FixedBeta(0.3)].into_iter().enumerate() {
        check(variant, false, 11 + i as u64);
    }
    check(Variant::Smec, true, 21);
    check(Variant::WriteOnly, true, 22);
    // The relapse weight scales some voxels' terms (weights fixed by the forward pass).
    check_with(Variant::Smec, false, 31, 3.0);
    check_with(Variant::Smec, true, 32, 3.0);
}

#[test]
fn the_relapse_weight_weighs_the_voxels_the_previous_step_got_wrong() {
    let mut rng = Rand(41);
    let weights = random_weights(&mut rng, true);
    let seq = sequence(&mut rng, 3, C - 2);
    let net: Net<f64> = Net::from_weights(&weights);
    let at = |w: f32| forward(&net, &Setup { variant: Variant::Smec, tau: 8.0, c_max: 64.0, relapse_weight: w }, &seq).step_losses;
    let (plain, weighted) = (at(0.0), at(3.0));
    // Step 0 has no previous step; later steps have voxels that were decoded wrongly.
    assert_eq!(plain[0], weighted[0]);
    assert!(weighted[1] > plain[1] && weighted[2] > plain[2], "{plain:?} vs {weighted:?}");
}

#[test]
fn forward_and_backward_are_deterministic() {
    let mut rng = Rand(5);
    let weights = random_weights(&mut rng, true);
    let seq = sequence(&mut rng, 4, C - 2);
    let setup = Setup { variant: Variant::Smec, tau: 8.0, c_max: 64.0, relapse_weight: 0.0 };
    let net: Net<f32> = Net::from_weights(&weights);
    let run = || {
        let u = forward(&net, &setup, &seq);
        (u.loss(), backward(&net, &setup, &seq, &u).flat())
    };
    let (a, b) = (run(), run());
    assert_eq!(a.0.to_bits(), b.0.to_bits());
    assert!(a.1.iter().zip(&b.1).all(|(x, y)| x.to_bits() == y.to_bits()));
}

#[test]
fn adam_steps_lower_the_loss() {
    let mut rng = Rand(9);
    let weights = random_weights(&mut rng, false);
    let seq = sequence(&mut rng, 3, C - 2);
    let setup = Setup { variant: Variant::Smec, tau: 8.0, c_max: 64.0, relapse_weight: 0.0 };
    let mut net: Net<f32> = Net::from_weights(&weights);
    let first = forward(&net, &setup, &seq).loss();
    let mut adam = Adam::new(net.flat().len(), 0.02);
    for _ in 0..40 {
        let u = forward(&net, &setup, &seq);
        let g = backward(&net, &setup, &seq, &u);
        adam.step(&mut net, &g);
    }
    let last = forward(&net, &setup, &seq).loss();
    assert!(last < 0.9 * first, "loss {first} -> {last}");
}

fn two_epochs_setup() -> (Net<f32>, Setup, Vec<Sequence>) {
    let mut rng = Rand(31);
    let weights = random_weights(&mut rng, true);
    let sequences = (0..3).map(|_| sequence(&mut rng, 3, C - 2)).collect();
    (Net::from_weights(&weights), Setup { variant: Variant::Smec, tau: 8.0, c_max: 64.0, relapse_weight: 0.0 }, sequences)
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    let (net0, setup, seqs) = two_epochs_setup();
    let base = Weights::prior(C);
    let settings = serde_json::json!({ "seed": 4, "variant": "smec" });
    let mut straight = (net0.clone(), Adam::new(net0.flat().len(), 0.01));
    for epoch in 0..2 {
        train_epoch(&mut straight.0, &mut straight.1, &setup, &seqs, 4, epoch, |_, _| {});
    }
    let (mut net, mut adam) = (net0.clone(), Adam::new(net0.flat().len(), 0.01));
    let loss = train_epoch(&mut net, &mut adam, &setup, &seqs, 4, 0, |_, _| {});
    let saved = Checkpoint { weights: net.to_weights(&base), adam, epoch: 1, settings: settings.clone(), history: vec![epoch_record(1, Some(loss), None)] };
    let resumed = Checkpoint::from_bytes(&saved.to_bytes(), "test").unwrap();
    assert_eq!(resumed, saved, "a checkpoint reads back as written");
    resumed.check_settings(&settings, "test").unwrap();
    let (mut net, mut adam) = (Net::from_weights(&resumed.weights), resumed.adam);
    train_epoch(&mut net, &mut adam, &setup, &seqs, 4, resumed.epoch, |_, _| {});
    assert_eq!(net.flat(), straight.0.flat(), "resumed weights equal the uninterrupted run's");
    assert_eq!(adam, straight.1);
}

#[test]
fn bad_checkpoints_are_refused_with_the_problem_named() {
    let (net, _, _) = two_epochs_setup();
    let settings = serde_json::json!({ "seed": 4, "seq": 10 });
    let good = Checkpoint { weights: net.to_weights(&Weights::prior(C)), adam: Adam::new(net.flat().len(), 0.01), epoch: 3, settings: settings.clone(), history: Vec::new() };
    let bytes = good.to_bytes();
    let err = Checkpoint::from_bytes(&bytes[..bytes.len() / 2], "half.ckpt").unwrap_err().to_string();
    assert!(err.contains("half.ckpt") && err.contains("truncated or corrupt"), "{err}");
    let err = Checkpoint::from_bytes(&good.weights.to_bytes(), "w.safetensors").unwrap_err().to_string();
    assert!(err.contains("not a checkpoint"), "{err}");
    let mut other = good.clone();
    other.adam.m.pop();
    let err = Checkpoint::from_bytes(&other.to_bytes(), "short.ckpt").unwrap_err().to_string();
    assert!(err.contains("moments"), "{err}");
    let err = good.check_settings(&serde_json::json!({ "seed": 4, "seq": 20 }), "old.ckpt").unwrap_err().to_string();
    assert!(err.contains("seq = 10") && err.contains("seq = 20"), "{err}");
}

mod key_layer {
    use super::Rand;
    use crate::bank::keys::Projection;
    use crate::train::keys::*;

    /// Rooms whose pooled observations share a large channel 0 (free space every room
    /// has) and differ in a small room-specific pattern on the other channels.
    fn rooms(model: &KeyModel, rng: &mut Rand, count: usize, channels: usize, cells: usize) -> Vec<KeyRoom> {
        let patterns: Vec<Vec<f32>> = (0..count).map(|_| (0..(channels - 1) * cells).map(|_| 0.08 * rng.next()).collect()).collect();
        let mut frame = |r: usize| -> Vec<f32> {
            let mut out: Vec<f32> = (0..cells).map(|_| 0.8 + 0.2 * rng.next()).collect();
            out.extend(patterns[r].iter().map(|p| p * (0.5 + rng.next())));
            out
        };
        (0..count)
            .map(|r| {
                let (scene, queries): (Vec<_>, Vec<_>) = ((0..4).map(|_| frame(r)).collect(), (0..3).map(|_| frame(r)).collect());
                model.room(&scene, &queries)
            })
            .collect()
    }

    #[test]
    fn gradient_matches_central_differences() {
        let mut rng = Rand(0x6b65_7973);
        let (channels, cells) = (3, 2);
        let mut model = KeyModel::new(Projection::gaussian(channels * cells, 5, 9), channels);
        let mut p = vec![1.2, 0.7, 1.1, 0.1, -0.05, 0.2];
        p.extend((0..5).map(|j| 0.1 * j as f32 - 0.2));
        model.set_flat(&p);
        let data = rooms(&model, &mut rng, 3, channels, cells);
        let (_, grad) = fold_loss(&model, &data, &KeyLoss::default());
        assert!(grad.iter().any(|g| g.abs() > 1e-3), "a gradient to check: {grad:?}");
        for p in 0..grad.len() {
            let h = 1e-6;
            let at = |d: f64| {
                let mut m = model.clone();
                match p {
                    _ if p < channels => m.gain[p] += d,
                    _ if p < 2 * channels => m.offset[p - channels] += d,
                    _ => m.bias[p - 2 * channels] += d,
                }
                fold_loss(&m, &data, &KeyLoss::default()).0
            };
            let numeric = (at(h) - at(-h)) / (2.0 * h);
            assert!((numeric - grad[p]).abs() <= 1e-6 + 1e-5 * numeric.abs(), "parameter {p}: analytic {} vs numeric {numeric}", grad[p]);
        }
    }

    #[test]
    fn the_written_layer_gives_the_models_keys() {
        let mut rng = Rand(5);
        let mut model = KeyModel::new(Projection::gaussian(12, 8, 3), 4);
        let mut p = vec![0.5, 2.0, 1.0, 0.25, 0.3, -0.1, 0.0, 0.05];
        p.extend((0..8).map(|j| 0.05 * j as f32));
        model.set_flat(&p);
        let layer = Projection::learned(&model.to_weights());
        let pooled: Vec<f32> = (0..12).map(|_| rng.next()).collect();
        let key = layer.key(&pooled).unwrap();
        let own = model.key(&model.project(&pooled)).unwrap();
        let worst = key.iter().zip(&own).map(|(&a, b)| (a as f64 - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-5, "the written layer's key differs from the model's by {worst}");
        let one = model.room(&[pooled.clone()], &[]);
        assert_eq!(retrieval(&model, &[one], 0.0), (0, 0, 0), "no queries, nothing counted");
    }

    #[test]
    fn training_finds_the_rooms_the_shared_channel_hides() {
        let mut rng = Rand(77);
        let (channels, cells) = (4, 8);
        let mut model = KeyModel::new(Projection::gaussian(channels * cells, 64, 1), channels);
        let data = rooms(&model, &mut rng, 6, channels, cells);
        let (right_before, hits_before, queries) = retrieval(&model, &data, 0.72);
        let first = fold_loss(&model, &data, &KeyLoss::default()).0;
        let last = train_keys(&mut model, std::slice::from_ref(&data), &KeyLoss::default(), 150, 0.05, |_, _, _| {});
        let (right, hits, _) = retrieval(&model, &data, 0.72);
        assert!(last < 0.5 * first, "loss {first} -> {last}");
        assert!(right == queries && hits == queries && (right_before < queries || hits_before < queries), "right {right_before} -> {right}, hits {hits_before} -> {hits} of {queries}");
        let again = {
            let mut m = KeyModel::new(Projection::gaussian(channels * cells, 64, 1), channels);
            train_keys(&mut m, std::slice::from_ref(&data), &KeyLoss::default(), 150, 0.05, |_, _, _| {});
            m
        };
        assert_eq!(again, model, "deterministic");
    }
}
