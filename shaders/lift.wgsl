// Pass 2, per voxel (CPU twin: memocc_core::cpu::lift): the observation x (C channels),
// visibility v and weight w (depth points behind a surface observation, else 1 where
// seen), written as (C + 2) x N planes: x, then v, then w.
// Depth mode: hits make a surface observation (even where the centre projects off the
// image); else the centre is projected: free when more than mu in front of the
// measured depth, unseen otherwise. Ray mode: the frustum sees its pixel's label.

@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read> hits: array<u32>;
@group(0) @binding(4) var<storage, read_write> obs: array<f32>;

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let voxel = thread_index(wg, num_wg, local);
    let n = voxel_count();
    if (voxel >= n) {
        return;
    }
    let c = channel_count();
    for (var k = 0u; k <= c + 1u; k++) {
        obs[k * n + voxel] = 0.0;
    }
    if (params.image.w != 0u) {
        let proj = project_voxel(voxel, true);
        if (proj.pixel >= 0) {
            obs[label_channel(labels[u32(proj.pixel)]) * n + voxel] = 1.0;
            obs[c * n + voxel] = 1.0;
            obs[(c + 1u) * n + voxel] = 1.0;
        }
        return;
    }
    var total = 0u;
    for (var k = 0u; k < c; k++) {
        total += hits[k * n + voxel];
    }
    if (total > 0u) {
        for (var k = 0u; k < c; k++) {
            obs[k * n + voxel] = f32(hits[k * n + voxel]) / f32(total);
        }
        obs[c * n + voxel] = 1.0;
        obs[(c + 1u) * n + voxel] = f32(total);
        return;
    }
    let proj = project_voxel(voxel, false);
    if (proj.pixel >= 0) {
        let d = depth[u32(proj.pixel)];
        if (d > 0.0 && d - proj.z > params.depth.z) {
            obs[voxel] = 1.0;
            obs[c * n + voxel] = 1.0;
            obs[(c + 1u) * n + voxel] = 1.0;
        }
    }
}
