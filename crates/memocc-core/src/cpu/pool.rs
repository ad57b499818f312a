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

use crate::bricks::{BRICK_SIDE, BRICK_VOXELS};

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
    /// x: 1 when the voxel planes are brick-major ([`Self::brick_major`]), 0 for C-order;
    /// unused x 3.
    pub order: [u32; 4],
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
            order: [0; 4],
        }
    }

    /// The same over planes in the brick pool's layout when every brick of the grid has
    /// a slot (`brick_slots`: slot = brick index, so voxel (x, y, z) is at
    /// `brick * 512 + local`), N the pool's voxels; ids past the grid on cut bricks are
    /// skipped by pool and written 0 by upsample.
    pub fn brick_major(mut self) -> ResampleParams {
        let bricks: u32 = [0, 1, 2].map(|a| self.fine[a].div_ceil(BRICK_SIDE)).iter().product();
        self.fine[3] = bricks * BRICK_VOXELS as u32;
        self.order[0] = 1;
        self
    }

    /// Where fine voxel (x, y, z) is in a plane. Mirrors `fine_index` in pool.wgsl.
    #[inline]
    pub fn fine_index(&self, [x, y, z]: [u32; 3]) -> usize {
        let [_, ny, nz, _] = self.fine;
        if self.order[0] == 0 {
            return ((x * ny + y) * nz + z) as usize;
        }
        let (nby, nbz) = (ny.div_ceil(BRICK_SIDE), nz.div_ceil(BRICK_SIDE));
        let brick = ((x / BRICK_SIDE) * nby + y / BRICK_SIDE) * nbz + z / BRICK_SIDE;
        brick as usize * BRICK_VOXELS + crate::brick_slots::local_index([x, y, z])
    }

    /// The fine voxel at a plane index, None for an id past the grid. Mirrors
    /// `fine_coords` in upsample.wgsl.
    #[inline]
    pub fn fine_coords(&self, voxel: usize) -> Option<[u32; 3]> {
        let [nx, ny, nz, _] = self.fine;
        let v = voxel as u32;
        if self.order[0] == 0 {
            return Some([v / (ny * nz), (v / nz) % ny, v % nz]);
        }
        let (nby, nbz) = (ny.div_ceil(BRICK_SIDE), nz.div_ceil(BRICK_SIDE));
        let brick = v / BRICK_VOXELS as u32;
        let l = crate::bricks::local_coords(voxel % BRICK_VOXELS);
        let c = [BRICK_SIDE * (brick / (nby * nbz)) + l[0], BRICK_SIDE * ((brick / nbz) % nby) + l[1], BRICK_SIDE * (brick % nbz) + l[2]];
        (c[0] < nx && c[1] < ny && c[2] < nz).then_some(c)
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
                let voxel = p.fine_index([ix, iy, iz]);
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
