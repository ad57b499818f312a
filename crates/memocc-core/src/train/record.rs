//! Training data from frames: the CPU mapper's lift output of each frame (what the
//! gates see), which no trainable parameter changes, so it is computed once per room.

use super::Step;
use crate::bank::BankLayout;
use crate::{CpuMapper, Frame, MapperConfig, Result};

/// Map `frames` with the CPU twins and keep each fused frame's observation (x, v) in grid
/// order; a frame the mapper refuses is None (with its reason), as a run skips it.
pub fn record_steps(config: &MapperConfig, frames: &[Frame]) -> Result<Vec<std::result::Result<Step, String>>> {
    let mut mapper = CpuMapper::new(config.clone())?;
    let (c, n) = (config.channels() as usize, config.grid.voxel_count());
    Ok(frames
        .iter()
        .map(|f| match mapper.integrate(f) {
            Ok(()) => Ok(Step::from_planes(&mapper.intermediates().in_grid_order().dense_obs(c), c, n)),
            Err(e) => Err(e.to_string()),
        })
        .collect())
}

/// The memory a re-entry starts from when the bank warm-starts it (TGI), voxel-major C
/// per voxel as [`super::Sequence::h0`]: `(1 - tau_ret) x_0 + tau_ret F_D(F_E(h))` with
/// `x_0` the re-entry's first observation and `h` the first visit's memory. For `h` the
/// visit's mean evidence (`sum v x / sum v` per voxel): what a memory of those frames
/// converges to, and fixed, so that the re-entry's token does not move with the gates
/// being trained.
pub fn warm_start(layout: &BankLayout, first_visit: &[Step], x0: &Step, tau_ret: f32) -> Vec<f32> {
    let (c, n) = (layout.channels as usize, x0.v.len());
    let (mut memory, mut weight) = (vec![0.0f32; c * n], vec![0.0f32; n]);
    for step in first_visit {
        for i in 0..n {
            weight[i] += step.v[i];
            for &(k, a) in step.x_of(i) {
                memory[k as usize * n + i] += step.v[i] * a;
            }
        }
    }
    for plane in memory.chunks_exact_mut(n) {
        plane.iter_mut().zip(&weight).for_each(|(m, &w)| *m = if w > 0.0 { *m / w } else { 0.0 });
    }
    let mut obs = vec![0.0f32; c * n];
    for i in 0..n {
        for &(k, a) in x0.x_of(i) {
            obs[k as usize * n + i] = a;
        }
    }
    let h = layout.warm_start_dense(&memory, &obs, tau_ret);
    (0..n * c).map(|t| h[(t % c) * n + t / c]).collect()
}
