//! Twin of shaders/render_visible.wgsl: the occupied voxels that have a face to draw,
//! each with the mask of its faces whose neighbour is not occupied (bit f for face f:
//! -x, +x, -y, +y, -z, +z), so the cube pass draws the map's outer shell only.

use crate::brick_slots::SlotTable;
use crate::params::UNOBSERVED;

/// The offsets of face f's neighbour.
pub const FACE_STEPS: [[i32; 3]; 6] = [[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]];

/// Drawn: a decoded class (or "occupied, class unknown") whose centre is not above the
/// clip height. Mirrors `drawn` in render_visible.wgsl.
#[inline]
pub fn drawn(label: u8, centre_z: f32, clip_z: f32) -> bool {
    label != 0 && label != UNOBSERVED && !(centre_z > clip_z)
}

/// (voxel id, face mask) of every drawn voxel with at least one face showing, ids
/// ascending. `labels` are one byte per voxel id (slot-major, as the GPU holds them).
/// The GPU appends in any order; compare as sets.
pub fn render_visible(slots: &SlotTable, labels: &[u8], clip_z: f32) -> Vec<(u32, u32)> {
    let grid = *slots.grid();
    let label_at = |c: [u32; 3]| slots.voxel(c).map_or(UNOBSERVED, |id| labels[id]);
    let is_drawn = |c: [u32; 3]| drawn(label_at(c), grid.voxel_centre(c)[2], clip_z);
    let mut out: Vec<(u32, u32)> = slots
        .allocated_voxels()
        .filter(|&(id, c)| drawn(labels[id], grid.voxel_centre(c)[2], clip_z))
        .filter_map(|(id, c)| {
            let mut mask = 0;
            for (f, step) in FACE_STEPS.iter().enumerate() {
                let n = [0, 1, 2].map(|a| c[a] as i64 + step[a] as i64);
                let inside = (0..3).all(|a| n[a] >= 0 && n[a] < grid.dims[a] as i64);
                if !(inside && is_drawn(n.map(|x| x as u32))) {
                    mask |= 1 << f;
                }
            }
            (mask != 0).then_some((id as u32, mask))
        })
        .collect();
    out.sort_unstable();
    out
}
