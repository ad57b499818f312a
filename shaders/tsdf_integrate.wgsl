// TSDF + colour integration (CPU twin: memocc_core::cpu::tsdf_integrate): one workgroup
// per INTEGRATE_BRICKS bricks of the frame's active list (dispatched indirectly from the
// count the allocation left), one invocation per lz plane of a brick: it walks
// the 64 voxels (lx, ly) of its lz plane. Same arithmetic per voxel as the twin (each
// voxel is updated once per frame, so the order of voxels does not matter).
// Shaped for lavapipe, which runs 8 invocations as the lanes of one SIMD instruction
// stream: it pays ~20 ns per invocation even when it does nothing (500 empty bricks of
// 512 invocations took 5-7 ms; of 64, about 1 ms), it runs both sides of every `if` under
// a lane mask (an early return saves nothing), and every storage access whose address
// differs between lanes is a loop over the lanes. Only a loop ends early, once no lane
// needs another iteration. So each invocation first marks, in two 32-bit masks, which
// of its 64 voxels this frame observes (projection and one depth read), then loops over
// the marked voxels only (the full update, rechecked, with its 13 other accesses): the
// loop runs as often as the busiest lane of the 8 needs, about half of 64 on a surface.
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

const INTEGRATE_BRICKS: u32 = 8u;

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let a = group_index(wg, num_wg) * INTEGRATE_BRICKS + (local >> 3u);
    if (a >= state[STATE_ACTIVE]) {
        return;
    }
    let lz = local & 7u;
    let slot = table[2u * active_list[a] + 1u];
    let b = coords[slot];
    let brick = tp.voxel.z;
    let base = vec3<f32>(f32(b.x) * brick, f32(b.y) * brick, f32(b.z) * brick);
    // Phase 1: which voxels of this plane the frame observes (fuse_voxel's tests).
    var todo = vec2<u32>(0u);
    for (var xy = 0u; xy < 64u; xy++) {
        if (observed(brick_voxel_centre(base, xy * 8u + lz))) {
            let bit = 1u << (xy & 31u);
            todo = select(todo | vec2<u32>(bit, 0u), todo | vec2<u32>(0u, bit), xy >= 32u);
        }
    }
    let page = slot / PAGE_BRICKS;
    switch page {
        case 0u: { integrate_plane0(slot, base, lz, todo); }
        case 1u: { integrate_plane1(slot, base, lz, todo); }
        case 2u: { integrate_plane2(slot, base, lz, todo); }
        default: { integrate_plane3(slot, base, lz, todo); }
    }
}

// fuse_voxel's conditions for an update (z, pixel, depth, sdf), without the update.
fn observed(centre: vec3<f32>) -> bool {
    let c = apply_rows(tp.camera_from_scene, centre);
    let z = c.z;
    if (!(z >= tp.tsdf.y)) {
        return false;
    }
    let k = tp.depth_intrinsics;
    let px = floor(k.x * c.x / z + k.z + 0.5);
    let py = floor(k.y * c.y / z + k.w + 0.5);
    if (!(px >= 0.0 && px < f32(tp.image.x) && py >= 0.0 && py < f32(tp.image.y))) {
        return false;
    }
    let d = depth[u32(py) * tp.image.x + u32(px)];
    return d > 0.0 && d <= tp.tsdf.z && !(d - z < -tp.tsdf.x);
}

// The next marked voxel (xy) of `todo`, cleared from it.
fn next_voxel(todo: ptr<function, vec2<u32>>) -> u32 {
    let t = *todo;
    if (t.x != 0u) {
        (*todo).x = t.x & (t.x - 1u);
        return firstTrailingBit(t.x);
    }
    (*todo).y = t.y & (t.y - 1u);
    return 32u + firstTrailingBit(t.y);
}

// The voxel's TSDF and weight update; the colour sample to fuse (w < 0: none).
fn fuse_voxel(v: u32, centre: vec3<f32>) -> vec4<f32> {
    let none = vec4<f32>(-1.0);
    let c = apply_rows(tp.camera_from_scene, centre);
    let z = c.z;
    if (!(z >= tp.tsdf.y)) {
        return none;
    }
    let k = tp.depth_intrinsics;
    let px = floor(k.x * c.x / z + k.z + 0.5);
    let py = floor(k.y * c.y / z + k.w + 0.5);
    if (!(px >= 0.0 && px < f32(tp.image.x) && py >= 0.0 && py < f32(tp.image.y))) {
        return none;
    }
    let d = depth[u32(py) * tp.image.x + u32(px)];
    if (!(d > 0.0 && d <= tp.tsdf.z)) {
        return none;
    }
    let trunc = tp.tsdf.x;
    let sdf = d - z;
    if (sdf < -trunc) {
        return none;
    }
    let w_max = tp.tsdf.w;
    let obs = min(sdf / trunc, 1.0);
    let w = weight[v];
    tsdf[v] = (w * tsdf[v] + obs) / (w + 1.0);
    weight[v] = min(w + 1.0, w_max);

    // Colour registered to depth (TsdfParams::sampling.w): the colour pixel is the depth
    // pixel (the general path below computes exactly that for identity extrinsics and
    // the same intrinsics and size).
    var ci = u32(py) * tp.image.x + u32(px);
    if (tp.sampling.w == 0u) {
        let q = apply_rows(tp.color_from_depth, c);
        if (!(q.z > 0.0)) {
            return none;
        }
        let ck = tp.color_intrinsics;
        let qx = floor(ck.x * q.x / q.z + ck.z + 0.5);
        let qy = floor(ck.y * q.y / q.z + ck.w + 0.5);
        if (!(qx >= 0.0 && qx < f32(tp.image.z) && qy >= 0.0 && qy < f32(tp.image.w))) {
            return none;
        }
        ci = u32(qy) * tp.image.z + u32(qx);
    }
    let packed = rgb[ci];
    return vec4<f32>(f32(packed & 0xFFu), f32((packed >> 8u) & 0xFFu), f32((packed >> 16u) & 0xFFu), 1.0);
}

fn blend(cur: vec4<f32>, sample: vec4<f32>) -> vec4<f32> {
    let wc = cur.w;
    return vec4<f32>((wc * cur.xyz + sample.xyz) / (wc + 1.0), min(wc + 1.0, tp.tsdf.w));
}

fn brick_voxel_centre(base: vec3<f32>, local: u32) -> vec3<f32> {
    let l = vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u);
    return base + (vec3<f32>(l) + 0.5) * tp.voxel.x;
}

// Phase 2, one per colour page (the page switch stays out of the voxel loop: the loops of
// the pages no lane of the SIMD group is on run one masked iteration).
fn integrate_plane0(slot: u32, base: vec3<f32>, lz: u32, marked: vec2<u32>) {
    let i0 = (slot % PAGE_BRICKS) * BRICK_VOXELS;
    var todo = marked;
    loop {
        if (any(todo != vec2<u32>(0u))) {
            let local = next_voxel(&todo) * 8u + lz;
            let s = fuse_voxel(slot * BRICK_VOXELS + local, brick_voxel_centre(base, local));
            if (s.w > 0.0) {
                color0[i0 + local] = blend(color0[i0 + local], s);
            }
        }
        continuing {
            break if all(todo == vec2<u32>(0u));
        }
    }
}

fn integrate_plane1(slot: u32, base: vec3<f32>, lz: u32, marked: vec2<u32>) {
    let i0 = (slot % PAGE_BRICKS) * BRICK_VOXELS;
    var todo = marked;
    loop {
        if (any(todo != vec2<u32>(0u))) {
            let local = next_voxel(&todo) * 8u + lz;
            let s = fuse_voxel(slot * BRICK_VOXELS + local, brick_voxel_centre(base, local));
            if (s.w > 0.0) {
                color1[i0 + local] = blend(color1[i0 + local], s);
            }
        }
        continuing {
            break if all(todo == vec2<u32>(0u));
        }
    }
}

fn integrate_plane2(slot: u32, base: vec3<f32>, lz: u32, marked: vec2<u32>) {
    let i0 = (slot % PAGE_BRICKS) * BRICK_VOXELS;
    var todo = marked;
    loop {
        if (any(todo != vec2<u32>(0u))) {
            let local = next_voxel(&todo) * 8u + lz;
            let s = fuse_voxel(slot * BRICK_VOXELS + local, brick_voxel_centre(base, local));
            if (s.w > 0.0) {
                color2[i0 + local] = blend(color2[i0 + local], s);
            }
        }
        continuing {
            break if all(todo == vec2<u32>(0u));
        }
    }
}

fn integrate_plane3(slot: u32, base: vec3<f32>, lz: u32, marked: vec2<u32>) {
    let i0 = (slot % PAGE_BRICKS) * BRICK_VOXELS;
    var todo = marked;
    loop {
        if (any(todo != vec2<u32>(0u))) {
            let local = next_voxel(&todo) * 8u + lz;
            let s = fuse_voxel(slot * BRICK_VOXELS + local, brick_voxel_centre(base, local));
            if (s.w > 0.0) {
                color3[i0 + local] = blend(color3[i0 + local], s);
            }
        }
        continuing {
            break if all(todo == vec2<u32>(0u));
        }
    }
}
