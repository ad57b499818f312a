//! The camera's walk: the room's camera loop (planned clear of furniture, see
//! [`crate::layout`]) walked at constant speed about 1.3 times over the frames, so every
//! part of the room leaves the view and comes back, at a height that swings smoothly
//! between 1.15 and 1.55 m above the floor, looking at furniture across the room.
//!
//! Gaze: each waypoint of the loop gets a look-at target, the centre of a piece of
//! furniture roughly across the room (within 65 degrees of the direction to the room's
//! centre, at least 1.2 m away, farther ones likelier); neighbouring waypoints often keep
//! the same target, so
//! the camera dwells on things, and a new target is sought within 35 degrees of the last
//! one's bearing. The gaze directions are interpolated along the loop with the same
//! spline, so the view turns smoothly.

use memocc_core::Pose;

use crate::path::{closed_spline_at, LoopPath};
use crate::rng::{stream, Rng};
use crate::room::Room;

/// Loops walked over the whole trajectory.
pub const LAPS: f32 = 1.3;
/// Camera height above the floor: mean and swing.
pub const HEIGHT_MEAN: f32 = 1.35;
pub const HEIGHT_SWING: f32 = 0.2;
/// Largest change of gaze yaw between neighbouring waypoints, degrees.
pub const MAX_TURN: f32 = 35.0;

/// OpenCV camera-to-world pose at `eye` looking at `target`, with the image's x axis
/// horizontal (no roll): columns right, down, forward.
pub fn look_at(eye: [f64; 3], target: [f64; 3]) -> Pose {
    let norm = |v: [f64; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / l, v[1] / l, v[2] / l]
    };
    let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let f = norm([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
    let r = norm(cross(f, [0.0, 0.0, 1.0]));
    let d = cross(f, r);
    Pose([
        [r[0], d[0], f[0], eye[0]],
        [r[1], d[1], f[1], eye[1]],
        [r[2], d[2], f[2], eye[2]],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// |a - b| for angles, wrapped to [0, pi].
fn angle_diff(a: f32, b: f32) -> f32 {
    ((a - b + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI).abs()
}

/// One look-at target per waypoint of the room's loop.
fn gaze_targets(room: &Room, rng: &mut Rng) -> Vec<[f32; 3]> {
    let c = room.centre();
    let candidates: Vec<[f32; 3]> = room
        .furniture()
        .map(|o| {
            let m = o.bounds.centre();
            [m[0], m[1], m[2].clamp(room.floor_z + 0.3, room.floor_z + 1.1)]
        })
        .collect();
    let mut targets: Vec<[f32; 3]> = Vec::with_capacity(room.camera_loop.len());
    for &p in &room.camera_loop {
        let to_c = [c[0] - p[0], c[1] - p[1]];
        let l = (to_c[0] * to_c[0] + to_c[1] * to_c[1]).sqrt().max(1e-3);
        let inward = [to_c[0] / l, to_c[1] / l];
        let valid = |t: &[f32; 3]| {
            let v = [t[0] - p[0], t[1] - p[1]];
            let d = (v[0] * v[0] + v[1] * v[1]).sqrt();
            d >= 1.2 && (v[0] * inward[0] + v[1] * inward[1]) / d >= 65f32.to_radians().cos()
        };
        let mut ok: Vec<[f32; 3]> = candidates.iter().copied().filter(valid).collect();
        // Turn the gaze gradually: prefer targets within 35 degrees of the last one's
        // direction (as seen from here), when there are any.
        if let Some(last) = targets.last() {
            let bearing = |t: &[f32; 3]| (t[1] - p[1]).atan2(t[0] - p[0]);
            let near: Vec<[f32; 3]> = ok.iter().copied().filter(|t| angle_diff(bearing(t), bearing(last)) < 35f32.to_radians()).collect();
            if !near.is_empty() {
                ok = near;
            }
        }
        let keep = targets.last().copied().filter(|t| valid(t) && rng.chance(0.4));
        let t = match keep {
            Some(t) => t,
            // Farther targets are likelier (weight: distance squared), so views take in
            // the room rather than the nearest piece.
            None if !ok.is_empty() => {
                let w: Vec<f32> = ok.iter().map(|t| (t[0] - p[0]).powi(2) + (t[1] - p[1]).powi(2)).collect();
                let mut pick = rng.f32() * w.iter().sum::<f32>();
                let mut chosen = ok[ok.len() - 1];
                for (t, wt) in ok.iter().zip(&w) {
                    if pick < *wt {
                        chosen = *t;
                        break;
                    }
                    pick -= wt;
                }
                chosen
            }
            // Nothing across the room: look past the centre at table height.
            None => {
                let reach = (l + 0.8).max(1.2);
                [p[0] + inward[0] * reach, p[1] + inward[1] * reach, room.floor_z + 0.6]
            }
        };
        targets.push(t);
    }
    targets
}

/// True camera-to-world poses for `frames` frames (see the module docs).
pub fn trajectory(room: &Room, frames: usize, seed: u64) -> Vec<Pose> {
    let mut rng = Rng::keyed(&[seed, stream::TRAJECTORY, room.seed]);
    let path = LoopPath::new(&room.camera_loop, 64);
    let targets = gaze_targets(room, &mut rng);
    // Interpolate gaze directions, not target points: between two targets on either side
    // of the camera a point would sweep past it and whip the view round. Each waypoint's
    // yaw turns at most MAX_TURN from its predecessor's (two passes round the loop, so
    // the closing segment obeys it too); the camera then looks near, not always exactly
    // at, its target.
    let eye_z = room.floor_z + HEIGHT_MEAN;
    let k = targets.len();
    let bearing: Vec<(f32, f32)> = room
        .camera_loop
        .iter()
        .zip(&targets)
        .map(|(p, t)| {
            let (dx, dy, dz) = (t[0] - p[0], t[1] - p[1], t[2] - eye_z);
            (dy.atan2(dx), dz.atan2((dx * dx + dy * dy).sqrt()))
        })
        .collect();
    let mut yaw: Vec<f32> = bearing.iter().map(|b| b.0).collect();
    for step in 1..2 * k + 1 {
        let (prev, cur) = (yaw[(step - 1) % k], step % k);
        let want = bearing[cur].0;
        let d = (want - prev + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        yaw[cur] = prev + d.clamp(-MAX_TURN.to_radians(), MAX_TURN.to_radians());
    }
    let gaze: Vec<[f32; 3]> = yaw.iter().zip(&bearing).map(|(y, b)| [b.1.cos() * y.cos(), b.1.cos() * y.sin(), b.1.sin()]).collect();
    let direction = if rng.chance(0.5) { 1.0 } else { -1.0 };
    let start = rng.f32() * path.length();
    let phase = rng.f32();
    (0..frames)
        .map(|i| {
            let f = if frames > 1 { i as f32 / (frames - 1) as f32 } else { 0.0 };
            let (p, u) = path.at_arc(start + direction * LAPS * f * path.length());
            let z = eye_z + HEIGHT_SWING * (std::f32::consts::TAU * (2.0 * LAPS * f + phase)).sin();
            let g = closed_spline_at(&gaze, u);
            let eye = [p[0] as f64, p[1] as f64, z as f64];
            look_at(eye, [eye[0] + g[0] as f64, eye[1] + g[1] as f64, eye[2] + g[2] as f64])
        })
        .collect()
}
