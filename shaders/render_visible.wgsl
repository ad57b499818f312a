// The occupied voxels that have a face to draw, appended to the instance list of the
// cube pass (render_voxels.wgsl) with the mask of their faces whose neighbour is not
// drawn: only the map's outer shell is rasterised. One thread per voxel id of the pool;
// the instance count is the draw's indirect argument. Twin:
// memocc_core::cpu::render_visible (the same list as a set: the order here is the
// atomics').
//
// `params` carries only the grid (and N); the labels and the lists buffer (its slot
// table, `slot_entry` in the prelude) are the mapper's own, or an upload of a finished
// map laid out the same way.

@group(0) @binding(1) var<storage, read> render: RenderParams;
@group(0) @binding(2) var<storage, read> labels: array<u32>;
@group(0) @binding(3) var<storage, read> lists: array<u32>;
// Per instance: voxel id, face mask.
@group(0) @binding(4) var<storage, read_write> instances: array<vec2<u32>>;
// draw_indirect's arguments: vertices (36), instances, first vertex, first instance.
@group(0) @binding(5) var<storage, read_write> draw_args: array<atomic<u32>, 4>;

// memocc_core::cpu::render_visible::drawn.
fn drawn(label: u32, centre_z: f32) -> bool {
    return label != 0u && label != UNOBSERVED && !(centre_z > render.heights.z);
}

fn drawn_at(c: vec3<i32>) -> bool {
    if (any(c < vec3<i32>(0)) || any(vec3<u32>(c) >= params.grid_dims.xyz)) {
        return false;
    }
    let cell = vec3<u32>(c);
    let id = voxel_id(cell, lists[slot_entry(cell)]);
    if (id == NO_VOXEL) {
        return false;
    }
    return drawn(packed_label(labels[id / 4u], id), voxel_centre(cell).z);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let id = thread_index(wg, num_wg, local);
    let slot = id / BRICK_VOXELS;
    if (slot >= lists[LISTS_SLOT_COUNT]) {
        return; // beyond the slots handed out (the pool's counter)
    }
    let c = brick_cell(lists[slot_bricks_start() + slot], id % BRICK_VOXELS);
    if (any(c >= params.grid_dims.xyz) || !drawn(packed_label(labels[id / 4u], id), voxel_centre(c).z)) {
        return;
    }
    let ci = vec3<i32>(c);
    var mask = 0u;
    let steps = array<vec3<i32>, 6>(vec3<i32>(-1, 0, 0), vec3<i32>(1, 0, 0), vec3<i32>(0, -1, 0), vec3<i32>(0, 1, 0), vec3<i32>(0, 0, -1), vec3<i32>(0, 0, 1));
    for (var f = 0u; f < 6u; f++) {
        if (!drawn_at(ci + steps[f])) {
            mask |= 1u << f;
        }
    }
    if (mask == 0u) {
        return;
    }
    let at = atomicAdd(&draw_args[1], 1u);
    if (at < arrayLength(&instances)) {
        instances[at] = vec2<u32>(id, mask);
    }
}
