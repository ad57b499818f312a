//! CPU twin of shaders/lift.wgsl.

use super::{label_channel, project_voxel};
use crate::params::PassParams;

/// Per voxel: the observation `x_t` (C channels), visibility `v_t` and the weight of the
/// observation `w_t`, returned as (C + 2) x N channel-major: planes 0..C are x, plane C
/// is v, plane C + 1 is w (the number of depth points behind a surface observation, 1
/// for an observed-free or ray observation, 0 where unseen; the hit-counting baselines
/// use it).
///
/// Depth mode: a voxel with hits this frame is a surface observation (hits are measured
/// points inside it, so they count even where the centre projects off the image);
/// otherwise its centre is projected, and it is observed free when it lies more than
/// `mu` in front of the measured depth, unseen when behind it, off-image, nearer than
/// `depth_min`, or where the depth is invalid.
/// Ray mode: every voxel in the frustum (depth_min..depth_max) sees its pixel's label.
pub fn lift(p: &PassParams, depth: &[f32], labels: &[u32], hits: &[u32]) -> Vec<f32> {
    let n = p.voxel_count();
    let c = p.channels();
    let ray_mode = p.image[3] != 0;
    let mut obs = vec![0.0f32; (c + 2) * n];
    for voxel in 0..n {
        if ray_mode {
            if let (Some(pixel), _) = project_voxel(p, voxel, true) {
                let channel = label_channel(labels[pixel], p.image[2] != 0, p.classes() as u32) as usize;
                obs[channel * n + voxel] = 1.0;
                obs[c * n + voxel] = 1.0;
                obs[(c + 1) * n + voxel] = 1.0;
            }
            continue;
        }
        let total: u32 = (0..c).map(|k| hits[k * n + voxel]).sum();
        if total > 0 {
            for k in 0..c {
                obs[k * n + voxel] = hits[k * n + voxel] as f32 / total as f32;
            }
            obs[c * n + voxel] = 1.0;
            obs[(c + 1) * n + voxel] = total as f32;
            continue;
        }
        if let (Some(pixel), z) = project_voxel(p, voxel, false) {
            let d = depth[pixel];
            if d > 0.0 && d - z > p.depth[2] {
                obs[voxel] = 1.0; // one-hot(free)
                obs[c * n + voxel] = 1.0;
                obs[(c + 1) * n + voxel] = 1.0;
            }
        }
    }
    obs
}
