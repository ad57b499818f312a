//! CPU twin of shaders/splat.wgsl.

use super::label_channel;
use crate::params::PassParams;
use crate::Pose;

/// Per pixel: back-project the (sanitised) depth to the scene frame and add one hit to
/// the counter of the pixel's channel in the voxel it falls in. Returns the counters,
/// C x N channel-major (channel 0, free, stays 0).
pub fn splat(p: &PassParams, depth: &[f32], labels: &[u32]) -> Vec<u32> {
    let n = p.voxel_count();
    let grid = p.grid();
    let width = p.image[0] as usize;
    let [fx, fy, cx, cy] = p.intrinsics;
    let mut hits = vec![0u32; p.channels() * n];
    for (pixel, &d) in depth.iter().enumerate() {
        if !(d > 0.0) {
            continue;
        }
        let px = (pixel % width) as f32;
        let py = (pixel / width) as f32;
        let camera = [(px - cx) / fx * d, (py - cy) / fy * d, d];
        let scene = Pose::apply_rows(&p.scene_from_camera, camera);
        if let Some(coords) = grid.voxel_of_point(scene) {
            let voxel = grid.voxel_index(coords[0], coords[1], coords[2]);
            let channel = label_channel(labels[pixel], p.image[2] != 0, p.classes() as u32) as usize;
            hits[channel * n + voxel] += 1;
        }
    }
    hits
}
