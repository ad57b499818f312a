//! Training data from frames: the CPU mapper's lift output of each frame (what the
//! gates see), which no trainable parameter changes, so it is computed once per room.

use super::Step;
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
