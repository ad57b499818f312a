//! CPU ray casting of a room: one ray per pixel through the pixel centre (integer
//! coordinates, docs/ARCHITECTURE.md section 2), rows in parallel with rayon. Noiseless: the sensor
//! models in [`crate::noise`] start from this.
//!
//! Speed: per frame, each object's bounding box is projected once to a pixel rectangle
//! (or kept for every pixel when it reaches behind the camera); a ray only tests the
//! objects whose rectangle holds its pixel, nearest box first, and stops testing boxes
//! it enters beyond its current hit.

use memocc_core::{class_colour, Intrinsics, Pose};
use rayon::prelude::*;

use crate::rng::{hash, mix, stream, value_noise3};
use crate::room::Room;

/// A noiseless frame.
#[derive(Clone, Debug)]
pub struct Rendered {
    pub width: u32,
    pub height: u32,
    /// Metres along the camera's +z (not along the ray); 0 where the ray hits nothing.
    pub depth: Vec<f32>,
    /// EmbodiedScan class of the surface hit; 0 for nothing and for the ceiling.
    pub labels: Vec<u16>,
    /// Unit world-frame normal of the surface hit, facing the camera; 0 for nothing.
    pub normals: Vec<[f32; 3]>,
    /// World-frame hit point; 0 for nothing.
    pub points: Vec<[f32; 3]>,
    /// Index of the hit object in `Room::objects`, plus one; 0 for nothing.
    pub objects: Vec<u32>,
    /// |cos| of the angle between the ray and the surface normal; 0 for nothing.
    pub cos_incidence: Vec<f32>,
}

/// ScanNet's depth camera (fx = fy = 577.87, cx = 319.5, cy = 239.5 at 640 x 480),
/// scaled to `width` x `height` about the image corner, pixel centres at integers.
pub fn scannet_intrinsics(width: u32, height: u32) -> Intrinsics {
    let (sx, sy) = (width as f32 / 640.0, height as f32 / 480.0);
    Intrinsics { fx: 577.87 * sx, fy: 577.87 * sy, cx: 320.0 * sx - 0.5, cy: 240.0 * sy - 0.5 }
}

#[derive(Clone, Copy)]
struct Candidate {
    object: usize,
    /// Pixel rectangle [x0, x1] x [y0, y1] the object's box may cover.
    rect: [i64; 4],
    distance: f32,
}

/// Which objects can appear where in the image.
fn candidates(room: &Room, pose: &Pose, k: &Intrinsics, width: u32, height: u32) -> Vec<Candidate> {
    let inv = pose.rigid_inverse().rows_f32();
    let eye = pose.translation().map(|v| v as f32);
    let mut out = Vec::new();
    for (i, o) in room.objects.iter().enumerate() {
        let b = &o.bounds;
        let (mut x0, mut y0, mut x1, mut y1) = (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        let (mut behind, mut front) = (false, false);
        for c in 0..8 {
            let p = [if c & 1 == 0 { b.min[0] } else { b.max[0] }, if c & 2 == 0 { b.min[1] } else { b.max[1] }, if c & 4 == 0 { b.min[2] } else { b.max[2] }];
            let q = Pose::apply_rows(&inv, p);
            if q[2] <= 0.01 {
                behind = true;
                continue;
            }
            front = true;
            let (u, v) = (k.fx * q[0] / q[2] + k.cx, k.fy * q[1] / q[2] + k.cy);
            x0 = x0.min(u);
            x1 = x1.max(u);
            y0 = y0.min(v);
            y1 = y1.max(v);
        }
        if !front {
            continue;
        }
        let rect = if behind { [i64::MIN, i64::MAX, i64::MIN, i64::MAX] } else { [x0.floor() as i64 - 1, x1.ceil() as i64 + 1, y0.floor() as i64 - 1, y1.ceil() as i64 + 1] };
        if rect[1] < 0 || rect[0] >= width as i64 || rect[3] < 0 || rect[2] >= height as i64 {
            continue;
        }
        out.push(Candidate { object: i, rect, distance: b.distance(eye) });
    }
    out.sort_by(|a, b| a.distance.total_cmp(&b.distance));
    out
}

/// Ray-cast `room` from `pose` (camera-to-world, OpenCV camera).
pub fn render(room: &Room, pose: &Pose, intrinsics: &Intrinsics, width: u32, height: u32) -> Rendered {
    let k = *intrinsics;
    let rows = pose.rows_f32();
    let eye = [rows[0][3], rows[1][3], rows[2][3]];
    let cands = candidates(room, pose, &k, width, height);
    type Px = (f32, [f32; 3], u32, f32);
    let pixels: Vec<Vec<Px>> = (0..height)
        .into_par_iter()
        .map(|py| {
            let row_cands: Vec<&Candidate> = cands.iter().filter(|c| c.rect[2] <= py as i64 && py as i64 <= c.rect[3]).collect();
            (0..width)
                .map(|px| {
                    let (xn, yn) = ((px as f32 - k.cx) / k.fx, (py as f32 - k.cy) / k.fy);
                    let d: [f32; 3] = std::array::from_fn(|r| rows[r][0] * xn + rows[r][1] * yn + rows[r][2]);
                    let inv = d.map(|v| 1.0 / v);
                    let (mut best_t, mut best): (f32, Option<(usize, [f32; 3])>) = (f32::INFINITY, None);
                    for c in &row_cands {
                        if (px as i64) < c.rect[0] || (px as i64) > c.rect[1] {
                            continue;
                        }
                        let o = &room.objects[c.object];
                        if o.bounds.ray_entry(eye, inv, best_t).is_none() {
                            continue;
                        }
                        for s in &o.shapes {
                            if let Some(h) = s.ray_hit(eye, d, inv, best_t) {
                                best_t = h.t;
                                best = Some((c.object, h.normal));
                            }
                        }
                    }
                    match best {
                        None => (0.0, [0.0; 3], 0, 0.0),
                        Some((i, n)) => {
                            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                            let cos = ((n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / len).abs();
                            (best_t, n, i as u32 + 1, cos)
                        }
                    }
                })
                .collect()
        })
        .collect();
    let n = (width * height) as usize;
    let mut out = Rendered {
        width,
        height,
        depth: Vec::with_capacity(n),
        labels: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
        points: Vec::with_capacity(n),
        objects: Vec::with_capacity(n),
        cos_incidence: Vec::with_capacity(n),
    };
    for (py, row) in pixels.into_iter().enumerate() {
        for (px, (t, normal, obj, cos)) in row.into_iter().enumerate() {
            // With the direction's camera z = 1, the ray parameter is the depth.
            out.depth.push(t);
            out.normals.push(normal);
            out.objects.push(obj);
            out.cos_incidence.push(cos);
            out.labels.push(if obj == 0 { 0 } else { room.objects[obj as usize - 1].class as u16 });
            let p = if obj == 0 {
                [0.0; 3]
            } else {
                let (xn, yn) = ((px as f32 - k.cx) / k.fx, (py as f32 - k.cy) / k.fy);
                std::array::from_fn(|r| eye[r] + t * (rows[r][0] * xn + rows[r][1] * yn + rows[r][2]))
            };
            out.points.push(p);
        }
    }
    out
}

/// The colour image, RGB8 row-major: the class colour (`memocc_core::class_colour`; an
/// off-white for the ceiling, black where nothing is hit) under a fixed directional
/// light plus ambient (Lambert), modulated by two octaves of value noise on the world
/// position (texture that stays put on the surface from frame to frame), plus a little
/// per-pixel sensor noise (sum of three uniforms, about 1.5 grey levels sigma).
pub fn colour(r: &Rendered, seed: u64, frame: u64) -> Vec<u8> {
    const LIGHT: [f32; 3] = [0.3487, -0.2491, 0.9035]; // unit, from above and one side
    const AMBIENT: f32 = 0.38;
    let mut rgb = vec![0u8; 3 * r.depth.len()];
    let (coarse_key, fine_key) = (hash(&[seed, stream::TEXTURE]), hash(&[seed, stream::TEXTURE, 1]));
    rgb.par_chunks_mut(3).enumerate().for_each(|(i, px)| {
        let base = match r.objects[i] {
            0 => return,
            _ if r.labels[i] == 0 => [0.92, 0.91, 0.88],
            _ => class_colour(r.labels[i] as u32).map(|c| c as f32 / 255.0),
        };
        let n = r.normals[i];
        let p = r.points[i];
        let lambert = (n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2]).max(0.0);
        let coarse = value_noise3(coarse_key, p.map(|v| v * 4.0));
        let fine = value_noise3(fine_key, p.map(|v| v * 19.0));
        let shade = (AMBIENT + (1.0 - AMBIENT) * lambert) * (0.82 + 0.22 * coarse + 0.14 * fine);
        let h = hash(&[seed, stream::COLOUR, frame, i as u64]);
        for (c, out) in px.iter_mut().enumerate() {
            // Three independent 21-bit uniforms per channel from one mixed word.
            let m = mix(h.wrapping_add(c as u64));
            let u = |k: u32| ((m >> (21 * k)) & 0x1F_FFFF) as f32 / (1u32 << 21) as f32;
            let noise = (u(0) + u(1) + u(2) - 1.5) * 0.01;
            *out = ((base[c] * shade + noise).clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    });
    rgb
}
