// Where the fused TSDF's zero level set crosses the semantic grid (CPU twin:
// memocc_core::cpu::tsdf_surface), over the bricks the frame touched: for each voxel
// and each of its forward edges (+x, +y, +z; the far end in the next brick through the
// hash) with both ends observed and a sign change, the crossing point (marching cubes'
// vertex) counts one crossing on that axis for the semantic voxel containing it; an observed voxel
// with tsdf < 0 that holds a semantic voxel's centre sets that voxel's CENTRE_INSIDE
// (the twin's module comment says why both). Laid out as tsdf_integrate.wgsl and
// dispatched from the same indirect counts: one workgroup per INTEGRATE_BRICKS bricks,
// one invocation per lz plane of a brick walking its 64 voxels. `surface` is cleared by
// the host before the pass; counts are atomic adds, the flag an atomic or.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> active_list: array<u32>;
@group(0) @binding(6) var<storage, read> tsdf: array<f32>;
@group(0) @binding(7) var<storage, read> weight: array<f32>;
@group(0) @binding(8) var<storage, read_write> surface: array<atomic<u32>>;
@group(0) @binding(9) var<storage, read> lists: array<u32>; // the semantic brick pool's slot table

const INTEGRATE_BRICKS: u32 = 8u; // tsdf_integrate.wgsl's, whose indirect counts this pass reuses

// memocc_core::bricks::find_slot (as marching_cubes.wgsl's find_slot).
fn find_slot(key: u32) -> u32 {
    let mask = tp.table.x - 1u;
    let start = hash_brick_key(key) & mask;
    let probes = min(tp.table.w, mask + 1u);
    for (var probe = 0u; probe < probes; probe++) {
        let e = (start + probe) & mask;
        let k = table[2u * e];
        if (k == key) {
            return table[2u * e + 1u];
        }
        if (k == EMPTY_KEY) {
            return NO_SLOT;
        }
    }
    return NO_SLOT;
}

// The twin's next_brick_slot: the brick one step along `axis`.
fn next_brick_slot(b: vec3<i32>, axis: vec3<i32>) -> u32 {
    let key = pack_brick_key(b + axis, tp.origin.xyz);
    if (key == EMPTY_KEY) {
        return NO_SLOT;
    }
    return find_slot(key);
}

// The edge from the voxel at local l of `slot` (TSDF fa) along `axis` (number
// `axis_index`): count a crossing for the semantic voxel of its zero crossing.
fn edge(fa: f32, centre: vec3<f32>, slot: u32, l: vec3<u32>, axis: vec3<u32>, axis_index: u32, next_slot: u32, cache: ptr<function, vec2<u32>>) {
    var m = l + axis;
    var far_slot = slot;
    if (any(m == vec3<u32>(8u))) {
        m = select(m, vec3<u32>(0u), m == vec3<u32>(8u));
        far_slot = next_slot;
    }
    if (far_slot == NO_SLOT) {
        return;
    }
    let w = far_slot * BRICK_VOXELS + (m.x * 8u + m.y) * 8u + m.z;
    // The sign first: lavapipe loads a storage word lane by lane, skipping the lanes
    // that left, and few edges change sign.
    let fb = tsdf[w];
    if ((fa < 0.0) == (fb < 0.0)) {
        return;
    }
    if (!(weight[w] > 0.0)) {
        return;
    }
    let s = fa / (fa - fb);
    let found = semantic_voxel(voxel_cell_of_point(centre + vec3<f32>(axis) * (s * tp.voxel.x)), cache);
    if (found != NO_VOXEL) {
        atomicAdd(&surface[found], 1u << (CROSSING_BITS * axis_index));
    }
}

// The id of the semantic voxel at `cell` (x < 0: outside the grid), NO_VOXEL outside the
// grid or where its brick has no slot. `cache` holds the last (brick index, slot) this
// invocation looked up: a TSDF brick's crossings mostly fall in one semantic brick.
fn semantic_voxel(cell: vec3<i32>, cache: ptr<function, vec2<u32>>) -> u32 {
    if (cell.x < 0) {
        return NO_VOXEL;
    }
    let c = vec3<u32>(cell);
    let brick = brick_index(c / 8u);
    if ((*cache).x != brick) {
        *cache = vec2<u32>(brick, lists[slot_table_start() + brick]);
    }
    return voxel_id(c, (*cache).y);
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let a = group_index(wg, num_wg) * INTEGRATE_BRICKS + (local >> 3u);
    if (a >= state[STATE_ACTIVE]) {
        return;
    }
    let lz = local & 7u;
    let slot = table[2u * active_list[a] + 1u];
    let b = coords[slot].xyz;
    let next = vec3<u32>(next_brick_slot(b, vec3<i32>(1, 0, 0)), next_brick_slot(b, vec3<i32>(0, 1, 0)), next_brick_slot(b, vec3<i32>(0, 0, 1)));
    let base = vec3<f32>(b) * tp.voxel.z;
    var cache = vec2<u32>(0xFFFFFFFFu, NO_SLOT);
    for (var xy = 0u; xy < 64u; xy++) {
        let l = vec3<u32>(xy >> 3u, xy & 7u, lz);
        let v = slot * BRICK_VOXELS + (l.x * 8u + l.y) * 8u + l.z;
        if (!(weight[v] > 0.0)) {
            continue;
        }
        let fa = tsdf[v];
        let centre = base + (vec3<f32>(l) + 0.5) * tp.voxel.x;
        if (fa < 0.0) {
            let cell = voxel_cell_of_point(centre);
            let id = semantic_voxel(cell, &cache);
            if (id != NO_VOXEL && all(vec3<i32>(floor(voxel_centre(vec3<u32>(cell)) * tp.voxel.y)) == 8 * b + vec3<i32>(l))) {
                atomicOr(&surface[id], CENTRE_INSIDE);
            }
        }
        edge(fa, centre, slot, l, vec3<u32>(1u, 0u, 0u), 0u, next.x, &cache);
        edge(fa, centre, slot, l, vec3<u32>(0u, 1u, 0u), 1u, next.y, &cache);
        edge(fa, centre, slot, l, vec3<u32>(0u, 0u, 1u), 2u, next.z, &cache);
    }
}
