//! CPU twin of shaders/tsdf_integrate.wgsl (one invocation per voxel of the frame's
//! active bricks: workgroup = brick, 512 voxels).
//!
//! Per voxel (docs/ARCHITECTURE.md section 4b): the centre `brick * (8 voxel) + (local + 0.5) * voxel` goes
//! to the camera and is projected with section 2's rounding; a centre closer than
//! `depth_min`, outside the image, or on an invalid depth pixel is skipped, as is one
//! more than `trunc` behind the measured depth (`sdf < -trunc`: occluded, unknown).
//! Otherwise `tsdf_obs = min(1, sdf / trunc)` (so the fused value stays in [-1, 1]),
//! `tsdf = (w * tsdf + tsdf_obs) / (w + 1)`, `w = min(w + 1, w_max)`. Every observation
//! counts 1, as in Open3D's VoxelBlockGrid and KinectFusion. Once `w` reaches the cap the
//! update keeps weighing the new sample 1 / (w_max + 1), so the volume can still follow
//! a scene that changes (nvblox caps its weights for the same reason).
//!
//! Colour: the centre in the depth camera goes through `color_from_depth` (the frame's
//! colour extrinsics; identity where the dataset registers colour to depth, as 7-Scenes
//! is used in practice and memocc's `Frame` carries no extrinsics today) and the colour
//! intrinsics. A projection behind the colour camera or outside the colour image (and
//! every voxel of a frame without colour, whose colour size is 0 x 0) leaves the colour
//! untouched while the TSDF is still updated. The colour is a running mean with its own
//! count (see [`crate::bricks::TsdfLayers::color`]), capped like the weight.
//!
//! Depth is read raw (the host uploads the frame's depth as it is): a pixel is valid when
//! `0 < d <= depth_max`, which NaN and infinities fail, so sanitised depth gives the same.
//!
//! Colour comes as the frame's RGB bytes, 3 per pixel, in little-endian `u32` words
//! ([`pack_rgb`]: the bytes as the host uploads them, plus one padding word), so pixel
//! `i` starts at byte `3 i`: word `j = 3 i / 4`, shift `s = 8 (3 i % 4)`, and its bits
//! are `words[j] >> s | words[j + 1] << (32 - s)` (the second word only when `s > 0`;
//! both sides read it always, hence the padding); then `r | g << 8 | b << 16` as before.

use crate::bricks::{local_coords, BRICK_VOXELS};
use crate::tsdf::TsdfParams;
use crate::Pose;

/// An RGB byte image as the pass reads it: its bytes in little-endian u32 words (zero
/// padded to a whole word), plus one zero word that [`rgb_at`] may read past the end.
pub fn pack_rgb(rgb: &[u8]) -> Vec<u32> {
    let mut words = vec![0u32; rgb_words(rgb.len())];
    bytemuck::cast_slice_mut::<u32, u8>(&mut words)[..rgb.len()].copy_from_slice(rgb);
    words.iter_mut().for_each(|w| *w = u32::from_le(*w));
    words
}

/// Words of [`pack_rgb`] for `bytes` bytes of RGB.
pub fn rgb_words(bytes: usize) -> usize {
    bytes.div_ceil(4) + 1
}

/// Pixel `i` of [`pack_rgb`] words, `r | g << 8 | b << 16` (the shader's `rgb_at`).
#[inline]
pub fn rgb_at(words: &[u32], i: usize) -> u32 {
    let j = 3 * i / 4;
    let s = (3 * i % 4) as u32 * 8;
    let lo = words[j] >> s;
    let hi = words[j + 1];
    let v = if s == 0 { lo } else { lo | hi << (32 - s) };
    v & 0xFF_FFFF
}

/// Fuse one frame into the voxels of the `active` bricks (table entries from
/// `tsdf_allocate`). `depth` raw or sanitised (see the module comment); `color` is [`pack_rgb`] of the
/// colour image (may be empty when the colour size in `p` is 0 x 0).
#[allow(clippy::too_many_arguments)]
pub fn tsdf_integrate(
    p: &TsdfParams,
    depth: &[f32],
    color: &[u32],
    table: &[u32],
    coords: &[[i32; 4]],
    active: &[u32],
    tsdf: &mut [f32],
    weight: &mut [f32],
    rgbw: &mut [[f32; 4]],
) {
    let voxel = p.voxel[0];
    let brick = p.voxel[2];
    let [trunc, depth_min, depth_max, w_max] = p.tsdf;
    let [fx, fy, cx, cy] = p.depth_intrinsics;
    let [cfx, cfy, ccx, ccy] = p.color_intrinsics;
    let [width, height, cwidth, cheight] = p.image;
    for &entry in active {
        let slot = table[2 * entry as usize + 1] as usize;
        let b = coords[slot];
        let base = [b[0] as f32 * brick, b[1] as f32 * brick, b[2] as f32 * brick];
        for local in 0..BRICK_VOXELS {
            let l = local_coords(local);
            let centre = [
                base[0] + (l[0] as f32 + 0.5) * voxel,
                base[1] + (l[1] as f32 + 0.5) * voxel,
                base[2] + (l[2] as f32 + 0.5) * voxel,
            ];
            let c = Pose::apply_rows(&p.camera_from_scene, centre);
            let z = c[2];
            if !(z >= depth_min) {
                continue;
            }
            let px = (fx * c[0] / z + cx + 0.5).floor();
            let py = (fy * c[1] / z + cy + 0.5).floor();
            if !(px >= 0.0 && px < width as f32 && py >= 0.0 && py < height as f32) {
                continue;
            }
            let d = depth[py as usize * width as usize + px as usize];
            if !(d > 0.0 && d <= depth_max) {
                continue;
            }
            let sdf = d - z;
            if sdf < -trunc {
                continue;
            }
            let obs = (sdf / trunc).min(1.0);
            let v = slot * BRICK_VOXELS + local;
            let w = weight[v];
            tsdf[v] = (w * tsdf[v] + obs) / (w + 1.0);
            weight[v] = (w + 1.0).min(w_max);

            // Colour registered to depth (`TsdfParams::sampling[3]`): the colour pixel is
            // the depth pixel, which the general path computes exactly for identity
            // extrinsics and the same intrinsics and size.
            let ci = if p.sampling[3] != 0 {
                py as usize * width as usize + px as usize
            } else {
                let k = Pose::apply_rows(&p.color_from_depth, c);
                if !(k[2] > 0.0) {
                    continue;
                }
                let qx = (cfx * k[0] / k[2] + ccx + 0.5).floor();
                let qy = (cfy * k[1] / k[2] + ccy + 0.5).floor();
                if !(qx >= 0.0 && qx < cwidth as f32 && qy >= 0.0 && qy < cheight as f32) {
                    continue;
                }
                qy as usize * cwidth as usize + qx as usize
            };
            let rgb = rgb_at(color, ci);
            let sample = [(rgb & 0xFF) as f32, ((rgb >> 8) & 0xFF) as f32, ((rgb >> 16) & 0xFF) as f32];
            let cur = rgbw[v];
            let wc = cur[3];
            rgbw[v] = [
                (wc * cur[0] + sample[0]) / (wc + 1.0),
                (wc * cur[1] + sample[1]) / (wc + 1.0),
                (wc * cur[2] + sample[2]) / (wc + 1.0),
                (wc + 1.0).min(w_max),
            ];
        }
    }
}
