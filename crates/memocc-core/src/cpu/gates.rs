//! CPU twin of shaders/gates.wgsl: the write gate G_W and read gate G_R, each
//! `Conv3d(2C+2 -> H, 1x1x1) -> ReLU -> Conv3d(H -> 1, 3x3x3, zero padding)` over
//! `z = [x (C), v, h_prev (C), rho]`. Two steps, as on the GPU: `hidden` (the 1x1x1
//! layer, per voxel) and `conv` (the 3x3x3 layer, which needs every neighbour's hidden).

use rayon::prelude::*;

use super::fuse::support_channels;
use super::{sigmoid, BrickWrites};
use crate::brick_slots::{Halo, SlotTable};
use crate::params::{mode, PassParams};
use crate::weights::{GateWeights, MAX_HIDDEN};
use crate::Weights;

/// The inputs of `z` that may be non-zero at a voxel, as (j, z_j), ascending in j:
/// x on this frame's support of x (x is zero elsewhere, and wherever the frame does not
/// see the voxel), v, h on the voxel's memory support, rho.
fn gate_inputs(p: &PassParams, obs: &[f32], xsupport: &[u32], memory: &[f32], support: &[u32], confidence: &[f32], voxel: usize, z: &mut Vec<(usize, f32)>) {
    let (n, c) = (p.voxel_count(), p.channels());
    z.clear();
    let v = obs[c * n + voxel];
    if v != 0.0 {
        z.extend(support_channels(xsupport, n, voxel).map(|k| (k, obs[k * n + voxel])));
    }
    z.push((c, v));
    z.extend(support_channels(support, n, voxel).map(|k| (c + 1 + k, memory[k * n + voxel])));
    let rho = if p.mode() == mode::NO_CONFIDENCE { 0.0 } else { (confidence[voxel] / p.memory[0]).clamp(0.0, 1.0) };
    z.push((2 * c + 1, rho));
}

/// Where hidden unit `unit` of gate `g` (0 write, 1 read) of `voxel` lives in the
/// hidden buffer: in vec4 groups of units, group q of gate g at (g * groups + q) * N +
/// voxel, as gates.wgsl reads them (`Weights::padded_hidden` units per gate).
pub fn hidden_at(n: usize, groups: usize, g: usize, unit: usize, voxel: usize) -> usize {
    ((g * groups + unit / 4) * n + voxel) * 4 + unit % 4
}

/// The 1x1x1 layer and ReLU of both gates into `hidden`, 2 x `padded_hidden` x N
/// (`hidden_at`; units past H zero), at every voxel of the dilated bricks (the 3x3x3
/// layer of a seen voxel reads its neighbours' units; testing each voxel for a seen one
/// among its 27 cost more than the units, on lavapipe and here). Bricks run in parallel
/// (rayon).
#[allow(clippy::too_many_arguments)]
pub fn hidden(p: &PassParams, slots: &SlotTable, dilated: &[u32], weights: &Weights, obs: &[f32], xsupport: &[u32], memory: &[f32], support: &[u32], confidence: &[f32], hidden: &mut [f32]) {
    let (n, c, h) = (p.voxel_count(), p.channels(), p.hidden());
    let (inputs, groups) = (2 * c + 2, h.div_ceil(4));
    let out = BrickWrites::new(hidden);
    dilated.par_iter().for_each(|&brick| {
        let mut z = Vec::with_capacity(inputs);
        for (voxel, _) in slots.brick_voxels(brick) {
            gate_inputs(p, obs, xsupport, memory, support, confidence, voxel, &mut z);
            let mut units = [0.0f32; 2 * MAX_HIDDEN];
            for (g, gate) in [&weights.write_gate, &weights.read_gate].into_iter().enumerate() {
                for unit in 0..h {
                    let mut acc = gate.b1[unit];
                    for &(j, zj) in &z {
                        // Exact: a zero input adds nothing, and most of z is zero.
                        if zj != 0.0 {
                            acc += gate.w1[unit * inputs + j] * zj;
                        }
                    }
                    units[g * MAX_HIDDEN + unit] = acc.max(0.0);
                }
            }
            for g in 0..2 {
                for unit in 0..4 * groups {
                    out.set(hidden_at(n, groups, g, unit, voxel), units[g * MAX_HIDDEN + unit]);
                }
            }
        }
    });
}

/// The 3x3x3 layer of one gate at one voxel over its `taps`: PyTorch cross-correlation
/// with zero padding.
fn conv_at(p: &PassParams, taps: &[Option<usize>; 27], gate: &GateWeights, hidden: &[f32], g: usize) -> f32 {
    let (n, h) = (p.voxel_count(), p.hidden());
    let groups = h.div_ceil(4);
    let mut acc = gate.b2;
    for unit in 0..h {
        for (tap, v) in taps.iter().enumerate() {
            if let Some(v) = *v {
                acc += gate.w2[unit * 27 + tap] * hidden[hidden_at(n, groups, g, unit, v)];
            }
        }
    }
    acc
}

/// The ids of the 3x3x3 neighbourhood of the voxel at `at`, tap order
/// `(kd * 3 + kh) * 3 + kw` (kernel axes = grid x, y, z); None past the grid's border
/// or where a brick has no slot (zero padding).
fn taps(halo: &Halo, [ix, iy, iz]: [u32; 3]) -> [Option<usize>; 27] {
    std::array::from_fn(|t| {
        let t = t as u32;
        halo.voxel([(ix + t / 9).wrapping_sub(1), (iy + (t / 3) % 3).wrapping_sub(1), (iz + t % 3).wrapping_sub(1)])
    })
}

/// `alpha = sigmoid(G_W) * v` and `beta = sigmoid(G_R) * v` (beta = fixed_beta * v in
/// `smec-fixed-beta`) into `gates`, 2 x N, alpha first, at the seen voxels of the active
/// bricks (fuse reads no others). Bricks run in parallel (rayon).
pub fn conv(p: &PassParams, slots: &SlotTable, active: &[u32], weights: &Weights, obs: &[f32], hidden: &[f32], gates: &mut [f32]) {
    let (n, c) = (p.voxel_count(), p.channels());
    let out = BrickWrites::new(gates);
    active.par_iter().for_each(|&brick| {
        let halo = slots.halo(brick);
        for (voxel, at) in slots.brick_voxels(brick) {
            let v = obs[c * n + voxel];
            if v == 0.0 {
                continue;
            }
            let taps = taps(&halo, at);
            let alpha = sigmoid(conv_at(p, &taps, &weights.write_gate, hidden, 0)) * v;
            let beta = if p.mode() == mode::FIXED_BETA { p.depth[3] * v } else { sigmoid(conv_at(p, &taps, &weights.read_gate, hidden, 1)) * v };
            out.set(voxel, alpha);
            out.set(n + voxel, beta);
        }
    });
}
