//! One sequence of frames through the gates and the fuse step on a dense grid, forward
//! (keeping what the backward pass needs) and backward (reverse mode written out by
//! hand, through time). The forward arithmetic is the CPU twins' (`cpu::gates`,
//! `cpu::fuse`), term for term and in the same order, so in f32 it gives their memory
//! and readout (tests/training.rs); the backward pass is checked against central
//! differences in f64 (train::tests).
//!
//! Per step t, at voxel i (DESIGN.md sections 4 and 8b):
//! `z = [x, v, h', rho']`, `a_g = W1_g z + b1_g`, `s_g = b2_g + conv3(W2_g, relu(a_g))`,
//! `alpha = sigmoid(s_W) v`, `beta = sigmoid(s_R) v`, `h = v (alpha x + (1 - alpha) h')
//! + (1 - v) h'`, `y = (1 - beta) x + beta h'`, `r = v y + (1 - v) h` (write-only: `r = h`),
//! `c = clamp(c' + v, 0, c_max)`, `rho = clamp(c / tau, 0, 1)`. The loss of the step is the
//! mean cross-entropy of the readout over the voxels the step sees that have a target:
//! through the head's softmax, or (no head) of the evidence read as a distribution,
//! `(r_t + eps) / (sum r + C eps)`. A voxel whose label (decoded from the previous
//! step's readout) was wrong counts `1 + relapse_weight` times: the error propagation
//! rate's voxels, which the plain mean prices like any other. The sequence's loss is the
//! sum over its steps.
//! Confidence is not a function of the weights, so no gradient flows through rho.

use rayon::prelude::*;

use super::net::{GateParams, HeadParams, Net};
use super::Real;

/// A voxel with no target (outside the ground truth, or the truth says nothing there).
pub const IGNORE: u16 = u16::MAX;
/// The evidence floor of the loss without a head.
pub const EVIDENCE_EPS: f32 = 1e-3;
/// Voxels per parallel work item; partial gradients are summed in chunk order, so the
/// result does not depend on the threads.
const CHUNK: usize = 1024;

/// Which fusion mode's gates are trained (the modes with learned gates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Variant {
    Smec,
    NoConfidence,
    WriteOnly,
    /// beta = this times v; the read gate is not used.
    FixedBeta(f32),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setup {
    pub variant: Variant,
    pub tau: f32,
    pub c_max: f32,
    /// Extra weight of a voxel the previous step decoded wrongly (0: the plain mean).
    pub relapse_weight: f32,
}

/// One frame's observation on the dense grid: v per voxel, and x where it is not zero
/// (most of it is: a voxel the frame does not see has none, a seen one a few classes),
/// voxel by voxel with channels ascending.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub v: Vec<f32>,
    /// Voxel i's entries are `x[x_start[i]..x_start[i + 1]]`.
    pub x_start: Vec<u32>,
    pub x: Vec<(u16, f32)>,
}

impl Step {
    /// From a lift's dense planes (`Intermediates::dense_obs` in grid order: x, C
    /// planes of N, then v).
    pub fn from_planes(obs: &[f32], channels: usize, voxels: usize) -> Step {
        let (mut x_start, mut x) = (Vec::with_capacity(voxels + 1), Vec::new());
        for i in 0..voxels {
            x_start.push(x.len() as u32);
            x.extend((0..channels).filter(|&k| obs[k * voxels + i] != 0.0).map(|k| (k as u16, obs[k * voxels + i])));
        }
        x_start.push(x.len() as u32);
        Step { v: obs[channels * voxels..(channels + 1) * voxels].to_vec(), x_start, x }
    }

    /// Voxel i's non-zero x, channels ascending.
    pub fn x_of(&self, i: usize) -> &[(u16, f32)] {
        &self.x[self.x_start[i] as usize..self.x_start[i + 1] as usize]
    }

    /// Voxel i's x in full (C values) into `out`.
    fn dense_x<R: Real>(&self, i: usize, out: &mut [R]) {
        out.fill(R::ZERO);
        for &(k, a) in self.x_of(i) {
            out[k as usize] = R::of(a);
        }
    }
}

/// Frames of one room, the memory before the first, and the targets.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Grid dims (x, y, z), grid order as `GridSpec::voxel_index`.
    pub dims: [usize; 3],
    pub channels: usize,
    pub steps: Vec<Step>,
    /// Per voxel: 0 free, k a class (1..=K), or [`IGNORE`].
    pub target: Vec<u16>,
    /// Memory (voxel-major, C per voxel) and confidence before the first step.
    pub h0: Vec<f32>,
    pub c0: Vec<f32>,
}

impl Sequence {
    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }
}

/// What the forward pass keeps of one step.
struct StepTape<R> {
    /// h before the step, voxel-major.
    h_prev: Vec<R>,
    rho: Vec<R>,
    /// Pre-activations of the hidden units, `i * 2H + g * H + u`.
    pre: Vec<R>,
    /// sigmoid(s_g) at the seen voxels, `i * 2 + g` (0 elsewhere).
    sig: Vec<R>,
    /// Confidence after the step.
    confidence: Vec<R>,
    /// Voxels in this step's loss.
    counted: usize,
    /// Voxels the previous step decoded wrongly (they weigh `1 + relapse_weight`).
    relapsed: Vec<bool>,
}

/// A forward pass: the loss and what backward needs.
pub struct Unrolled<R> {
    tape: Vec<StepTape<R>>,
    /// Memory after the last step, voxel-major.
    pub memory: Vec<R>,
    /// The loss of each step (mean over its counted voxels).
    pub step_losses: Vec<f64>,
}

impl<R: Real> Unrolled<R> {
    pub fn loss(&self) -> f64 {
        self.step_losses.iter().sum()
    }

    /// Memory after step t, voxel-major.
    pub fn memory_after(&self, t: usize) -> &[R] {
        self.tape.get(t + 1).map_or(&self.memory, |s| &s.h_prev)
    }

    pub fn confidence_after(&self, t: usize) -> &[R] {
        &self.tape[t].confidence
    }
}

/// The 27 neighbours of a voxel, tap order `(kd * 3 + kh) * 3 + kw` (kernel axes = grid
/// x, y, z), None past the grid's border (zero padding).
fn taps(dims: [usize; 3], i: usize) -> [Option<usize>; 27] {
    let (x, y, z) = (i / (dims[1] * dims[2]), (i / dims[2]) % dims[1], i % dims[2]);
    std::array::from_fn(|t| {
        let q = [x + t / 9, y + (t / 3) % 3, z + t % 3];
        (q.iter().zip(dims).all(|(&c, d)| c >= 1 && c <= d)).then(|| ((q[0] - 1) * dims[1] + (q[1] - 1)) * dims[2] + (q[2] - 1))
    })
}

/// The non-zero inputs of z at voxel i, ascending (the twin's `gate_inputs`: a zero adds
/// nothing, and the twin skips it).
fn inputs<R: Real>(c: usize, x: &[(u16, f32)], v: R, h_prev: &[R], rho: R, z: &mut Vec<(usize, R)>) {
    z.clear();
    if v != R::ZERO {
        z.extend(x.iter().map(|&(k, a)| (k as usize, R::of(a))));
    }
    z.push((c, v));
    z.extend(h_prev.iter().enumerate().filter(|(_, &a)| a != R::ZERO).map(|(k, &a)| (c + 1 + k, a)));
    z.push((2 * c + 1, rho));
}

/// `b2 + sum_u sum_tap W2[u][tap] relu(a_u at tap)`, the twin's `conv_at`.
fn conv_at<R: Real>(gate: &GateParams<R>, g: usize, hidden: usize, taps: &[Option<usize>; 27], pre: &[R]) -> R {
    let mut acc = gate.b2;
    for u in 0..hidden {
        for (tap, j) in taps.iter().enumerate() {
            if let Some(j) = *j {
                acc += gate.w2[u * 27 + tap] * pre[j * 2 * hidden + g * hidden + u].relu();
            }
        }
    }
    acc
}

/// The fuse step at one seen voxel and channel: (h, y, r).
#[inline]
fn fuse<R: Real>(write_only: bool, v: R, alpha: R, beta: R, x: R, h_prev: R) -> (R, R, R) {
    let h = v * (alpha * x + (R::ONE - alpha) * h_prev) + (R::ONE - v) * h_prev;
    let y = (R::ONE - beta) * x + beta * h_prev;
    (h, y, if write_only { h } else { v * y + (R::ONE - v) * h })
}

/// The loss at one voxel with target `t` and its gradient with respect to r (written
/// into `grad_r` when given, scaled by `scale`); with a head, its parameter gradients
/// are added to `head_grad`.
fn voxel_loss<R: Real>(head: Option<&HeadParams<R>>, r: &[R], t: usize, scale: R, grad_r: Option<&mut [R]>, head_grad: Option<&mut HeadParams<R>>) -> R {
    let c = r.len();
    match head {
        None => {
            let eps = R::of(EVIDENCE_EPS);
            let mut sum = R::ZERO;
            for &a in r {
                sum += a;
            }
            let total = sum + R::of(c as f32) * eps;
            if let Some(g) = grad_r {
                for (k, gk) in g.iter_mut().enumerate() {
                    *gk = scale * (R::ONE / total - if k == t { R::ONE / (r[t] + eps) } else { R::ZERO });
                }
            }
            -((r[t] + eps) / total).ln()
        }
        Some(head) => {
            let outputs = head.b.len();
            let logits: Vec<R> = (0..outputs)
                .map(|o| {
                    let mut l = head.b[o];
                    for (k, &a) in r.iter().enumerate() {
                        l += head.w[o * c + k] * a;
                    }
                    l
                })
                .collect();
            let mut top = logits[0];
            for &l in &logits {
                if l > top {
                    top = l;
                }
            }
            let mut z = R::ZERO;
            for &l in &logits {
                z += (l - top).exp();
            }
            let lse = top + z.ln();
            if let (Some(g), Some(hg)) = (grad_r, head_grad) {
                g.iter_mut().for_each(|gk| *gk = R::ZERO);
                for (o, &l) in logits.iter().enumerate() {
                    let d = scale * ((l - lse).exp() - if o == t { R::ONE } else { R::ZERO });
                    hg.b[o] += d;
                    for k in 0..c {
                        hg.w[o * c + k] += d * r[k];
                        g[k] += d * head.w[o * c + k];
                    }
                }
            }
            lse - logits[t]
        }
    }
}

/// The label a readout decodes to, as `cpu::decode` gives it for the modes with gates:
/// the head's argmax over 0..=K, or without a head occupied when the class evidence
/// (channels 1..C) exceeds the free evidence, labelled with the strongest class among
/// 1..=K (K + 1 when none has evidence).
fn decoded<R: Real>(head: Option<&HeadParams<R>>, r: &[R], classes: usize) -> usize {
    if let Some(head) = head {
        let c = r.len();
        let mut best = (0usize, R::ZERO);
        for class in 0..=classes {
            let mut logit = head.b[class];
            for (k, &a) in r.iter().enumerate() {
                if a != R::ZERO {
                    logit += head.w[class * c + k] * a;
                }
            }
            if class == 0 || logit > best.1 {
                best = (class, logit);
            }
        }
        return best.0;
    }
    let mut occupied = R::ZERO;
    for &a in &r[1..] {
        occupied += a;
    }
    if !(occupied > r[0]) {
        return 0;
    }
    let mut best = (classes + 1, R::ZERO);
    for (k, &a) in r.iter().enumerate().take(classes + 1).skip(1) {
        if a > best.1 {
            best = (k, a);
        }
    }
    best.0
}

/// K of a net: the head's outputs less free, or the evidence channels less free and unknown.
fn classes_of<R: Real>(net: &Net<R>) -> usize {
    net.head.as_ref().map_or(net.channels.saturating_sub(2), |h| h.b.len() - 1)
}

/// Whether voxel i counts in a step's loss, and its target.
fn target_of(seq: &Sequence, outputs: usize, i: usize) -> Option<usize> {
    let t = seq.target[i];
    (t != IGNORE && (t as usize) < outputs).then_some(t as usize)
}

/// The forward pass over every step of `seq`.
pub fn forward<R: Real>(net: &Net<R>, setup: &Setup, seq: &Sequence) -> Unrolled<R> {
    let (n, c, hidden) = (seq.voxels(), seq.channels, net.hidden);
    let inputs_per_unit = 2 * c + 2;
    let outputs = net.head.as_ref().map_or(c, |h| h.b.len());
    let write_only = setup.variant == Variant::WriteOnly;
    let mut h: Vec<R> = seq.h0.iter().map(|&a| R::of(a)).collect();
    let mut conf: Vec<R> = seq.c0.iter().map(|&a| R::of(a)).collect();
    let (mut tape, mut step_losses) = (Vec::new(), Vec::new());
    let classes = classes_of(net);
    let mut relapsed = vec![false; n];
    for step in &seq.steps {
        let rho: Vec<R> = conf
            .iter()
            .map(|&cv| if setup.variant == Variant::NoConfidence { R::ZERO } else { (cv / R::of(setup.tau)).clamp_to(R::ZERO, R::ONE) })
            .collect();
        // The 1x1x1 layer of both gates at every voxel.
        let mut pre = vec![R::ZERO; n * 2 * hidden];
        pre.par_chunks_mut(2 * hidden).enumerate().for_each_init(Vec::new, |z, (i, out)| {
            inputs(c, step.x_of(i), R::of(step.v[i]), &h[i * c..(i + 1) * c], rho[i], z);
            for (g, gate) in net.gates.iter().enumerate() {
                for u in 0..hidden {
                    let mut acc = gate.b1[u];
                    for &(j, zj) in z.iter() {
                        acc += gate.w1[u * inputs_per_unit + j] * zj;
                    }
                    out[g * hidden + u] = acc;
                }
            }
        });
        // The 3x3x3 layer, the gates and the fuse step at the seen voxels.
        let mut sig = vec![R::ZERO; 2 * n];
        let mut h_next = h.clone();
        let mut readout = h.clone();
        sig.par_chunks_mut(2).zip(h_next.par_chunks_mut(c)).zip(readout.par_chunks_mut(c)).enumerate().for_each_init(|| vec![R::ZERO; c], |x, (i, ((s, h_out), r_out))| {
            let v = R::of(step.v[i]);
            if v == R::ZERO {
                return;
            }
            let taps = taps(seq.dims, i);
            s[0] = conv_at(&net.gates[0], 0, hidden, &taps, &pre).sigmoid();
            let (alpha, beta) = match setup.variant {
                Variant::FixedBeta(b) => (s[0] * v, R::of(b) * v),
                _ => {
                    s[1] = conv_at(&net.gates[1], 1, hidden, &taps, &pre).sigmoid();
                    (s[0] * v, s[1] * v)
                }
            };
            step.dense_x(i, x);
            for k in 0..c {
                let (hk, _, rk) = fuse(write_only, v, alpha, beta, x[k], h[i * c + k]);
                h_out[k] = hk;
                r_out[k] = rk;
            }
        });
        let counted: Vec<usize> = (0..n).filter(|&i| step.v[i] != 0.0 && target_of(seq, outputs, i).is_some()).collect();
        let weight = |i: usize| if relapsed[i] { R::ONE + R::of(setup.relapse_weight) } else { R::ONE };
        // Summed per chunk, then in chunk order: the same loss whatever the threads do.
        let partial: Vec<f64> = counted
            .par_chunks(CHUNK)
            .map(|chunk| chunk.iter().map(|&i| (weight(i) * voxel_loss(net.head.as_ref(), &readout[i * c..(i + 1) * c], target_of(seq, outputs, i).unwrap_or(0), R::ONE, None, None)).f64()).sum())
            .collect();
        let loss: f64 = partial.iter().sum();
        step_losses.push(if counted.is_empty() { 0.0 } else { loss / counted.len() as f64 });
        for (i, cv) in conf.iter_mut().enumerate() {
            if step.v[i] != 0.0 {
                *cv = (*cv + R::of(step.v[i])).clamp_to(R::ZERO, R::of(setup.c_max));
            }
        }
        let mut wrong = vec![false; n];
        if setup.relapse_weight != 0.0 {
            for &i in &counted {
                wrong[i] = Some(decoded(net.head.as_ref(), &readout[i * c..(i + 1) * c], classes)) != target_of(seq, outputs, i);
            }
        }
        let relapsed_here = std::mem::replace(&mut relapsed, wrong);
        tape.push(StepTape { h_prev: std::mem::replace(&mut h, h_next), rho, pre, sig, confidence: conf.clone(), counted: counted.len(), relapsed: relapsed_here });
    }
    Unrolled { tape, memory: h, step_losses }
}

/// The gradient of `unrolled.loss()` with respect to every parameter of `net`.
pub fn backward<R: Real>(net: &Net<R>, setup: &Setup, seq: &Sequence, unrolled: &Unrolled<R>) -> Net<R> {
    let (n, c, hidden) = (seq.voxels(), seq.channels, net.hidden);
    let inputs_per_unit = 2 * c + 2;
    let outputs = net.head.as_ref().map_or(c, |h| h.b.len());
    let write_only = setup.variant == Variant::WriteOnly;
    let fixed_beta = matches!(setup.variant, Variant::FixedBeta(_));
    let mut grad = net.zeros_like();
    // dL/dh after the current step, voxel-major (nothing reads the last memory).
    let mut grad_h = vec![R::ZERO; n * c];
    for (t, step) in seq.steps.iter().enumerate().rev() {
        let tape = &unrolled.tape[t];
        let h_prev = &tape.h_prev;
        let scale = if tape.counted == 0 { R::ZERO } else { R::ONE / R::of(tape.counted as f32) };
        // Through the fuse step and the loss, per voxel: dL/dh' and dL/ds_g.
        let mut grad_s = vec![R::ZERO; 2 * n];
        let mut grad_prev = grad_h.clone();
        // Each chunk of voxels returns its share of the gradient (`Net::zeros_like`); the
        // shares are added in chunk order.
        let head_parts: Vec<Net<R>> = grad_prev
            .par_chunks_mut(c * CHUNK)
            .zip(grad_s.par_chunks_mut(2 * CHUNK))
            .enumerate()
            .map(|(chunk, (gp, gs))| {
                let mut part = net.zeros_like();
                let mut r = vec![R::ZERO; c];
                let mut grad_r = vec![R::ZERO; c];
                let mut x = vec![R::ZERO; c];
                for (local, (gp, gs)) in gp.chunks_mut(c).zip(gs.chunks_mut(2)).enumerate() {
                    let i = chunk * CHUNK + local;
                    let v = R::of(step.v[i]);
                    if v == R::ZERO {
                        continue; // h = h' and r = h: dL/dh' = dL/dh, already there
                    }
                    let sig = [tape.sig[2 * i], tape.sig[2 * i + 1]];
                    let alpha = sig[0] * v;
                    let beta = if let Variant::FixedBeta(b) = setup.variant { R::of(b) * v } else { sig[1] * v };
                    step.dense_x(i, &mut x);
                    for (k, rk) in r.iter_mut().enumerate() {
                        *rk = fuse(write_only, v, alpha, beta, x[k], h_prev[i * c + k]).2;
                    }
                    match target_of(seq, outputs, i) {
                        Some(target) => {
                            let weight = if tape.relapsed[i] { R::ONE + R::of(setup.relapse_weight) } else { R::ONE };
                            voxel_loss(net.head.as_ref(), &r, target, scale * weight, Some(&mut grad_r), part.head.as_mut());
                        }
                        None => grad_r.iter_mut().for_each(|g| *g = R::ZERO),
                    }
                    let (mut g_alpha, mut g_beta) = (R::ZERO, R::ZERO);
                    for k in 0..c {
                        let gh = gp[k];
                        let (g_y, g_h) = if write_only { (R::ZERO, gh + grad_r[k]) } else { (v * grad_r[k], gh + (R::ONE - v) * grad_r[k]) };
                        let hp = h_prev[i * c + k];
                        g_alpha += g_h * v * (x[k] - hp);
                        g_beta += g_y * (hp - x[k]);
                        gp[k] = g_h * (v * (R::ONE - alpha) + (R::ONE - v)) + g_y * beta;
                    }
                    gs[0] = g_alpha * v * sig[0] * (R::ONE - sig[0]);
                    if !fixed_beta {
                        gs[1] = g_beta * v * sig[1] * (R::ONE - sig[1]);
                    }
                }
                part
            })
            .collect();
        // Through both layers of the gates: the 3x3x3 layer's transpose gathers dL/ds
        // of the 27 voxels that read voxel j.
        let gate_parts: Vec<Net<R>> = grad_prev
            .par_chunks_mut(c * CHUNK)
            .enumerate()
            .map(|(chunk, gp)| {
                let mut grads = net.zeros_like();
                let part = &mut grads.gates;
                let mut z = Vec::new();
                for (local, gp) in gp.chunks_mut(c).enumerate() {
                    let j = chunk * CHUNK + local;
                    let taps = taps(seq.dims, j);
                    for (g, gate) in net.gates.iter().enumerate() {
                        let gs_j = grad_s[2 * j + g];
                        if gs_j != R::ZERO {
                            part[g].b2 += gs_j;
                            for u in 0..hidden {
                                for (tap, nb) in taps.iter().enumerate() {
                                    if let Some(nb) = *nb {
                                        part[g].w2[u * 27 + tap] += gs_j * tape.pre[nb * 2 * hidden + g * hidden + u].relu();
                                    }
                                }
                            }
                        }
                        // Voxel i reads j at tap t when j is i's neighbour t, i.e. i is j's
                        // neighbour 26 - t.
                        z.clear();
                        for u in 0..hidden {
                            let a = tape.pre[j * 2 * hidden + g * hidden + u];
                            if !(a > R::ZERO) {
                                continue;
                            }
                            let mut g_a = R::ZERO;
                            for (tap, i) in taps.iter().enumerate() {
                                if let Some(i) = *i {
                                    g_a += grad_s[2 * i + g] * gate.w2[u * 27 + (26 - tap)];
                                }
                            }
                            if g_a == R::ZERO {
                                continue;
                            }
                            if z.is_empty() {
                                inputs(c, step.x_of(j), R::of(step.v[j]), &h_prev[j * c..(j + 1) * c], tape.rho[j], &mut z);
                            }
                            part[g].b1[u] += g_a;
                            for &(input, zj) in &z {
                                part[g].w1[u * inputs_per_unit + input] += g_a * zj;
                            }
                            let w1 = &gate.w1[u * inputs_per_unit + c + 1..u * inputs_per_unit + 2 * c + 1];
                            for (gk, &w) in gp.iter_mut().zip(w1) {
                                *gk += g_a * w;
                            }
                        }
                    }
                }
                grads
            })
            .collect();
        for part in head_parts.iter().chain(&gate_parts) {
            grad.add(part);
        }
        grad_h = grad_prev;
    }
    grad
}

/// Labels of the memory after a sequence, as `cpu::decode` gives them for the modes with
/// gates: 255 where the confidence is 0; with a head the argmax of its logits over
/// 0..=K; else occupied when the class evidence (channels 1..C) exceeds the free
/// evidence, labelled with the strongest class (K + 1 when none has evidence).
pub fn decode_labels(net: &Net<f32>, memory: &[f32], confidence: &[f32], classes: usize) -> Vec<u8> {
    let c = net.channels;
    confidence
        .iter()
        .enumerate()
        .map(|(i, &conf)| if conf > 0.0 { decoded(net.head.as_ref(), &memory[i * c..(i + 1) * c], classes) as u8 } else { crate::params::UNOBSERVED as u8 })
        .collect()
}
