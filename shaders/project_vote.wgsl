// Pass of fusion mode project-vote, per voxel, in place of splat + lift (CPU twin:
// memocc_core::cpu::project_vote): the seed pipeline's labelling. The voxel centre is
// projected into the depth image; where the measured depth d lies within mu of its depth
// z (|d - z| <= mu) the pixel's label (or its class probabilities) is this frame's vote,
// where the voxel lies more than mu in front of d it is a vote for free; elsewhere it is
// unseen. Written as lift writes: x (C planes), v, w = 1, so fuse and decode run vote's
// histogram and argmax (ties to the lower id) on it.

@group(0) @binding(1) var depth_image: texture_storage_2d<r32float, read>; // sanitised depth
@group(0) @binding(2) var label_image: texture_storage_2d<r32uint, read>; // label ids
@group(0) @binding(3) var<storage, read> values: array<f32>;
@group(0) @binding(5) var<storage, read_write> obs: array<f32>;
@group(0) @binding(6) var<storage, read> lists: array<u32>; // the brick pool's slot table

fn depth_at(pixel: u32) -> f32 {
    return textureLoad(depth_image, pixel_texel(pixel)).x;
}

fn label_at(pixel: u32) -> u32 {
    return textureLoad(label_image, pixel_texel(pixel)).x;
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let voxel = thread_index(wg, num_wg, local);
    let n = voxel_count();
    if (voxel >= n) {
        return;
    }
    let c = channel_count();
    for (var ch = 0u; ch <= c + 1u; ch++) {
        obs[ch * n + voxel] = 0.0;
    }
    // Over the allocated bricks (the frame's active bricks have slots).
    let slot = voxel / BRICK_VOXELS;
    if (slot >= lists[LISTS_SLOT_COUNT]) {
        return;
    }
    let at = brick_cell(lists[slot_bricks_start() + slot], voxel % BRICK_VOXELS);
    if (any(at >= params.grid_dims.xyz)) {
        return;
    }
    let proj = project_cell(at, true);
    if (proj.pixel < 0) {
        return;
    }
    let pixel = u32(proj.pixel);
    let d = depth_at(pixel);
    if (!(d > 0.0)) {
        return;
    }
    let s = d - proj.z;
    let mu = params.depth.z;
    if (abs(s) <= mu) {
        let classes = params.channels.y;
        if (semantics_kind() == SEM_PROBS) {
            for (var class_index = 0u; class_index < classes; class_index++) {
                obs[(1u + class_index) * n + voxel] = values[pixel * classes + class_index];
            }
        } else {
            obs[label_channel(label_at(pixel)) * n + voxel] = 1.0;
        }
    } else if (s > mu) {
        obs[voxel] = 1.0;
    } else {
        return;
    }
    obs[c * n + voxel] = 1.0;
    obs[(c + 1u) * n + voxel] = 1.0;
}
