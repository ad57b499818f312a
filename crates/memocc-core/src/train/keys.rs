//! Learning the bank's key layer (`lmeb.key.*`, DESIGN.md section 5) so that a frame's key
//! is nearest the scene key of its own room.
//!
//! The layer is the fixed seeded projection `P` of the untrained keys with a learned gain
//! `g_k` and offset `o_k` per observation channel k, and a learned bias `beta` in key
//! space: `z = P diag(g) (p - o) + beta`, written to the weights file as the plain
//! linear layer `W = P diag(g)`, `b = beta - W o`. Two numbers a channel and Dk for the
//! bias, not a free `Dk x Din` matrix: a few dozen training rooms cannot pin down 670k
//! weights, but they can say which classes tell rooms apart (furniture) and which every
//! room shares (free space, floor, wall) and should count less. The offset centres the
//! observation, so that unrelated rooms land near similarity 0 instead of sharing the
//! positive mean of every pooled class share; `beta`, a direction every key shares, lifts
//! the similarity of a room's partial views to its whole-room scene key over the hit
//! threshold while the other rooms stay below it.
//!
//! The loss mirrors retrieval. A fold holds rooms, each with the frames that make its
//! scene key (eq. 7: normalised mean of the frame keys) and query frames (re-entries). Per
//! query: hinges that put its own room above the hit threshold and the others below it,
//! `max(0, positive - s_own) + mean over others max(0, s_other - negative)`, plus
//! `ce_weight` times the cross-entropy of `softmax(s / T)` over the fold's rooms at its
//! own room, which orders the rooms. Mean over queries. Gradient by hand in f64, checked
//! against central differences (tests).

use rayon::prelude::*;

use super::{Adam, Step};
use crate::bank::keys::Projection;
use crate::bank::BankLayout;
use crate::weights::KeyWeights;

/// The loss's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyLoss {
    /// Softmax temperature of the similarities.
    pub temperature: f64,
    /// Weight of the cross-entropy beside the hinges: the hinges decide hits, the
    /// cross-entropy orders the rooms.
    pub ce_weight: f64,
    /// Hinge targets on either side of the hit threshold.
    pub positive: f64,
    pub negative: f64,
}

impl Default for KeyLoss {
    /// Around the default hit threshold 0.72.
    fn default() -> Self {
        KeyLoss { temperature: 0.05, ce_weight: 0.01, positive: 0.9, negative: 0.55 }
    }
}

/// A pooled observation through each channel's block of `P` (Dk x cells):
/// `A_k = P_k p_k`, for the channels with any value. With it a key costs Dk per channel,
/// not Dk x Din: `z = sum_k g_k (A_k - o_k B_k) + beta`, `B_k = P_k 1`.
#[derive(Clone, Debug)]
pub struct Projected {
    blocks: Vec<(usize, Vec<f64>)>,
}

/// One room of a fold: the frames of its scene key and its query frames.
#[derive(Clone, Debug)]
pub struct KeyRoom {
    pub scene: Vec<Projected>,
    pub queries: Vec<Projected>,
}

/// The trainable part: gain and offset per channel over a fixed projection.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyModel {
    pub base: Projection,
    /// Key cells per channel: input i belongs to channel `i / cells`.
    pub cells: usize,
    pub gain: Vec<f64>,
    pub offset: Vec<f64>,
    /// Dk.
    pub bias: Vec<f64>,
    /// `B_k = P_k 1` per channel (Dk each).
    block_sums: Vec<Vec<f64>>,
}

impl KeyModel {
    /// Gains 1, offsets and bias 0: the untrained keys.
    pub fn new(base: Projection, channels: usize) -> KeyModel {
        assert_eq!(base.inputs % channels, 0, "the projection's inputs are channels x cells");
        let cells = base.inputs / channels;
        let block_sums = (0..channels).map(|k| base.matrix.chunks_exact(base.inputs).map(|row| row[k * cells..(k + 1) * cells].iter().map(|&a| a as f64).sum()).collect()).collect();
        KeyModel { cells, gain: vec![1.0; channels], offset: vec![0.0; channels], bias: vec![0.0; base.outputs], block_sums, base }
    }

    /// A pooled observation (C x key cells) ready for [`fold_loss`].
    pub fn project(&self, pooled: &[f32]) -> Projected {
        assert_eq!(pooled.len(), self.base.inputs, "a pooled observation of C x key cells");
        let cells = self.cells;
        let blocks = (0..self.gain.len())
            .filter(|&k| pooled[k * cells..(k + 1) * cells].iter().any(|&p| p != 0.0))
            .map(|k| {
                let p = &pooled[k * cells..(k + 1) * cells];
                (k, self.base.matrix.chunks_exact(self.base.inputs).map(|row| row[k * cells..(k + 1) * cells].iter().zip(p).map(|(&a, &x)| a as f64 * x as f64).sum()).collect())
            })
            .collect();
        Projected { blocks }
    }

    /// A room from its pooled scene and query frames.
    pub fn room(&self, scene: &[Vec<f32>], queries: &[Vec<f32>]) -> KeyRoom {
        let project = |frames: &[Vec<f32>]| frames.par_iter().map(|p| self.project(p)).collect();
        KeyRoom { scene: project(scene), queries: project(queries) }
    }

    /// Parameters in Adam's order: gains, offsets, bias.
    pub fn flat(&self) -> Vec<f32> {
        self.gain.iter().chain(&self.offset).chain(&self.bias).map(|&v| v as f32).collect()
    }

    pub fn parameters(&self) -> usize {
        2 * self.gain.len() + self.bias.len()
    }

    pub fn set_flat(&mut self, p: &[f32]) {
        let c = self.gain.len();
        self.gain.iter_mut().zip(&p[..c]).for_each(|(g, &v)| *g = v as f64);
        self.offset.iter_mut().zip(&p[c..2 * c]).for_each(|(o, &v)| *o = v as f64);
        self.bias.iter_mut().zip(&p[2 * c..]).for_each(|(b, &v)| *b = v as f64);
    }

    /// The layer as the weights file holds it: `W = P diag(g)`, `b = beta - W o`.
    pub fn to_weights(&self) -> KeyWeights {
        let (din, cells) = (self.base.inputs, self.cells);
        let w: Vec<f32> = (0..self.base.outputs * din).map(|t| (self.base.matrix[t] as f64 * self.gain[(t % din) / cells]) as f32).collect();
        let b = w.chunks_exact(din).zip(&self.bias).map(|(row, beta)| (beta - row.iter().enumerate().map(|(i, &a)| a as f64 * self.offset[i / cells]).sum::<f64>()) as f32).collect();
        KeyWeights { w, b }
    }

    /// A frame's unit key under this model: None for a frame that saw nothing (as
    /// [`Projection::key`] has none) or a key with no direction.
    pub fn key(&self, frame: &Projected) -> Option<Vec<f64>> {
        self.unit_key(frame, &self.shared()).map(|k| k.0)
    }

    /// The key and the norm before normalising, given [`Self::shared`].
    fn unit_key(&self, frame: &Projected, shared: &[f64]) -> Option<(Vec<f64>, f64)> {
        if frame.blocks.is_empty() {
            return None;
        }
        unit(&self.pre_key(frame, shared))
    }

    /// What every key shares: `beta - sum_k g_k o_k B_k`.
    fn shared(&self) -> Vec<f64> {
        let mut z = self.bias.clone();
        for (k, b) in self.block_sums.iter().enumerate() {
            let w = self.gain[k] * self.offset[k];
            z.iter_mut().zip(b).for_each(|(z, &b)| *z -= w * b);
        }
        z
    }

    /// `z = P diag(g) (p - o) + beta` in f64, from the frame's projection and [`Self::shared`].
    fn pre_key(&self, frame: &Projected, shared: &[f64]) -> Vec<f64> {
        let mut z = shared.to_vec();
        for (k, a) in &frame.blocks {
            z.iter_mut().zip(a).for_each(|(z, &a)| *z += self.gain[*k] * a);
        }
        z
    }

    /// Add the gradient of `z(frame)` along `dz` to the (gain, offset, bias) gradients.
    fn pre_key_backward(&self, frame: &Projected, dz: &[f64], grad: &mut [f64]) {
        let c = self.gain.len();
        for (k, b) in self.block_sums.iter().enumerate() {
            let db = dot(dz, b);
            grad[k] -= self.offset[k] * db;
            grad[c + k] -= self.gain[k] * db;
        }
        for (k, a) in &frame.blocks {
            grad[*k] += dot(dz, a);
        }
        grad[2 * c..].iter_mut().zip(dz).for_each(|(g, d)| *g += d);
    }
}

/// `v / |v|` and `|v|`; None for a zero vector.
fn unit(v: &[f64]) -> Option<(Vec<f64>, f64)> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (norm > 0.0).then(|| (v.iter().map(|x| x / norm).collect(), norm))
}

/// Gradient through `u = v / |v|`: `(g - u (u . g)) / |v|`.
fn unit_backward(u: &[f64], norm: f64, g: &[f64]) -> Vec<f64> {
    let dot: f64 = u.iter().zip(g).map(|(a, b)| a * b).sum();
    u.iter().zip(g).map(|(a, b)| (b - a * dot) / norm).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// A frame's key and what its backward pass needs.
struct FrameKey<'a> {
    frame: &'a Projected,
    key: Vec<f64>,
    norm: f64,
}

/// Keys of `pooled` frames, on all cores (in order); frames that saw nothing are dropped.
fn frame_keys<'a>(model: &KeyModel, frames: &'a [Projected], shared: &[f64]) -> Vec<FrameKey<'a>> {
    let keys: Vec<Option<FrameKey>> = frames.par_iter().map(|f| model.unit_key(f, shared).map(|(key, norm)| FrameKey { frame: f, key, norm })).collect();
    keys.into_iter().flatten().collect()
}

/// Scene key of eq. 7 from frame keys: the unit mean, and the mean's norm.
fn scene_key(frames: &[FrameKey], dk: usize) -> Option<(Vec<f64>, f64)> {
    let mut mean = vec![0.0; dk];
    let n = frames.len() as f64;
    frames.iter().for_each(|f| mean.iter_mut().zip(&f.key).for_each(|(m, x)| *m += x / n));
    unit(&mean)
}

/// Loss of one fold's queries and its gradient (in [`KeyModel::flat`]'s order); (0, zeros) for a
/// fold with fewer than two rooms with a key, where retrieval has nothing to tell apart.
/// Deterministic: partial gradients are summed in frame order.
pub fn fold_loss(model: &KeyModel, rooms: &[KeyRoom], loss: &KeyLoss) -> (f64, Vec<f64>) {
    let KeyLoss { temperature, ce_weight, positive, negative } = *loss;
    let (dk, params) = (model.base.outputs, model.parameters());
    let shared = model.shared();
    let scene_frames: Vec<Vec<FrameKey>> = rooms.iter().map(|r| frame_keys(model, &r.scene, &shared)).collect();
    let scenes: Vec<Option<(Vec<f64>, f64)>> = scene_frames.iter().map(|f| scene_key(f, dk)).collect();
    let keyed: Vec<usize> = (0..rooms.len()).filter(|&r| scenes[r].is_some()).collect();
    if keyed.len() < 2 {
        return (0.0, vec![0.0; params]);
    }
    let key_of = |r: usize| &scenes[r].as_ref().expect("keyed").0;
    let others = (keyed.len() - 1) as f64;
    let mut scene_grads: Vec<Vec<f64>> = vec![vec![0.0; dk]; rooms.len()];
    let mut pulls: Vec<(&Projected, Vec<f64>)> = Vec::new(); // (frame, dL/dz)
    let mut total = 0.0;
    for (at, &own) in keyed.iter().enumerate() {
        for q in frame_keys(model, &rooms[own].queries, &shared) {
            let sims: Vec<f64> = keyed.iter().map(|&r| dot(&q.key, key_of(r))).collect();
            let top = sims.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let exp: Vec<f64> = sims.iter().map(|s| ((s - top) / temperature).exp()).collect();
            let z: f64 = exp.iter().sum();
            total += ce_weight * (z.ln() - (sims[at] - top) / temperature) + (positive - sims[at]).max(0.0);
            let mut ds: Vec<f64> = exp.iter().map(|e| ce_weight * e / z / temperature).collect();
            ds[at] -= ce_weight / temperature + if sims[at] < positive { 1.0 } else { 0.0 };
            for (j, &s) in sims.iter().enumerate() {
                if j != at && s > negative {
                    total += (s - negative) / others;
                    ds[j] += 1.0 / others;
                }
            }
            // s_j = q . S_j.
            let mut dq = vec![0.0; dk];
            for (j, &r) in keyed.iter().enumerate() {
                dq.iter_mut().zip(key_of(r)).for_each(|(d, k)| *d += ds[j] * k);
                scene_grads[r].iter_mut().zip(&q.key).for_each(|(g, x)| *g += ds[j] * x);
            }
            pulls.push((q.frame, unit_backward(&q.key, q.norm, &dq)));
        }
    }
    let queries = pulls.len();
    for &r in &keyed {
        let (key, norm) = scenes[r].as_ref().expect("keyed");
        let n = scene_frames[r].len() as f64;
        let dmean: Vec<f64> = unit_backward(key, *norm, &scene_grads[r]).iter().map(|d| d / n).collect();
        pulls.extend(scene_frames[r].iter().map(|f| (f.frame, unit_backward(&f.key, f.norm, &dmean))));
    }
    let parts: Vec<Vec<f64>> = pulls
        .par_iter()
        .map(|(frame, dz)| {
            let mut g = vec![0.0; params];
            model.pre_key_backward(frame, dz, &mut g);
            g
        })
        .collect();
    let scale = 1.0 / queries.max(1) as f64;
    let mut grad = vec![0.0; params];
    parts.iter().for_each(|p| grad.iter_mut().zip(p).for_each(|(g, x)| *g += x * scale));
    (total * scale, grad)
}

/// Retrieval as the bank does it, with this model's keys: per query, whether its own
/// room is the nearest and whether that similarity reaches `threshold`. (right, hits, queries).
pub fn retrieval(model: &KeyModel, rooms: &[KeyRoom], threshold: f64) -> (usize, usize, usize) {
    let shared = model.shared();
    let keys: Vec<Option<Vec<f64>>> = rooms.iter().map(|room| scene_key(&frame_keys(model, &room.scene, &shared), model.base.outputs).map(|k| k.0)).collect();
    let (mut right, mut hits, mut queries) = (0, 0, 0);
    for (own, room) in rooms.iter().enumerate() {
        for q in frame_keys(model, &room.queries, &shared) {
            let best = keys.iter().enumerate().filter_map(|(r, k)| k.as_ref().map(|k| (r, dot(&q.key, k)))).max_by(|a, b| a.1.total_cmp(&b.1));
            queries += 1;
            if let Some((r, s)) = best {
                right += (r == own) as usize;
                hits += (r == own && s >= threshold) as usize;
            }
        }
    }
    (right, hits, queries)
}

/// A recorded step's pooled observation, as the mapper pools it for the frame's key.
pub fn pooled_step(layout: &BankLayout, step: &Step) -> Vec<f32> {
    let (c, n) = (layout.channels as usize, step.v.len());
    let mut dense = vec![0.0f32; (c + 1) * n];
    for i in 0..n {
        for &(k, a) in step.x_of(i) {
            dense[k as usize * n + i] = a;
        }
    }
    dense[c * n..].copy_from_slice(&step.v);
    layout.pool_dense_observation(&dense)
}

/// `iterations` full-batch Adam steps on the mean loss over the folds; `after(i, loss,
/// model)` after each (the caller may keep the best model by its own measure). Returns
/// the last loss.
pub fn train_keys(model: &mut KeyModel, folds: &[Vec<KeyRoom>], loss_settings: &KeyLoss, iterations: u32, learning_rate: f32, mut after: impl FnMut(u32, f64, &KeyModel)) -> f64 {
    let mut adam = Adam::new(model.parameters(), learning_rate);
    let mut last = f64::NAN;
    for i in 0..iterations {
        let (mut loss, mut grad) = (0.0, vec![0.0f32; model.parameters()]);
        for fold in folds {
            let (l, g) = fold_loss(model, fold, loss_settings);
            loss += l / folds.len() as f64;
            grad.iter_mut().zip(&g).for_each(|(a, b)| *a += (b / folds.len() as f64) as f32);
        }
        let mut p = model.flat();
        adam.step_flat(&mut p, &grad);
        model.set_flat(&p);
        last = loss;
        after(i + 1, loss, model);
    }
    last
}
