//! CPU twin of shaders/tsdf_allocate.wgsl (one invocation per run of sampled depth pixels).
//!
//! The pass samples the depth image with the stride of `TsdfParams::sampling` (pixel
//! `(sx * stride, sy * stride)` for sample `(sx, sy)`, samples row-major; stride 4 by
//! default, as Open3D's allocation, see `memocc_core::tsdf`; stride 1 is every pixel).
//! Each valid sampled depth pixel marks every brick that the segment of its ray between depths
//! `d - trunc` and `d + trunc` passes through (docs/ARCHITECTURE.md section 4b), found by a 3D DDA over the
//! brick grid (Amanatides & Woo 1987). The DDA visits exactly `1 + |dx| + |dy| + |dz|`
//! cells between the bricks of the two ends, so a shader runs the same loop with a
//! bound computed before it starts (at most 3 * (2 * trunc / brick + 1) + 1 for
//! truncations shorter than a brick; a handful of steps at the seed defaults).
//!
//! Open3D's `compute_unique_block_coordinates` instead marks the cube of blocks within
//! `trunc` of each depth point; the segment marks fewer bricks (only those the band
//! actually crosses) and, like Open3D, nothing beyond it.
//!
//! The frame's **active list** (the bricks integration covers) is the list of unique
//! bricks touched this frame, as in Open3D's VoxelBlockGrid: a brick is integrated only
//! when this frame's depth band reaches it. Free space that lies outside every band of a
//! frame is not carved by that frame (Open3D behaves the same); the "boxes that project into
//! the image" visibility test (docs/ARCHITECTURE.md section 3) is a later, separate pass.
//!
//! Dedupe: the first touch of a table entry in a frame (its stamp differs from this
//! frame's) appends the entry index to the list (`atomicExchange` on the stamp, then an
//! atomic append on the GPU). The list holds table entries, not slots; integration reads
//! the slot from the table, after this pass has finished writing it. The twin's list is
//! in pixel order; the GPU's is in any order, so parity compares sets of brick coordinates.

use crate::bricks::{pack_key, BrickIndex, Insert, FLAG_OUT_OF_RANGE, FLAG_POOL_FULL, FLAG_TABLE_FULL};
use crate::tsdf::TsdfParams;
use crate::camera::back_project;
use crate::Pose;

/// What the pass leaves for the host.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AllocateOutput {
    /// This frame's unique touched bricks, as hash-table entry indices.
    pub active: Vec<u32>,
    /// `FLAG_*` bits: the host grows and reruns on `FLAG_TABLE_FULL`, grows the pool on
    /// `FLAG_POOL_FULL`, and refuses the frame on `FLAG_OUT_OF_RANGE`.
    pub flags: u32,
    /// The first brick refused for lying beyond the key range (for the error message).
    pub out_of_range: Option<[i32; 3]>,
}

/// Per sampled pixel of `depth` (raw or sanitised: a pixel is valid when
/// `0 < d <= depth_max`, which NaN fails): walk the truncation band of
/// its ray over the brick grid and insert every brick into `index`.
pub fn tsdf_allocate(p: &TsdfParams, depth: &[f32], index: &mut BrickIndex) -> AllocateOutput {
    let mut out = AllocateOutput::default();
    let width = p.image[0] as usize;
    let [stride, per_row, rows, _] = p.sampling.map(|v| v as usize);
    let trunc = p.tsdf[0];
    let depth_max = p.tsdf[2];
    let inv_brick = p.voxel[3];
    let origin = [p.origin[0], p.origin[1], p.origin[2]];
    let stamp = p.table[2];
    for sample in 0..per_row * rows {
        let (sx, sy) = (sample % per_row, sample / per_row);
        let pixel = sy * stride * width + sx * stride;
        let d = depth[pixel];
        if !(d > 0.0 && d <= depth_max) {
            continue;
        }
        let px = (sx * stride) as f32;
        let py = (sy * stride) as f32;
        let near_d = d - trunc;
        let far_d = d + trunc;
        let near = Pose::apply_rows(&p.scene_from_camera, back_project(p.depth_intrinsics, px, py, near_d));
        let far = Pose::apply_rows(&p.scene_from_camera, back_project(p.depth_intrinsics, px, py, far_d));
        let a: [f32; 3] = std::array::from_fn(|i| (near[i] - p.lattice[i]) * inv_brick);
        let b: [f32; 3] = std::array::from_fn(|i| (far[i] - p.lattice[i]) * inv_brick);
        walk_bricks(a, b, |brick| {
            let Some(key) = pack_key(brick, origin) else {
                out.flags |= FLAG_OUT_OF_RANGE;
                out.out_of_range.get_or_insert(brick);
                return;
            };
            let entry = match index.insert_key(key) {
                Insert::Found(e) => e,
                Insert::Inserted { entry, slot } => {
                    if slot >= index.pool_capacity {
                        out.flags |= FLAG_POOL_FULL;
                    }
                    entry
                }
                Insert::TableFull => {
                    out.flags |= FLAG_TABLE_FULL;
                    return;
                }
            };
            if index.stamps[entry as usize] != stamp {
                index.stamps[entry as usize] = stamp;
                out.active.push(entry);
            }
        });
    }
    out
}

/// Amanatides & Woo over the unit grid: call `visit` for every cell the segment from `a`
/// to `b` (in cell units) passes through, starting with `floor(a)`. Mirrors
/// `walk_bricks` in the shader: the loop count is fixed before the loop begins.
pub fn walk_bricks(a: [f32; 3], b: [f32; 3], mut visit: impl FnMut([i32; 3])) {
    if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
        return;
    }
    let mut cell = a.map(|v| v.floor() as i32);
    let last = b.map(|v| v.floor() as i32);
    let mut step = [0i32; 3];
    let mut t_max = [f32::INFINITY; 3];
    let mut t_delta = [f32::INFINITY; 3];
    let mut steps = 1u32;
    for k in 0..3 {
        let dir = b[k] - a[k];
        steps += last[k].abs_diff(cell[k]);
        if last[k] > cell[k] {
            step[k] = 1;
            t_delta[k] = 1.0 / dir;
            t_max[k] = (cell[k] as f32 + 1.0 - a[k]) / dir;
        } else if last[k] < cell[k] {
            step[k] = -1;
            t_delta[k] = -1.0 / dir;
            t_max[k] = (cell[k] as f32 - a[k]) / dir;
        }
    }
    for i in 0..steps {
        visit(cell);
        if i + 1 == steps {
            break;
        }
        // The axis whose next boundary comes first (ties to the lower axis). An axis
        // that has reached its last cell is parked at infinity (the shader uses 1e30), so
        // rounding in t_max can reorder the steps but never walks past the end cell.
        let mut k = 0;
        for j in 1..3 {
            if t_max[j] < t_max[k] {
                k = j;
            }
        }
        cell[k] += step[k];
        t_max[k] = if cell[k] == last[k] { f32::INFINITY } else { t_max[k] + t_delta[k] };
    }
}
