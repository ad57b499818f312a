// Pass 1, per pixel (CPU twin: memocc_core::cpu::splat): back-project each valid depth
// pixel to the scene frame and add one hit to its voxel's counter for the pixel's
// channel. Counters are cleared by the host before every frame.

@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read_write> hits: array<atomic<u32>>;

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let pixel = thread_index(wg, num_wg, local);
    let width = params.image.x;
    if (pixel >= width * params.image.y) {
        return;
    }
    let d = depth[pixel];
    if (!(d > 0.0)) {
        return;
    }
    let k = params.intrinsics;
    let px = f32(pixel % width);
    let py = f32(pixel / width);
    let camera = vec3<f32>((px - k.z) / k.x * d, (py - k.w) / k.y * d, d);
    let voxel = voxel_of_point(apply_rows(params.scene_from_camera, camera));
    if (voxel < 0) {
        return;
    }
    let channel = label_channel(labels[pixel]);
    atomicAdd(&hits[channel * voxel_count() + u32(voxel)], 1u);
}
