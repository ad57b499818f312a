// Bank pass, per (channel, voxel) (CPU twin: memocc_core::cpu::upsample): F_D, the
// trilinear upsampling of a token back to the voxel grid with PyTorch's default
// alignment (align_corners=False: voxel i samples s = max((i + 0.5) o / n - 0.5, 0)),
// optionally blended into the warm start h_init = (1 - tau_ret) x_0 + tau_ret F_D(m).

// ResampleParams: shaders/prelude.wgsl.

@group(0) @binding(1) var<uniform> rp: ResampleParams;
@group(0) @binding(2) var<storage, read> token: array<f32>;
@group(0) @binding(3) var<storage, read> blend_src: array<f32>; // observation planes, x first
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

struct AxisSample {
    lo: u32,
    hi: u32,
    w: f32,
}

// cpu::upsample::axis_sample.
fn axis_sample(i: u32, scale: f32, cells: u32) -> AxisSample {
    let s = max((f32(i) + 0.5) * scale - 0.5, 0.0);
    let lo = min(u32(floor(s)), cells - 1u);
    let hi = min(lo + 1u, cells - 1u);
    return AxisSample(lo, hi, s - f32(lo));
}

// a + w (b - a): exact when a == b (cpu::upsample::lerp).
fn lerp(a: f32, b: f32, w: f32) -> f32 {
    return a + w * (b - a);
}

fn token_at(k: u32, x: u32, y: u32, z: u32) -> f32 {
    let o = rp.coarse;
    return token[k * o.w + (x * o.y + y) * o.z + z];
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let n = rp.fine.w;
    if (t >= rp.planes.x * n) {
        return;
    }
    let k = t / n;
    let voxel = t % n;
    let at = fine_coords(rp, voxel);
    if (at.x == 0xFFFFFFFFu) {
        dst[t] = 0.0; // an id past the grid on a cut brick
        return;
    }
    let sx = axis_sample(at.x, rp.scale.x, rp.coarse.x);
    let sy = axis_sample(at.y, rp.scale.y, rp.coarse.y);
    let sz = axis_sample(at.z, rp.scale.z, rp.coarse.z);
    // Along z, then y, then x: the order of the CPU twin.
    let y0 = lerp(lerp(token_at(k, sx.lo, sy.lo, sz.lo), token_at(k, sx.lo, sy.lo, sz.hi), sz.w),
                  lerp(token_at(k, sx.lo, sy.hi, sz.lo), token_at(k, sx.lo, sy.hi, sz.hi), sz.w), sy.w);
    let y1 = lerp(lerp(token_at(k, sx.hi, sy.lo, sz.lo), token_at(k, sx.hi, sy.lo, sz.hi), sz.w),
                  lerp(token_at(k, sx.hi, sy.hi, sz.lo), token_at(k, sx.hi, sy.hi, sz.hi), sz.w), sy.w);
    var value = lerp(y0, y1, sx.w);
    if (rp.planes.w == 1u) {
        let tau = rp.scale.w;
        value = (1.0 - tau) * blend_src[k * n + voxel] + tau * value;
    }
    dst[t] = value;
}
