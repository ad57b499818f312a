//! CPU twin of shaders/active_bricks.wgsl: the bricks of the semantic grid that a frame
//! can see, so that lift, gates, fuse and decode run over those voxels only.
//!
//! The semantic grid is tiled by bricks of 8^3 voxels (brick `b` holds voxels
//! `8 b + l`, `l` in 0..8 per axis, ordered `(lx * 8 + ly) * 8 + lz` as DESIGN.md section
//! 3 orders them; bricks on the far faces are cut by the grid). A frame's **active**
//! bricks are those whose box (grown by half a voxel, for rounding) can hold a voxel the
//! frame sees: some corner nearer than `depth_max + mu + voxel` and some in front of the
//! camera (depth points nearer than `depth_min` still count as hits), not wholly beyond
//! one side plane of the frustum (a box the camera plane cuts has no bounded
//! projection, but the four planes through the camera centre still bound the image),
//! and, when the whole box lies in front of the camera, its projected corners overlapping the image
//! (one pixel of margin), and not wholly behind the surface: the nearest corner at most
//! `mu + voxel` behind the farthest valid depth of the 16 x 16-pixel tiles the box
//! covers ([`depth_tiles`]; a box over invalid depth only is not seen; the ray lift,
//! which has no depth, skips this test). A voxel is seen through a depth point inside
//! it, or through its centre's pixel at most `mu` behind the depth; either lies in this
//! box, so the list is a superset of what the frame sees and the GPU and the twin may
//! differ on a brick at the margin without a voxel coming out differently.
//! The **dilated** bricks are the active ones and their 26 neighbours: the gates' 3x3x3
//! layer of a seen voxel reads the hidden units of voxels next to it, across brick borders.
//!
//! The dilated bricks that have no slot in the brick pool take one, in brick order
//! ([`crate::brick_slots::SlotTable::allocate`], the `allocate` entry point), before any
//! pass writes to their voxels.
//!
//! In the modes that change voxels the frame does not see (`fuse::skips_unseen` false),
//! and on the first frame after the state was replaced, every brick is active
//! (`PassParams::every_brick`): then the passes are the dense ones.
//!
//! Per-frame buffers are not cleared: every pass writes only the voxels it is defined on
//! (lift the seen voxels, with every channel; gates.hidden the voxels of the dilated bricks;
//! gates.conv and fuse the seen ones) and reads only what this frame wrote. What must be
//! zero again, the splat counters and v, is zeroed by [`reset`] over the previous
//! frame's active bricks, the only ones where it can be non-zero.

use crate::bricks::BRICK_SIDE;
use crate::brick_slots::SlotTable;
use crate::params::PassParams;
use crate::{GridSpec, Pose};

/// Voxels of a brick column one invocation of gates.conv and of decode.settle takes
/// (`COLUMN_VOXELS` in shaders/prelude.wgsl): the neighbours of consecutive voxels along
/// z overlap, so conv reads each neighbour's units and each weight once for all of them;
/// settle decodes the few that need it in a loop.
pub const COLUMN_VOXELS: u32 = 4;

/// Voxels of a brick column one invocation of gates.hidden takes (`HIDDEN_VOXELS` in
/// shaders/prelude.wgsl): it computes the units of those of them that need it in a loop,
/// so a column whose units all hold costs one pass of that loop's code instead of one
/// per voxel (lavapipe runs straight-line code for every lane, taken or not).
pub const HIDDEN_VOXELS: u32 = 16;

/// Words of the GPU's lists buffer (`LISTS_*` in prelude.wgsl): the indirect dispatch
/// arguments of the active and the dilated list (x, y, z, pad), their counts, the slot
/// counts, then the lists, the active one from [`lists::HEADER`], the dilated one a
/// grid's bricks later, then the brick pool's slot table (`brick_slots`).
pub mod lists {
    pub const ACTIVE_ARGS: u32 = 0;
    pub const DILATED_ARGS: u32 = 4;
    pub const ACTIVE_COUNT: u32 = 8;
    pub const DILATED_COUNT: u32 = 9;
    /// Slots handed out (`SlotTable::count`) and allocations refused (`SlotTable::refused`).
    pub const SLOT_COUNT: u32 = 10;
    pub const REFUSED: u32 = 11;
    /// The previous frame's active count, kept by the GPU's `mark` before it zeroes the
    /// counts, for `decode.settle` and `reset`, which run after it over that list.
    pub const PREVIOUS_ACTIVE_COUNT: u32 = 12;
    /// The active list's dispatch arguments (x, y, z) for [`super::COLUMN_VOXELS`] voxels an
    /// invocation (gates.conv; decode.settle reads the previous frame's), written with
    /// the others.
    pub const ACTIVE_COLUMN_ARGS: u32 = 13;
    pub const HEADER: u32 = 16;

    /// Where the slot table starts (`SlotTable::words`: a slot per brick of the grid,
    /// then a brick per slot), after both lists.
    pub fn slot_table(bricks: usize) -> usize {
        HEADER as usize + 2 * bricks
    }

    /// Words of the buffer for a grid of `bricks` bricks and a pool of `slots`.
    pub fn words(bricks: usize, slots: usize) -> usize {
        slot_table(bricks) + bricks + slots
    }
}

/// Bricks per axis of the semantic grid.
pub fn brick_dims(grid: &GridSpec) -> [u32; 3] {
    grid.dims.map(|d| d.div_ceil(BRICK_SIDE))
}

pub fn brick_count(grid: &GridSpec) -> usize {
    brick_dims(grid).iter().map(|&d| d as usize).product()
}

/// A brick as a list entry: its coordinates packed 10 bits each (`unpack_brick` in
/// active_bricks.wgsl), so a per-voxel pass finds its voxel without a division. Grids are
/// at most 8192 voxels per axis (`MapperConfig::validate`).
pub fn pack_brick(b: [u32; 3]) -> u32 {
    (b[0] << 20) | (b[1] << 10) | b[2]
}

pub fn unpack_brick(entry: u32) -> [u32; 3] {
    [entry >> 20, (entry >> 10) & 0x3FF, entry & 0x3FF]
}

/// The largest grid edge, in voxels, that a packed brick entry can address.
pub const MAX_GRID_EDGE: u32 = 1024 * BRICK_SIDE;

/// The bricks of one frame, as packed entries in brick order (the GPU's lists come in
/// any order; compare them as sets).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ActiveBricks {
    pub active: Vec<u32>,
    pub dilated: Vec<u32>,
}

/// Pixels per side of a depth tile.
pub const TILE: u32 = 16;

/// Tiles per row and per column of the frame's image.
pub fn tile_dims(p: &PassParams) -> [u32; 2] {
    [p.image[0].div_ceil(TILE), p.image[1].div_ceil(TILE)]
}

/// The farthest valid depth of each TILE x TILE block of the sanitised depth image (0
/// where none is valid), rows of tiles: the `tiles` entry point.
pub fn depth_tiles(p: &PassParams, depth: &[f32]) -> Vec<f32> {
    let [tw, th] = tile_dims(p);
    let (w, h) = (p.image[0], p.image[1]);
    let mut tiles = vec![0.0f32; (tw * th) as usize];
    for ty in 0..th {
        for tx in 0..tw {
            let mut far = 0.0f32;
            for y in ty * TILE..((ty + 1) * TILE).min(h) {
                for x in tx * TILE..((tx + 1) * TILE).min(w) {
                    far = far.max(depth[(y * w + x) as usize]);
                }
            }
            tiles[(ty * tw + tx) as usize] = far;
        }
    }
    tiles
}

/// Whether brick `b` can hold a voxel the frame sees (the module comment gives the test).
/// Mirrors `maybe_seen` in active_bricks.wgsl.
pub fn maybe_seen(p: &PassParams, tiles: &[f32], b: [u32; 3]) -> bool {
    if p.every_brick() {
        return true;
    }
    let s = p.grid_min[3];
    let edge = BRICK_SIDE as f32 * s;
    let far = p.depth[1] + p.depth[2] + s;
    let [fx, fy, cx, cy] = p.intrinsics;
    let (mut z_min, mut z_max) = (f32::MAX, f32::MIN);
    let (mut u_min, mut u_max, mut v_min, mut v_max) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    let mut in_front = true;
    let (w, h) = (p.image[0] as f32, p.image[1] as f32);
    // Per side plane of the frustum (through the camera centre, one pixel of margin),
    // whether some corner is on the image's side of it: `fx x + (cx + 1.5) z >= 0` is
    // u >= -1.5 where z > 0, and so on.
    let mut inside = [false; 4];
    for corner in 0..8u32 {
        let mut q = [0.0f32; 3];
        for a in 0..3 {
            let side = ((corner >> (2 - a)) & 1) as f32;
            q[a] = p.grid_min[a] + b[a] as f32 * edge - 0.5 * s + side * (edge + s);
        }
        let c = Pose::apply_rows(&p.camera_from_scene, q);
        z_min = z_min.min(c[2]);
        z_max = z_max.max(c[2]);
        inside[0] |= fx * c[0] + (cx + 1.5) * c[2] >= 0.0;
        inside[1] |= fx * c[0] + (cx - w - 0.5) * c[2] <= 0.0;
        inside[2] |= fy * c[1] + (cy + 1.5) * c[2] >= 0.0;
        inside[3] |= fy * c[1] + (cy - h - 0.5) * c[2] <= 0.0;
        if c[2] > 0.0 {
            let (u, v) = (fx * c[0] / c[2] + cx, fy * c[1] / c[2] + cy);
            u_min = u_min.min(u);
            u_max = u_max.max(u);
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        } else {
            in_front = false;
        }
    }
    if z_max <= 0.0 || z_min > far {
        return false;
    }
    if !in_front {
        // The box reaches the camera plane, so its projection is unbounded; it is still
        // outside the frustum when all of it lies beyond one side plane.
        return inside.iter().all(|&i| i);
    }
    if !(u_max >= -1.5 && u_min <= w + 0.5 && v_max >= -1.5 && v_min <= h + 0.5) {
        return false;
    }
    if p.image[3] != 0 {
        return true; // ray mode sees the frustum, with no depth
    }
    // The tiles under the box's pixels (one pixel of margin), clamped to the image.
    let [tw, th] = tile_dims(p);
    let tile_of = |x: f32, n: u32| ((x.clamp(0.0, (n * TILE - 1) as f32)) as u32 / TILE).min(n - 1);
    let (tx0, tx1) = (tile_of(u_min - 1.5, tw), tile_of(u_max + 1.5, tw));
    let (ty0, ty1) = (tile_of(v_min - 1.5, th), tile_of(v_max + 1.5, th));
    let mut deepest = 0.0f32;
    for ty in ty0..=ty1 {
        for tx in tx0..=tx1 {
            deepest = deepest.max(tiles[(ty * tw + tx) as usize]);
        }
    }
    deepest > 0.0 && z_min <= deepest + p.depth[2] + s
}

/// The frame's active and dilated bricks (the `tiles`, `mark` and `list` entry points),
/// and slots for the dilated ones that have none (`allocate`, [`SlotTable::allocate`]).
pub fn active_bricks(p: &PassParams, slots: &mut SlotTable, depth: &[f32]) -> ActiveBricks {
    let tiles = depth_tiles(p, depth);
    let grid = p.grid();
    let [bx, by, bz] = brick_dims(&grid);
    let index = |x: u32, y: u32, z: u32| ((x * by + y) * bz + z) as usize;
    let mut marks = vec![false; brick_count(&grid)];
    for x in 0..bx {
        for y in 0..by {
            for z in 0..bz {
                marks[index(x, y, z)] = maybe_seen(p, &tiles, [x, y, z]);
            }
        }
    }
    let mut out = ActiveBricks::default();
    for x in 0..bx {
        for y in 0..by {
            for z in 0..bz {
                if marks[index(x, y, z)] {
                    out.active.push(pack_brick([x, y, z]));
                }
                let near_active = (0..27u32).any(|t| {
                    let (nx, ny, nz) = ((x + t / 9).wrapping_sub(1), (y + (t / 3) % 3).wrapping_sub(1), (z + t % 3).wrapping_sub(1));
                    nx < bx && ny < by && nz < bz && marks[index(nx, ny, nz)]
                });
                if near_active {
                    out.dilated.push(pack_brick([x, y, z]));
                }
            }
        }
    }
    slots.allocate(&out.dilated);
    out
}

/// The `reset` entry point, before this frame's lists are made: over the previous
/// frame's active bricks, zero the splat counters of the voxels that had points and v
/// (plane C of `obs`), the only per-frame values a later frame reads before it writes them.
pub fn reset(p: &PassParams, slots: &SlotTable, previous: &[u32], hits: &mut [u32], obs: &mut [f32]) {
    let (n, c) = (p.voxel_count(), p.channels());
    for (voxel, _) in previous.iter().flat_map(|&entry| slots.brick_voxels(entry)) {
        if hits.len() > c * n && hits[c * n + voxel] != 0 {
            for ch in 0..=c {
                hits[ch * n + voxel] = 0;
            }
        }
        obs[c * n + voxel] = 0.0;
    }
}
