// TSDF + colour integration (CPU twin: memocc_core::cpu::tsdf_integrate): one workgroup
// per INTEGRATE_BRICKS bricks of the frame's active list (dispatched indirectly from the
// count the allocation left), eight invocations per brick: invocation `lane` walks the
// 64 voxels (x, y, z) of its brick with (x + y + z) % 8 == lane, one per (x, y). Same
// arithmetic per voxel as the twin (each voxel is updated once per frame, so the order
// of voxels does not matter).
// Shaped for lavapipe, which runs 8 invocations as the lanes of one SIMD instruction
// stream: it pays ~20 ns per invocation even when it does nothing (500 empty bricks of
// 512 invocations took 5-7 ms; of 64, about 1 ms), it runs both sides of every `if` under
// a lane mask (an early return saves nothing), and every storage-buffer access is a loop
// over the lanes with a branch per lane (a texel load is one hardware gather, so the
// frame's depth and colour are textures). Only a loop ends early, once no lane needs
// another iteration. So each invocation first marks, in two 32-bit masks, which of its
// 64 voxels this frame updates (projection and one depth load, without a branch, two
// voxels per iteration), then loops over the marked voxels only (the update with its
// storage accesses): the loop runs as often as the busiest of the brick's 8 lanes needs.
// The diagonal split gives every lane an eighth of any axis-aligned plane of the brick,
// so a floor or a wall is shared evenly (a lane per z plane left a floor's band to one
// or two lanes; 8.85 -> 8.3-8.6 ms at 2 cm on redkitchen). The colour is one word per voxel
// (memocc_core::bricks::blend_color). The layers are read-write storage textures, not
// buffers: lavapipe loads a texel for 8 lanes with one gather, a storage word with a
// loop over the lanes that round-trips each lane through the stack (perf: three such
// loops took a quarter of the pass; 2 cm redkitchen 8.4 -> 7.1 ms). The frame's images
// are read-only storage textures too: a sampled texture's textureLoad takes a mip level
// per lane, and lavapipe looks up that level's size, stride and offset lane by lane
// before its gather (7.35 -> 6.4 ms).

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var depth_image: texture_storage_2d<r32float, read>;  // raw depth
@group(0) @binding(3) var color_image: texture_storage_2d<r32uint, read>;   // r | g << 8 | b << 16
@group(0) @binding(4) var<storage, read> table: array<u32>;
@group(0) @binding(5) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(6) var<storage, read> state: array<u32>;
@group(0) @binding(7) var<storage, read> active_list: array<u32>;
@group(0) @binding(8) var tsdf: texture_storage_2d<r32float, read_write>;
@group(0) @binding(9) var weight: texture_storage_2d<r32float, read_write>;
@group(0) @binding(10) var color: texture_storage_2d<r32uint, read_write>;

const INTEGRATE_BRICKS: u32 = 8u;

// Two entry points: `main` for any frame, `main_registered` for frames whose colour is
// registered to depth (TsdfParams::sampling.w, which the host checks). The compiler
// drops the colour projection from the second; lavapipe would otherwise run it under
// the lane mask for every updated voxel (2 cm redkitchen integration 5.6-6.2 -> 4.6-5.5
// ms). Both give the same values for a registered frame.
@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    integrate(group_index(wg, num_wg), local, false);
}

@compute @workgroup_size(64)
fn main_registered(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
                   @builtin(local_invocation_index) local: u32) {
    integrate(group_index(wg, num_wg), local, true);
}

fn integrate(group: u32, local: u32, registered: bool) {
    let a = group * INTEGRATE_BRICKS + (local >> 3u);
    if (a >= state[STATE_ACTIVE]) {
        return;
    }
    let lane = local & 7u;
    let slot = table[2u * active_list[a] + 1u];
    let b = coords[slot];
    let base = tp.lattice.xyz + vec3<f32>(b.xyz) * tp.voxel.z; // TsdfParams::brick_corner
    // Phase 1: which of this lane's voxels the frame updates (four per iteration: a
    // quarter of the loop's overhead, and four depth gathers in flight).
    // Voxel (x, y, z) in the depth camera: the brick's first voxel plus z, x and y steps
    // along the camera's view of the brick axes (memocc_core::cpu::tsdf_integrate::
    // voxel_steps): three multiply-adds a voxel instead of a full transform.
    let r = tp.camera_from_scene;
    let steps = VoxelSteps(apply_rows(r, brick_voxel_centre(base, 0u)), vec3<f32>(r[0].x, r[1].x, r[2].x) * tp.voxel.x,
                           vec3<f32>(r[0].y, r[1].y, r[2].y) * tp.voxel.x, vec3<f32>(r[0].z, r[1].z, r[2].z) * tp.voxel.x);
    var todo = vec2<u32>(0u);
    for (var xy = 0u; xy < 16u; xy++) {
        let bit = 1u << xy;
        todo.x |= select(0u, bit, depth_sample(voxel_camera(steps, xy, lane)).ok);
        todo.y |= select(0u, bit, depth_sample(voxel_camera(steps, xy + 32u, lane)).ok);
        todo.x |= select(0u, bit << 16u, depth_sample(voxel_camera(steps, xy + 16u, lane)).ok);
        todo.y |= select(0u, bit << 16u, depth_sample(voxel_camera(steps, xy + 48u, lane)).ok);
    }
    // Phase 2: the marked voxels.
    loop {
        if (any(todo != vec2<u32>(0u))) {
            let xy = next_voxel(&todo);
            fuse_voxel(slot * BRICK_VOXELS + xy * 8u + diagonal_z(xy, lane), voxel_camera(steps, xy, lane), registered);
        }
        continuing {
            break if all(todo == vec2<u32>(0u));
        }
    }
}

// The brick's first voxel centre in the depth camera and one voxel step along each brick
// axis.
struct VoxelSteps {
    first: vec3<f32>,
    ax: vec3<f32>,
    ay: vec3<f32>,
    az: vec3<f32>,
}

// z of lane's voxel in column xy = x * 8 + y: (x + y + z) % 8 == lane.
fn diagonal_z(xy: u32, lane: u32) -> u32 {
    return (lane + 16u - (xy >> 3u) - (xy & 7u)) & 7u;
}

// Lane's voxel of column xy in the depth camera: ((first + z az) + x ax) + y ay, the
// twin's order.
fn voxel_camera(s: VoxelSteps, xy: u32, lane: u32) -> vec3<f32> {
    return s.first + f32(diagonal_z(xy, lane)) * s.az + f32(xy >> 3u) * s.ax + f32(xy & 7u) * s.ay;
}

// A voxel centre `c` in the depth camera: its depth pixel, computed without a branch
// (lavapipe runs both sides of every `if`, and loops end only when no lane needs another
// iteration): `ok` holds the twin's tests for an update (in front of depth_min, inside
// the image, valid depth, not more than trunc behind it); the pixel is clamped into the
// image so the load is always in bounds.
struct DepthSample {
    camera: vec3<f32>,
    pixel: vec2<u32>,
    sdf: f32,
    ok: bool,
}

fn depth_sample(c: vec3<f32>) -> DepthSample {
    let z = c.z;
    let k = tp.depth_intrinsics;
    let px = floor(k.x * c.x / z + k.z + 0.5);
    let py = floor(k.y * c.y / z + k.w + 0.5);
    let size = vec2<f32>(tp.image.xy);
    let inside = (z >= tp.tsdf.y) & (px >= 0.0) & (px < size.x) & (py >= 0.0) & (py < size.y);
    let pixel = vec2<u32>(clamp(select(vec2<f32>(0.0), vec2<f32>(px, py), inside), vec2<f32>(0.0), size - 1.0));
    let d = textureLoad(depth_image, pixel).x;
    let sdf = d - z;
    let ok = inside & (d > 0.0) & (d <= tp.tsdf.z) & !(sdf < -tp.tsdf.x);
    return DepthSample(c, pixel, sdf, ok);
}

// The colour pixel of a sample that passed its depth tests; `ok` false where the voxel
// is behind the colour camera or outside its image, or the frame has no colour.
struct ColorPixel {
    pixel: vec2<u32>,
    ok: bool,
}

fn color_pixel(s: DepthSample, registered: bool) -> ColorPixel {
    // Colour registered to depth (`main_registered`): the colour pixel is the depth
    // pixel (the general path below computes exactly that for identity extrinsics and
    // the same intrinsics and size).
    if (registered) {
        return ColorPixel(s.pixel, true);
    }
    let q = apply_rows(tp.color_from_depth, s.camera);
    let ck = tp.color_intrinsics;
    let qx = floor(ck.x * q.x / q.z + ck.z + 0.5);
    let qy = floor(ck.y * q.y / q.z + ck.w + 0.5);
    let size = vec2<f32>(tp.image.zw);
    let ok = (q.z > 0.0) & (qx >= 0.0) & (qx < size.x) & (qy >= 0.0) & (qy < size.y);
    let pixel = vec2<u32>(clamp(select(vec2<f32>(0.0), vec2<f32>(qx, qy), ok), vec2<f32>(0.0), max(size - 1.0, vec2<f32>(0.0))));
    return ColorPixel(pixel, ok);
}

// memocc_core::bricks::blend_color: per channel (n * mean + sample + (n + 1) / 2) / (n + 1),
// rounded down. Computed in f32, not u32: an integer division has no SIMD instruction
// (lavapipe made it three scalar divides per lane). Exact: the numerator is an integer
// below 2^17, the true quotient is a whole number or at least 1 / (n + 1) >= 1 / 256
// away from one, and (numerator + 0.5) * (1 / (n + 1)) is within 1e-4 of its value.
fn blend_color(word: u32, sample: vec3<u32>) -> u32 {
    let n = word >> 24u;
    let numerator = n * (vec3<u32>(word, word >> 8u, word >> 16u) & vec3<u32>(0xFFu)) + sample + (n + 1u) / 2u;
    let mean = vec3<u32>(floor((vec3<f32>(numerator) + 0.5) * (1.0 / f32(n + 1u))));
    let cap = u32(clamp(tp.tsdf.w, 1.0, 255.0));
    return mean.x | (mean.y << 8u) | (mean.z << 16u) | (min(n + 1u, cap) << 24u);
}

// A colour texel's (r, g, b): one r32uint word, not an rgba8uint texel, because lavapipe
// copies a frame into an rgba8uint texture at under half the speed of a 4-byte format.
fn unpack_rgb(word: u32) -> vec3<u32> {
    return vec3<u32>(word, word >> 8u, word >> 16u) & vec3<u32>(0xFFu);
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

// The update of marked voxel `v` (`camera`: its centre in the depth camera): TSDF,
// weight and colour.
fn fuse_voxel(v: u32, camera: vec3<f32>, registered: bool) {
    let s = depth_sample(camera);
    let obs = min(s.sdf / tp.tsdf.x, 1.0);
    let t = layer_texel(v);
    let w = textureLoad(weight, t).x;
    textureStore(tsdf, t, vec4<f32>((w * textureLoad(tsdf, t).x + obs) / (w + 1.0)));
    textureStore(weight, t, vec4<f32>(min(w + 1.0, tp.tsdf.w)));
    let q = color_pixel(s, registered);
    if (q.ok) {
        textureStore(color, t, vec4<u32>(blend_color(textureLoad(color, t).x, unpack_rgb(textureLoad(color_image, q.pixel).x))));
    }
}

fn brick_voxel_centre(base: vec3<f32>, local: u32) -> vec3<f32> {
    let l = vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u);
    return base + (vec3<f32>(l) + 0.5) * tp.voxel.x;
}
