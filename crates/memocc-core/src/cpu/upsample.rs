//! CPU twin of shaders/upsample.wgsl: `F_D`, trilinear upsampling of a token (C planes
//! over the coarse cell grid) back to the voxel grid, optionally blended with an
//! observation into the warm-start memory `h_init = (1 - tau_ret) x_0 + tau_ret F_D(m)`
//! (docs/ARCHITECTURE.md section 5).
//!
//! Alignment is PyTorch's default, `F.interpolate(m, size=(nx, ny, nz),
//! mode="trilinear", align_corners=False)`: along an axis of o cells and n voxels, voxel
//! i samples the source coordinate `s = max((i + 0.5) * o / n - 0.5, 0)` (cell centres
//! at integer s), between cells `floor(s)` and `min(floor(s) + 1, o - 1)`. Values past
//! the last cell centre repeat the edge, as PyTorch does.

use super::pool::ResampleParams;

/// Where voxel i of an axis samples the cells: (lower cell, upper cell, weight of the
/// upper). `scale` is o / n, computed once on the host so the GPU does no division.
/// Mirrors `axis_sample` in upsample.wgsl.
#[inline]
pub fn axis_sample(i: u32, scale: f32, cells: u32) -> (u32, u32, f32) {
    let s = ((i as f32 + 0.5) * scale - 0.5).max(0.0);
    let lo = (s.floor() as u32).min(cells - 1);
    let hi = (lo + 1).min(cells - 1);
    (lo, hi, s - lo as f32)
}

/// `a + w (b - a)`: exact when a == b, so a constant token upsamples to exactly that
/// constant. Mirrors `lerp` in upsample.wgsl.
#[inline]
pub fn lerp(a: f32, b: f32, w: f32) -> f32 {
    a + w * (b - a)
}

/// Upsample `token` (C x M, channel-major) to C x N voxels. With `blend` (the frame's
/// observation planes, x first, as lift writes them) and `p.planes[3] == 1`, voxel
/// values become `(1 - tau_ret) x + tau_ret up`, tau_ret = `p.scale[3]`.
pub fn upsample(p: &ResampleParams, token: &[f32], blend: Option<&[f32]>) -> Vec<f32> {
    let (n, c) = (p.voxels(), p.channels());
    let mut out = vec![0.0f32; c * n];
    for (t, slot) in out.iter_mut().enumerate() {
        let (k, voxel) = (t / n, t % n);
        let Some(at) = p.fine_coords(voxel) else { continue };
        let up = sample(p, token, k, at);
        *slot = match blend {
            Some(x) if p.planes[3] == 1 => {
                let tau = p.scale[3];
                (1.0 - tau) * x[k * n + voxel] + tau * up
            }
            _ => up,
        };
    }
    out
}

/// The trilinear sample of channel k at one voxel: lerp along z, then y, then x.
/// Mirrors `main` in upsample.wgsl.
fn sample(p: &ResampleParams, token: &[f32], k: usize, [ix, iy, iz]: [u32; 3]) -> f32 {
    let [ox, oy, oz, m] = p.coarse;
    let (x0, x1, wx) = axis_sample(ix, p.scale[0], ox);
    let (y0, y1, wy) = axis_sample(iy, p.scale[1], oy);
    let (z0, z1, wz) = axis_sample(iz, p.scale[2], oz);
    let at = |x: u32, y: u32, z: u32| token[k * m as usize + ((x * oy + y) * oz + z) as usize];
    let along_z = |x: u32, y: u32| lerp(at(x, y, z0), at(x, y, z1), wz);
    let along_y = |x: u32| lerp(along_z(x, y0), along_z(x, y1), wy);
    lerp(along_y(x0), along_y(x1), wx)
}
