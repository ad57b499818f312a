//! CPU twin of shaders/tsdf_integrate.wgsl (one invocation per voxel of the frame's
//! active bricks: workgroup = brick, 512 voxels).
//!
//! Per voxel (docs/ARCHITECTURE.md section 4b): the centre `brick * (8 voxel) + (local + 0.5) * voxel`,
//! in the depth camera by [`plane_steps`], is projected with section 2's rounding; a centre closer than
//! `depth_min`, outside the image, or on an invalid depth pixel is skipped, as is one
//! more than `trunc` behind the measured depth (`sdf < -trunc`: occluded, unknown).
//! Otherwise `tsdf_obs = min(1, sdf / trunc)` (so the fused value stays in [-1, 1]),
//! `tsdf = (w * tsdf + tsdf_obs) / (w + 1)`, `w = min(w + 1, w_max)`. Every observation
//! counts 1, as in Open3D's VoxelBlockGrid and KinectFusion. Once `w` reaches the cap the
//! update keeps weighing the new sample 1 / (w_max + 1), so the volume can still follow
//! a scene that changes (nvblox caps its weights for the same reason).
//!
//! Colour: the centre in the depth camera goes through `color_from_depth` (the frame's
//! colour extrinsics, `ColorImage::color_from_depth`; identity where the dataset
//! registers colour to depth, as 7-Scenes is used in practice) and the colour
//! intrinsics. A projection behind the colour camera or outside the colour image (and
//! every voxel of a frame without colour, whose colour size is 0 x 0) leaves the colour
//! untouched while the TSDF is still updated. The colour is a running mean in whole
//! levels with its own count ([`crate::bricks::blend_color`]), capped like the weight.
//!
//! Depth is read raw (the host uploads the frame's depth as it is): a pixel is valid when
//! `0 < d <= depth_max`, which NaN and infinities fail, so sanitised depth gives the same.
//!
//! Colour pixels come as one `u32` per pixel, `r | g << 8 | b << 16` (what a shader
//! reads from an RGBA8 upload), unpacked with shifts so both sides see the same bytes.

use rayon::prelude::*;

use crate::bricks::{blend_color, color_count_cap, local_coords, BRICK_VOXELS};
use crate::tsdf::TsdfParams;
use crate::Pose;

/// Pack an RGB byte image as the pass reads it (one u32 per pixel).
pub fn pack_rgb(rgb: &[u8]) -> Vec<u32> {
    let mut out = vec![0u32; rgb.len() / 3];
    pack_rgb_into(rgb, bytemuck::cast_slice_mut(&mut out));
    out
}

/// [`pack_rgb`] into `out` (4 bytes per pixel, little-endian words; `out` may be longer):
/// four pixels from three words at a time, for the GPU upload's staging memory.
pub fn pack_rgb_into(rgb: &[u8], out: &mut [u8]) {
    let quads = rgb.len() / 12;
    for (src, dst) in rgb.chunks_exact(12).zip(out.chunks_exact_mut(16)) {
        let w = |i: usize| u32::from_le_bytes([src[i], src[i + 1], src[i + 2], src[i + 3]]);
        let (a, b, c) = (w(0), w(4), w(8));
        let p = [a & 0xFF_FFFF, (a >> 24 | b << 8) & 0xFF_FFFF, (b >> 16 | c << 16) & 0xFF_FFFF, c >> 8];
        for (d, v) in dst.chunks_exact_mut(4).zip(p) {
            d.copy_from_slice(&v.to_le_bytes());
        }
    }
    for (src, dst) in rgb[12 * quads..].chunks_exact(3).zip(out[16 * quads..].chunks_exact_mut(4)) {
        dst.copy_from_slice(&(src[0] as u32 | (src[1] as u32) << 8 | (src[2] as u32) << 16).to_le_bytes());
    }
}

/// Fuse one frame into the voxels of the `active` bricks (table entries from
/// `tsdf_allocate`). `depth` raw or sanitised (see the module comment); `color` is [`pack_rgb`] of the
/// colour image (may be empty when the colour size in `p` is 0 x 0). Bricks run in
/// parallel (rayon): each voxel is updated once per frame, so the order does not matter.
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
    rgb_mean: &mut [u32],
) {
    let mut is_active = vec![false; tsdf.len() / BRICK_VOXELS];
    for &entry in active {
        is_active[table[2 * entry as usize + 1] as usize] = true;
    }
    let bricks = tsdf.par_chunks_mut(BRICK_VOXELS).zip(weight.par_chunks_mut(BRICK_VOXELS)).zip(rgb_mean.par_chunks_mut(BRICK_VOXELS));
    bricks.enumerate().filter(|(slot, _)| is_active[*slot]).for_each(|(slot, ((tsdf, weight), rgb_mean))| {
        integrate_brick(p, depth, color, coords[slot], tsdf, weight, rgb_mean);
    });
}

/// One brick at `b` (its 512 voxels of each layer), as the shader's eight invocations of
/// it. The brick's voxels in the depth camera, as the shader computes them: voxel
/// (x, y, z) is `((first + z * az) + x * ax) + y * ay`, where `first` is voxel (0, 0, 0)
/// through `camera_from_scene` and `ax`, `ay`, `az` are the camera's view of one voxel
/// step along the brick's axes (three multiply-adds a voxel, not a full transform).
fn voxel_steps(p: &TsdfParams, base: [f32; 3]) -> ([f32; 3], [[f32; 3]; 3]) {
    let voxel = p.voxel[0];
    let r = &p.camera_from_scene;
    let first = Pose::apply_rows(r, base.map(|c| c + 0.5 * voxel));
    let column = |j: usize| [r[0][j] * voxel, r[1][j] * voxel, r[2][j] * voxel];
    (first, [column(0), column(1), column(2)])
}

fn integrate_brick(p: &TsdfParams, depth: &[f32], color: &[u32], b: [i32; 4], tsdf: &mut [f32], weight: &mut [f32], rgb_mean: &mut [u32]) {
    let [trunc, depth_min, depth_max, w_max] = p.tsdf;
    let [fx, fy, cx, cy] = p.depth_intrinsics;
    let [cfx, cfy, ccx, ccy] = p.color_intrinsics;
    let [width, height, cwidth, cheight] = p.image;
    let color_cap = color_count_cap(w_max);
    let base = p.brick_corner(b);
    let (first, [ax, ay, az]) = voxel_steps(p, base);
    for v in 0..BRICK_VOXELS {
        let [x, y, z] = local_coords(v).map(|c| c as f32);
        let c: [f32; 3] = std::array::from_fn(|i| first[i] + z * az[i] + x * ax[i] + y * ay[i]);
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
        let rgb = color[ci];
        rgb_mean[v] = blend_color(rgb_mean[v], [rgb & 0xFF, (rgb >> 8) & 0xFF, (rgb >> 16) & 0xFF], color_cap);
    }
}
