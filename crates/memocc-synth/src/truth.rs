//! Ground truth in EmbodiedScan's form: occupancy from surface points, and per-frame
//! visibility masks.

use memocc_core::{GridSpec, Intrinsics, Pose};

use crate::render::Rendered;
use crate::room::Room;

/// Label of every voxel (0 = empty), grid order: EmbodiedScan derives occupancy from
/// points, and so does this. Every face of every primitive is sampled at most a quarter
/// voxel apart (edges included); a voxel holding a sample is occupied, its label the
/// majority class of its samples, ties to the lower class id. Samples outside the grid
/// are dropped. The ceiling (class 0: EmbodiedScan has no ceiling class) is left out.
pub fn occupancy_dense(room: &Room, grid: &GridSpec) -> Vec<u16> {
    let spacing = grid.voxel / 4.0;
    let mut samples: Vec<(u32, u16)> = Vec::new();
    for o in room.objects.iter().filter(|o| o.class != 0) {
        for s in &o.shapes {
            s.surface_samples(spacing, &mut |p| {
                if let Some(v) = grid.voxel_of_point(p) {
                    samples.push((grid.voxel_index(v[0], v[1], v[2]) as u32, o.class as u16));
                }
            });
        }
    }
    samples.sort_unstable();
    let mut labels = vec![0u16; grid.voxel_count()];
    let mut i = 0;
    while i < samples.len() {
        let voxel = samples[i].0;
        let (mut best, mut best_count) = (0u16, 0usize);
        while i < samples.len() && samples[i].0 == voxel {
            let class = samples[i].1;
            let start = i;
            while i < samples.len() && samples[i] == (voxel, class) {
                i += 1;
            }
            // Classes come in increasing order: a strict `>` keeps the lower id on ties.
            if i - start > best_count {
                best_count = i - start;
                best = class;
            }
        }
        labels[voxel as usize] = best;
    }
    labels
}

/// EmbodiedScan `occupancy.npy` rows `(ix, iy, iz, label)` of the occupied voxels, in
/// grid order.
pub fn occupancy_rows(grid: &GridSpec, dense: &[u16]) -> Vec<[i64; 4]> {
    dense
        .iter()
        .enumerate()
        .filter(|(_, &l)| l != 0)
        .map(|(i, &l)| {
            let [x, y, z] = grid.voxel_coords(i);
            [x as i64, y as i64, z as i64, l as i64]
        })
        .collect()
}

/// Visibility of every voxel in one frame, grid order. A voxel is visible when
/// - its centre lies in front of the camera (z >= 0.1 m), projects into the image, and is
///   no deeper than the true depth there plus half a voxel diagonal (the free space in
///   front of a surface and the surface layer itself; a pixel whose ray hits nothing,
///   e.g. through a window, sees free space all along its ray), or
/// - a noiseless depth point of the frame falls in it (surface voxels whose centre lies
///   just behind the surface).
///
/// Uses the true pose and the noiseless depth: this is what the frame could see.
pub fn visibility(r: &Rendered, pose: &Pose, k: &Intrinsics, grid: &GridSpec) -> Vec<bool> {
    let inv = pose.rigid_inverse().rows_f32();
    let mu = grid.half_diagonal();
    let (w, h) = (r.width as i64, r.height as i64);
    let mut visible: Vec<bool> = (0..grid.voxel_count())
        .map(|i| {
            let q = Pose::apply_rows(&inv, grid.voxel_centre(grid.voxel_coords(i)));
            if !(q[2] >= 0.1) {
                return false;
            }
            let (u, v) = (k.fx * q[0] / q[2] + k.cx, k.fy * q[1] / q[2] + k.cy);
            let (px, py) = ((u + 0.5).floor(), (v + 0.5).floor());
            if !(px >= 0.0 && py >= 0.0 && px < w as f32 && py < h as f32) {
                return false;
            }
            let d = r.depth[(py as i64 * w + px as i64) as usize];
            d == 0.0 || q[2] <= d + mu
        })
        .collect();
    for (i, &d) in r.depth.iter().enumerate() {
        if d > 0.0 {
            if let Some(v) = grid.voxel_of_point(r.points[i]) {
                visible[grid.voxel_index(v[0], v[1], v[2])] = true;
            }
        }
    }
    visible
}
