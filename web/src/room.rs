//! The demo room, ray cast in memory: memocc-synth writes frame folders and reads
//! files through memocc-io, so it does not build for wasm32. This is the box room of
//! the integration tests (tests/support/mod.rs), without their noise.

use memocc_core::{Frame, GridSpec, Intrinsics, Pose, Semantics};

/// Floor (1), walls (2), a table (3), a cabinet (4), a box (5).
pub const CLASSES: u32 = 6;

/// (min, max, label) of each box, metres in the z-up scene frame.
const BOXES: [([f32; 3], [f32; 3], u16); 8] = [
    ([-2.0, -2.0, -0.3], [2.0, 2.0, 0.0], 1),
    ([-2.0, -2.0, 0.0], [-1.8, 2.0, 2.0], 2),
    ([1.8, -2.0, 0.0], [2.0, 2.0, 2.0], 2),
    ([-2.0, -2.0, 0.0], [2.0, -1.8, 2.0], 2),
    ([-2.0, 1.8, 0.0], [2.0, 2.0, 2.0], 2),
    ([0.2, -0.5, 0.0], [1.0, 0.5, 0.7], 3),
    ([-1.7, 1.0, 0.0], [-1.0, 1.7, 1.2], 4),
    ([1.2, -0.2, 0.0], [1.5, 0.2, 0.4], 5),
];

/// 0.2 m voxels over the room.
pub fn grid() -> GridSpec {
    GridSpec { min: [-2.0, -2.0, -0.2], voxel: 0.2, dims: [20, 20, 12] }
}

/// Nearest hit along a ray (slab test per box): distance and label.
fn cast(origin: [f32; 3], dir: [f32; 3]) -> Option<(f32, u16)> {
    let mut best: Option<(f32, u16)> = None;
    for (min, max, label) in BOXES {
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            let inv = 1.0 / dir[a];
            let (near, far) = ((min[a] - origin[a]) * inv, (max[a] - origin[a]) * inv);
            t0 = t0.max(near.min(far));
            t1 = t1.min(near.max(far));
        }
        if t0 <= t1 && t0 > 1e-4 && best.is_none_or(|(t, _)| t0 < t) {
            best = Some((t0, label));
        }
    }
    best
}

/// The depth and labels a camera at `pose` sees, `width x height` pixels.
pub fn render(pose: Pose, width: u32, height: u32) -> Frame {
    let f = width as f32 * 0.75;
    let k = Intrinsics { fx: f, fy: f, cx: (width as f32 - 1.0) / 2.0, cy: (height as f32 - 1.0) / 2.0 };
    let rows = pose.rows_f32();
    let origin = [rows[0][3], rows[1][3], rows[2][3]];
    let n = (width * height) as usize;
    let (mut depth, mut labels) = (vec![0.0f32; n], vec![0u16; n]);
    for i in 0..n {
        let (px, py) = ((i as u32 % width) as f32, (i as u32 / width) as f32);
        // A ray of unit camera z: the distance along it is the depth.
        let ray = [(px - k.cx) / k.fx, (py - k.cy) / k.fy, 1.0];
        let dir = [0, 1, 2].map(|r| rows[r][0] * ray[0] + rows[r][1] * ray[1] + rows[r][2] * ray[2]);
        if let Some((t, label)) = cast(origin, dir) {
            (depth[i], labels[i]) = (t, label);
        }
    }
    Frame { width, height, intrinsics: k, camera_to_world: pose, depth: Some(depth), semantics: Semantics::Labels(labels), color: None }
}

/// The camera's walk: `count` poses on a loop inside the room, looking at its contents.
pub fn walk(count: usize) -> Vec<Pose> {
    (0..count)
        .map(|i| {
            let a = i as f32 / count as f32 * std::f32::consts::TAU;
            let eye = [1.1 * a.cos() - 0.3, 1.1 * a.sin(), 1.3];
            let target = [0.6 * (a + 2.4).cos(), 0.6 * (a + 2.4).sin(), 0.3];
            look_at(eye, target)
        })
        .collect()
}

/// OpenCV camera-to-world pose at `eye` looking at `target` with z up.
fn look_at(eye: [f32; 3], target: [f32; 3]) -> Pose {
    let (eye, target) = (glam::Vec3::from(eye), glam::Vec3::from(target));
    let forward = (target - eye).normalize();
    let right = forward.cross(glam::Vec3::Z).normalize();
    let down = forward.cross(right);
    let mut m = Pose::IDENTITY.0;
    for r in 0..3 {
        m[r] = [right[r], down[r], forward[r], eye[r]].map(f64::from);
    }
    Pose(m)
}
