//! CPU twin of shaders/pool.wgsl: masked average pooling of channel-major voxel planes
//! onto a coarse cell grid. The long-term memory bank uses it twice (docs/ARCHITECTURE.md
//! section 5): for a frame's key (the observation x over 4 x 4 x 2 cells, weighted by
//! the visibility v) and for the token `m = F_E(h)` (the memory over cells of 4 voxels
//! per axis, unweighted).
//!
//! Cells partition each axis: voxel i of an axis of n voxels belongs to cell
//! `floor(i * o / n)` of o cells, so cell j covers voxels `ceil(j n / o) ..
//! ceil((j + 1) n / o)`. Where n is a multiple of o this is exactly PyTorch's
//! `avg_pool3d(kernel_size = stride = n / o)`; elsewhere the cells differ by at most one
//! voxel in size and still cover every voxel once (no padding, nothing dropped).

use bytemuck::{Pod, Zeroable};

/// No weight plane: every voxel counts with weight 1 (`NO_WEIGHT` in pool.wgsl).
pub const NO_WEIGHT: u32 = u32::MAX;

/// The uniform of the pool and upsample passes. `#[repr(C)]` and `Pod` so the GPU engine
/// uploads it as bytes; its WGSL twin is `struct ResampleParams`, declared in
/// shaders/pool.wgsl and shaders/upsample.wgsl: change all three together. Every field is
/// a 16-byte row, so std140 and std430 agree.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ResampleParams {
    /// nx, ny, nz, N of the voxel grid.
    pub fine: [u32; 4],
    /// ox, oy, oz, M of the cell grid (cells in C-order, as voxels).
    pub coarse: [u32; 4],
    /// Channels C; weight plane of the pool input (or [`NO_WEIGHT`]); first output float
    /// (pool: where this frame's pooled vector goes in a buffer of many); blend flag
    /// (upsample: 1 mixes the result with an observation, see `cpu::upsample`).
    pub planes: [u32; 4],
    /// Upsample: source scale ox/nx, oy/ny, oz/nz per axis, and w = tau_ret.
    pub scale: [f32; 4],
}

impl ResampleParams {
    /// Parameters for resampling between `fine` voxels and `coarse` cells, C channels.
    pub fn new(fine: [u32; 3], coarse: [u32; 3], channels: u32) -> ResampleParams {
        let count = |d: [u32; 3]| d[0] * d[1] * d[2];
        ResampleParams {
            fine: [fine[0], fine[1], fine[2], count(fine)],
            coarse: [coarse[0], coarse[1], coarse[2], count(coarse)],
            planes: [channels, NO_WEIGHT, 0, 0],
            scale: [
                coarse[0] as f32 / fine[0] as f32,
                coarse[1] as f32 / fine[1] as f32,
                coarse[2] as f32 / fine[2] as f32,
                1.0,
            ],
        }
    }

    pub fn voxels(&self) -> usize {
        self.fine[3] as usize
    }
    pub fn cells(&self) -> usize {
        self.coarse[3] as usize
    }
    pub fn channels(&self) -> usize {
        self.planes[0] as usize
    }
    /// Floats one pooled vector has: C x M.
    pub fn pooled_len(&self) -> usize {
        self.channels() * self.cells()
    }
}

/// First voxel of cell j when n voxels are split into o cells: `ceil(j n / o)`.
/// Mirrors `cell_start` in pool.wgsl.
#[inline]
pub fn cell_start(j: u32, n: u32, o: u32) -> u32 {
    (j * n).div_ceil(o)
}

/// Pool C planes of `src` (channel k of voxel i at `k * N + i`) over the cells:
/// `sum_i w_i src_k,i / sum_i w_i` per cell, with `w` the weight plane (the visibility
/// v) or 1, and 0 for a cell whose weights are all 0. Returns C x M floats, channel
/// k of cell j at `k * M + j`. Voxels are summed in grid order (x, then y, then z
/// innermost), as the shader does, so both round alike.
pub fn pool(p: &ResampleParams, src: &[f32]) -> Vec<f32> {
    let (n, m) = (p.voxels(), p.cells());
    let mut out = vec![0.0f32; p.pooled_len()];
    for (t, slot) in out.iter_mut().enumerate() {
        let (k, cell) = (t / m, t % m);
        *slot = pool_cell(p, src, k, cell, n);
    }
    out
}

/// One output value of [`pool`]. Mirrors `main` in pool.wgsl.
fn pool_cell(p: &ResampleParams, src: &[f32], k: usize, cell: usize, n: usize) -> f32 {
    let [ox, oy, oz, _] = p.coarse;
    let [nx, ny, nz, _] = p.fine;
    let cell = cell as u32;
    let (cx, cy, cz) = (cell / (oy * oz), (cell / oz) % oy, cell % oz);
    let (mut sum, mut weight) = (0.0f32, 0.0f32);
    for ix in cell_start(cx, nx, ox)..cell_start(cx + 1, nx, ox) {
        for iy in cell_start(cy, ny, oy)..cell_start(cy + 1, ny, oy) {
            for iz in cell_start(cz, nz, oz)..cell_start(cz + 1, nz, oz) {
                let voxel = ((ix * ny + iy) * nz + iz) as usize;
                let w = if p.planes[1] == NO_WEIGHT { 1.0 } else { src[p.planes[1] as usize * n + voxel] };
                sum += w * src[k * n + voxel];
                weight += w;
            }
        }
    }
    if weight > 0.0 {
        sum / weight
    } else {
        0.0
    }
}
