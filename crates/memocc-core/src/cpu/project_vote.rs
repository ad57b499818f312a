//! CPU twin of shaders/project_vote.wgsl.

use super::{label_channel, project_voxel, SEM_LABELS, SEM_PROBS};
use crate::brick_slots::SlotTable;
use crate::params::PassParams;

/// Fusion mode `project-vote` (the seed pipeline's labelling), per voxel in place of
/// splat and lift: the centre projected into the depth image votes for the pixel's
/// label (or adds its class probabilities) where the measured depth lies within `mu` of
/// the centre's depth, for free where the centre lies more than `mu` in front of it, and
/// abstains elsewhere (off-image, invalid depth, behind the surface). Returns the
/// observation as `lift` lays it out, x (C planes), v, w = 1, so that vote's fuse
/// (a histogram over frames) and decode (majority, ties to the lower id) follow. Runs
/// over the voxels of every allocated brick (the frame's active bricks have slots).
pub fn project_vote(p: &PassParams, slots: &SlotTable, depth: &[f32], labels: &[u32], values: &[f32]) -> Vec<f32> {
    let n = p.voxel_count();
    let (c, k) = (p.channels(), p.classes());
    let kind = p.image[2];
    let mu = p.depth[2];
    let mut obs = vec![0.0f32; (c + 2) * n];
    for (voxel, at) in slots.allocated_voxels() {
        let (Some(pixel), z) = project_voxel(p, at, true) else { continue };
        let d = depth[pixel];
        if !(d > 0.0) {
            continue;
        }
        let s = d - z;
        if s.abs() <= mu {
            if kind == SEM_PROBS {
                (0..k).for_each(|class| obs[(1 + class) * n + voxel] = values[pixel * k + class]);
            } else {
                obs[label_channel(labels[pixel], kind == SEM_LABELS, k as u32) as usize * n + voxel] = 1.0;
            }
        } else if s > mu {
            obs[voxel] = 1.0;
        } else {
            continue;
        }
        obs[c * n + voxel] = 1.0;
        obs[(c + 1) * n + voxel] = 1.0;
    }
    obs
}
