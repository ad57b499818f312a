// TSDF + colour integration (CPU twin: memocc_core::cpu::tsdf_integrate): one workgroup
// per brick of the frame's active list (dispatched indirectly from the count the
// allocation left), one invocation per voxel, same arithmetic in the same order.
// Colour is paged: slot s lives in page s / PAGE_BRICKS (binding limits; see
// memocc_gpu::tsdf), four pages bound at once.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read> rgb: array<u32>;       // r | g << 8 | b << 16
@group(0) @binding(4) var<storage, read> table: array<u32>;
@group(0) @binding(5) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(6) var<storage, read> state: array<u32>;
@group(0) @binding(7) var<storage, read> active_list: array<u32>;
@group(0) @binding(8) var<storage, read_write> tsdf: array<f32>;
@group(0) @binding(9) var<storage, read_write> weight: array<f32>;
@group(0) @binding(10) var<storage, read_write> color0: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read_write> color1: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read_write> color2: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read_write> color3: array<vec4<f32>>;

fn color_load(page: u32, i: u32) -> vec4<f32> {
    switch page {
        case 0u: { return color0[i]; }
        case 1u: { return color1[i]; }
        case 2u: { return color2[i]; }
        default: { return color3[i]; }
    }
}

fn color_store(page: u32, i: u32, c: vec4<f32>) {
    switch page {
        case 0u: { color0[i] = c; }
        case 1u: { color1[i] = c; }
        case 2u: { color2[i] = c; }
        default: { color3[i] = c; }
    }
}

@compute @workgroup_size(512)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let a = group_index(wg, num_wg);
    if (a >= state[STATE_ACTIVE]) {
        return;
    }
    let slot = table[2u * active_list[a] + 1u];
    let b = coords[slot];
    let voxel = tp.voxel.x;
    let brick = tp.voxel.z;
    let base = vec3<f32>(f32(b.x) * brick, f32(b.y) * brick, f32(b.z) * brick);
    let l = vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u);
    let centre = base + (vec3<f32>(l) + 0.5) * voxel;
    let c = apply_rows(tp.camera_from_scene, centre);
    let z = c.z;
    if (!(z >= tp.tsdf.y)) {
        return;
    }
    let k = tp.depth_intrinsics;
    let px = floor(k.x * c.x / z + k.z + 0.5);
    let py = floor(k.y * c.y / z + k.w + 0.5);
    if (!(px >= 0.0 && px < f32(tp.image.x) && py >= 0.0 && py < f32(tp.image.y))) {
        return;
    }
    let d = depth[u32(py) * tp.image.x + u32(px)];
    if (!(d > 0.0)) {
        return;
    }
    let trunc = tp.tsdf.x;
    let sdf = d - z;
    if (sdf < -trunc) {
        return;
    }
    let w_max = tp.tsdf.w;
    let obs = min(sdf / trunc, 1.0);
    let v = slot * BRICK_VOXELS + local;
    let w = weight[v];
    tsdf[v] = (w * tsdf[v] + obs) / (w + 1.0);
    weight[v] = min(w + 1.0, w_max);

    let q = apply_rows(tp.color_from_depth, c);
    if (!(q.z > 0.0)) {
        return;
    }
    let ck = tp.color_intrinsics;
    let qx = floor(ck.x * q.x / q.z + ck.z + 0.5);
    let qy = floor(ck.y * q.y / q.z + ck.w + 0.5);
    if (!(qx >= 0.0 && qx < f32(tp.image.z) && qy >= 0.0 && qy < f32(tp.image.w))) {
        return;
    }
    let packed = rgb[u32(qy) * tp.image.z + u32(qx)];
    let sample = vec3<f32>(f32(packed & 0xFFu), f32((packed >> 8u) & 0xFFu), f32((packed >> 16u) & 0xFFu));
    let page = slot / PAGE_BRICKS;
    let i = (slot % PAGE_BRICKS) * BRICK_VOXELS + local;
    let cur = color_load(page, i);
    let wc = cur.w;
    color_store(page, i, vec4<f32>((wc * cur.xyz + sample) / (wc + 1.0), min(wc + 1.0, w_max)));
}
