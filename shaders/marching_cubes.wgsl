// Marching cubes over the allocated bricks (CPU twin: memocc_core::cpu::marching_cubes),
// shaped for lavapipe, where every per-invocation storage load is a scalarised gather
// (the cost that dominates) and idle SIMD lanes cost as much as busy ones. All passes
// run in one submission, no host round trip before the output is written:
// 1. `neighbours` (per brick x 27): the twin's neighbour_slots, so that every later
//    voxel lookup across a border is one load instead of a hash probe loop.
// 2. `classify` (one invocation per 8-voxel column along z, a workgroup of 64 per brick):
//    each corner's TSDF is loaded once per column (not once per cube that touches it),
//    weights only for cubes whose signs differ; writes every voxel's case (0: emits
//    nothing) and atomicOr's the cut edges into their owner voxels.
// 3. `count` (per column): the column's vertices (popcount of its edge flags) and
//    triangles. 4. `brick_scan` (per brick, 64 columns serially) and 5. `scan` (one
//    invocation, the bricks serially): exclusive offsets in slot, column, z order, the
//    twin's voxel order, so the mesh comes out in the twin's order; `scan` also writes
//    the totals and the indirect dispatch sizes of 7 and 8 (and can be rerun after the
//    host grows the outputs: it reads the brick totals, writes elsewhere).
// 6. `list` (per column): each voxel's global vertex offset, and compact lists of
//    vertex (voxel, axis) and triangle (voxel, i) items, so 7. `emit_vertices` and
//    8. `emit_triangles` run one invocation per output item with no idle lanes. Items past
//    the buffers' capacity are not written; the host sees the totals, grows, reruns.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(4) var<storage, read> tsdf: array<f32>;
@group(0) @binding(5) var<storage, read> weight: array<f32>;
// edge_mask[256], triangle_count[256], triangles[256][16] (edge numbers, EMPTY_KEY ends).
@group(0) @binding(6) var<storage, read> mc_tables: array<u32>;
@group(0) @binding(7) var<storage, read_write> cases_out: array<u32>;
@group(0) @binding(8) var<storage, read> cases: array<u32>;
@group(0) @binding(9) var<storage, read_write> edges: array<atomic<u32>>;
@group(0) @binding(10) var<storage, read> edge_flags: array<u32>; // `edges`, after classify
// x: bricks to mesh, y: vertex capacity, z: triangle capacity.
@group(0) @binding(11) var<storage, read> mc_state: array<u32>;
@group(0) @binding(12) var<storage, read_write> neighbour_out: array<u32>;
@group(0) @binding(13) var<storage, read> neighbour: array<u32>; // 27 slots per brick
// Per column (slot * 64 + x * 8 + y): vertices, triangles; offsets inside the brick
// after brick_scan.
@group(0) @binding(14) var<storage, read_write> column_counts: array<u32>;
@group(0) @binding(15) var<storage, read_write> brick_totals: array<u32>;
@group(0) @binding(34) var<storage, read> brick_counts: array<u32>; // `brick_totals`
@group(0) @binding(35) var<storage, read_write> brick_offsets: array<u32>;
// 0: vertices, 1: triangles, 4..6: vertex dispatch, 8..10: triangle dispatch.
@group(0) @binding(16) var<storage, read_write> totals: array<u32>;
@group(0) @binding(17) var<storage, read> column_offsets: array<u32>; // after brick_scan
@group(0) @binding(18) var<storage, read> offsets: array<u32>; // brick offsets, after scan
@group(0) @binding(19) var<storage, read_write> vertex_offsets_out: array<u32>;
@group(0) @binding(20) var<storage, read> vertex_offsets: array<u32>;
@group(0) @binding(21) var<storage, read_write> vertex_items_out: array<u32>;
@group(0) @binding(22) var<storage, read> vertex_items: array<u32>; // voxel << 2 | axis
@group(0) @binding(23) var<storage, read_write> triangle_items_out: array<u32>;
@group(0) @binding(24) var<storage, read> triangle_items: array<u32>; // voxel << 3 | i
@group(0) @binding(25) var<storage, read> output_totals: array<u32>; // `totals`, after scan
@group(0) @binding(26) var<storage, read> color0: array<vec4<f32>>;
@group(0) @binding(27) var<storage, read> color1: array<vec4<f32>>;
@group(0) @binding(28) var<storage, read> color2: array<vec4<f32>>;
@group(0) @binding(29) var<storage, read> color3: array<vec4<f32>>;
@group(0) @binding(30) var<storage, read_write> positions: array<f32>;
@group(0) @binding(31) var<storage, read_write> normals: array<f32>;
@group(0) @binding(32) var<storage, read_write> colors: array<u32>;
@group(0) @binding(33) var<storage, read_write> triangles: array<u32>;

// EDGE_OWNER of memocc_core::cpu::marching_cubes_tables, 5 bits per edge
// (corner | axis << 3): edges 0..5 in the first word, 6..11 in the second.
const EDGE_OWNERS_LO: u32 = 0u | (9u << 5u) | (3u << 10u) | (8u << 15u) | (4u << 20u) | (13u << 25u);
const EDGE_OWNERS_HI: u32 = 7u | (12u << 5u) | (16u << 10u) | (17u << 15u) | (18u << 20u) | (19u << 25u);

// The brick the current invocation works in (voxel_at looks its neighbours up).
var<private> own_slot: u32;

fn edge_owner(e: u32) -> u32 {
    return (select(EDGE_OWNERS_HI, EDGE_OWNERS_LO, e < 6u) >> (5u * (e % 6u))) & 31u;
}

// Bourke's corner order: CORNERS[i].
fn corner(i: u32) -> vec3<i32> {
    return vec3<i32>(vec3<u32>((i ^ (i >> 1u)) & 1u, (i >> 1u) & 1u, (i >> 2u) & 1u));
}

// memocc_core::bricks::find_slot.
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

// Slot of the brick at offset o (each -1..1) from own_slot's (NO_SLOT: missing).
fn neighbour_slot(o: vec3<i32>) -> u32 {
    let u = vec3<u32>(o + vec3<i32>(1));
    return neighbour[own_slot * 27u + (u.x * 3u + u.y) * 3u + u.z];
}

// Layer index of the voxel at r (relative to own brick's corner, -8..16), or NO_SLOT
// where its brick is missing or beyond the key range (voxel_at of the twin).
fn voxel_at(r: vec3<i32>) -> u32 {
    let slot = neighbour_slot(r >> vec3<u32>(3u));
    if (slot == NO_SLOT) {
        return NO_SLOT;
    }
    let l = vec3<u32>(r & vec3<i32>(7));
    return slot * BRICK_VOXELS + (l.x * 8u + l.y) * 8u + l.z;
}

fn local_of(local: u32) -> vec3<i32> {
    return vec3<i32>(vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u));
}

// neighbour_slots of the twin, one invocation per (brick, neighbour).
@compute @workgroup_size(WG)
fn neighbours(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
              @builtin(local_invocation_index) local: u32) {
    let i = thread_index(wg, num_wg, local);
    if (i >= 27u * mc_state[0]) {
        return;
    }
    let k = i % 27u;
    let d = vec3<i32>(vec3<u32>(k / 9u, (k / 3u) % 3u, k % 3u)) - vec3<i32>(1);
    let key = pack_brick_key(coords[i / 27u].xyz + d, tp.origin.xyz);
    var slot = NO_SLOT;
    if (key != EMPTY_KEY) {
        slot = find_slot(key);
    }
    neighbour_out[i] = slot;
}

// Slots of the four corner columns (dx, dy) of column (x, y): z 0..7 and z = 8.
var<private> col_lo: vec4<u32>;
var<private> col_hi: vec4<u32>;
var<private> col_l: vec4<u32>; // (lx * 8 + ly) * 8 of each corner column in its brick

fn column_setup(x: i32, y: i32) {
    for (var k = 0u; k < 4u; k++) {
        // Corner columns in Bourke's order of corners 0..3: (0,0) (1,0) (1,1) (0,1).
        let d = vec2<i32>(corner(k).xy);
        let s = vec2<i32>(x, y) + d;
        let o = s >> vec2<u32>(3u);
        col_lo[k] = neighbour_slot(vec3<i32>(o, 0));
        col_hi[k] = neighbour_slot(vec3<i32>(o, 1));
        let l = vec2<u32>(s & vec2<i32>(7));
        col_l[k] = (l.x * 8u + l.y) * 8u;
    }
}

// Layer index of corner column k at height z (0..8), NO_SLOT where its brick is missing.
fn column_voxel(k: u32, z: u32) -> u32 {
    let slot = select(col_lo[k], col_hi[k], z == 8u);
    if (slot == NO_SLOT) {
        return NO_SLOT;
    }
    return slot * BRICK_VOXELS + col_l[k] + (z & 7u);
}

// Inside bits (tsdf < 0) of the four corner columns at height z, bit k for column k.
fn plane_signs(z: u32) -> u32 {
    var bits = 0u;
    for (var k = 0u; k < 4u; k++) {
        let v = column_voxel(k, z);
        if (v != NO_SLOT && tsdf[v] < 0.0) {
            bits |= 1u << k;
        }
    }
    return bits;
}

// Whether the four corner voxels at height z exist and were observed.
fn plane_observed(z: u32) -> bool {
    for (var k = 0u; k < 4u; k++) {
        let v = column_voxel(k, z);
        if (v == NO_SLOT) {
            return false;
        }
        if (!(weight[v] > 0.0)) {
            return false;
        }
    }
    return true;
}

@compute @workgroup_size(64)
fn classify(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
            @builtin(local_invocation_index) local: u32) {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return;
    }
    own_slot = slot;
    let x = i32(local >> 3u);
    let y = i32(local & 7u);
    column_setup(x, y);
    let base = slot * BRICK_VOXELS + local * 8u;
    var below = plane_signs(0u);
    for (var z = 0u; z < 8u; z++) {
        let above = plane_signs(z + 1u);
        let c = below | (above << 4u);
        var case_index = 0u;
        // Mixed signs first: weights are loaded only for cubes that could emit.
        if (c != 0u && c != 255u && plane_observed(z) && plane_observed(z + 1u)) {
            case_index = c;
        }
        cases_out[base + z] = case_index;
        if (case_index != 0u) {
            // Cut edges straight from the corner bits (edge_mask of the tables):
            // edges 0..3 and 4..7 join neighbouring corners of a plane, 8..11 the planes.
            let rot_b = (below >> 1u) | ((below & 1u) << 3u);
            let rot_a = (above >> 1u) | ((above & 1u) << 3u);
            let mask = (below ^ rot_b) | ((above ^ rot_a) << 4u) | ((below ^ above) << 8u);
            let l = vec3<i32>(x, y, i32(z));
            for (var e = 0u; e < 12u; e++) {
                if ((mask & (1u << e)) != 0u) {
                    let owner = edge_owner(e);
                    atomicOr(&edges[voxel_at(l + corner(owner & 7u))], 1u << (owner >> 3u));
                }
            }
        }
        below = above;
    }
}

@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
         @builtin(local_invocation_index) local: u32) {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return;
    }
    let base = slot * BRICK_VOXELS + local * 8u;
    var vertices = 0u;
    var tris = 0u;
    for (var z = 0u; z < 8u; z++) {
        vertices += countOneBits(edge_flags[base + z]);
        let c = cases[base + z];
        if (c != 0u) {
            tris += mc_tables[256u + c];
        }
    }
    let col = slot * 64u + local;
    column_counts[2u * col] = vertices;
    column_counts[2u * col + 1u] = tris;
}

@compute @workgroup_size(WG)
fn brick_scan(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
              @builtin(local_invocation_index) local: u32) {
    let slot = thread_index(wg, num_wg, local);
    if (slot >= mc_state[0]) {
        return;
    }
    var vertices = 0u;
    var tris = 0u;
    for (var c = 0u; c < 64u; c++) {
        let i = 2u * (slot * 64u + c);
        let v = column_counts[i];
        let t = column_counts[i + 1u];
        column_counts[i] = vertices;
        column_counts[i + 1u] = tris;
        vertices += v;
        tris += t;
    }
    brick_totals[2u * slot] = vertices;
    brick_totals[2u * slot + 1u] = tris;
}

// Workgroups of WG covering n items, split in 2-D past 65535 (thread_index rebuilds).
fn dispatch_size(n: u32) -> vec2<u32> {
    let groups = (n + WG - 1u) / WG;
    let x = clamp(groups, 1u, 65535u);
    return vec2<u32>(x, (groups + x - 1u) / x);
}

@compute @workgroup_size(1)
fn scan() {
    var vertices = 0u;
    var tris = 0u;
    for (var b = 0u; b < mc_state[0]; b++) {
        let v = brick_counts[2u * b];
        let t = brick_counts[2u * b + 1u];
        brick_offsets[2u * b] = vertices;
        brick_offsets[2u * b + 1u] = tris;
        vertices += v;
        tris += t;
    }
    totals[0] = vertices;
    totals[1] = tris;
    let dv = dispatch_size(min(vertices, mc_state[1]));
    let dt = dispatch_size(min(tris, mc_state[2]));
    totals[4] = dv.x;
    totals[5] = dv.y;
    totals[6] = 1u;
    totals[8] = dt.x;
    totals[9] = dt.y;
    totals[10] = 1u;
}

@compute @workgroup_size(64)
fn list(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return;
    }
    let col = 2u * (slot * 64u + local);
    var next_vertex = offsets[2u * slot] + column_offsets[col];
    var next_tri = offsets[2u * slot + 1u] + column_offsets[col + 1u];
    let base = slot * BRICK_VOXELS + local * 8u;
    for (var z = 0u; z < 8u; z++) {
        let v = base + z;
        let flags = edge_flags[v];
        let c = cases[v];
        if (flags == 0u && c == 0u) {
            continue;
        }
        vertex_offsets_out[v] = next_vertex;
        for (var axis = 0u; axis < 3u; axis++) {
            if ((flags & (1u << axis)) != 0u) {
                if (next_vertex < mc_state[1]) {
                    vertex_items_out[next_vertex] = (v << 2u) | axis;
                }
                next_vertex++;
            }
        }
        if (c != 0u) {
            let n = mc_tables[256u + c];
            for (var i = 0u; i < n; i++) {
                if (next_tri < mc_state[2]) {
                    triangle_items_out[next_tri] = (v << 3u) | i;
                }
                next_tri++;
            }
        }
    }
}

fn observed(r: vec3<i32>) -> vec2<f32> {
    let v = voxel_at(r);
    if (v == NO_SLOT || !(weight[v] > 0.0)) {
        return vec2<f32>(0.0, 0.0);
    }
    return vec2<f32>(tsdf[v], 1.0);
}

fn gradient_axis(r: vec3<i32>, axis: vec3<i32>, f0: f32) -> f32 {
    let u = observed(r + axis);
    let d = observed(r - axis);
    if (u.y > 0.0 && d.y > 0.0) {
        return (u.x - d.x) * 0.5;
    }
    if (u.y > 0.0) {
        return u.x - f0;
    }
    if (d.y > 0.0) {
        return f0 - d.x;
    }
    return 0.0;
}

fn gradient(r: vec3<i32>, f0: f32) -> vec3<f32> {
    return vec3<f32>(gradient_axis(r, vec3<i32>(1, 0, 0), f0), gradient_axis(r, vec3<i32>(0, 1, 0), f0), gradient_axis(r, vec3<i32>(0, 0, 1), f0));
}

fn color_at(v: u32) -> vec4<f32> {
    let slot = v / BRICK_VOXELS;
    let i = (slot % PAGE_BRICKS) * BRICK_VOXELS + v % BRICK_VOXELS;
    switch slot / PAGE_BRICKS {
        case 0u: { return color0[i]; }
        case 1u: { return color1[i]; }
        case 2u: { return color2[i]; }
        default: { return color3[i]; }
    }
}

@compute @workgroup_size(WG)
fn emit_vertices(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
            @builtin(local_invocation_index) local: u32) {
    let next = thread_index(wg, num_wg, local);
    if (next >= min(output_totals[0], mc_state[1])) {
        return;
    }
    let item = vertex_items[next];
    let v = item >> 2u;
    let axis = item & 3u;
    let slot = v / BRICK_VOXELS;
    own_slot = slot;
    let l = local_of(v % BRICK_VOXELS);
    let voxel = tp.voxel.x;
    let brick = tp.voxel.z;
    let b = coords[slot];
    let base = vec3<f32>(f32(b.x) * brick, f32(b.y) * brick, f32(b.z) * brick);
    let step = vec3<i32>(select(vec3<u32>(0u), vec3<u32>(1u), vec3<u32>(0u, 1u, 2u) == vec3<u32>(axis)));
    let rb = l + step;
    let w = voxel_at(rb);
    let fa = tsdf[v];
    let fb = tsdf[w];
    let s = fa / (fa - fb);
    let pos = base + (vec3<f32>(l) + 0.5) * voxel + vec3<f32>(step) * (s * voxel);
    let ga = gradient(l, fa);
    let gb = gradient(rb, fb);
    let g = ga + s * (gb - ga);
    let len = sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
    var normal = vec3<f32>(0.0);
    if (len > 0.0) {
        normal = g / len;
    }
    let ca = color_at(v);
    let cb = color_at(w);
    var c = vec3<f32>(0.0);
    if (ca.w > 0.0 && cb.w > 0.0) {
        c = ca.xyz + s * (cb.xyz - ca.xyz);
    } else if (ca.w > 0.0) {
        c = ca.xyz;
    } else if (cb.w > 0.0) {
        c = cb.xyz;
    }
    let q = vec3<u32>(clamp(floor(c + 0.5), vec3<f32>(0.0), vec3<f32>(255.0)));
    positions[3u * next] = pos.x;
    positions[3u * next + 1u] = pos.y;
    positions[3u * next + 2u] = pos.z;
    normals[3u * next] = normal.x;
    normals[3u * next + 1u] = normal.y;
    normals[3u * next + 2u] = normal.z;
    colors[next] = q.x | (q.y << 8u) | (q.z << 16u);
}

@compute @workgroup_size(WG)
fn emit_triangles(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
                @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t >= min(output_totals[1], mc_state[2])) {
        return;
    }
    let item = triangle_items[t];
    let v = item >> 3u;
    let i = item & 7u;
    own_slot = v / BRICK_VOXELS;
    let l = local_of(v % BRICK_VOXELS);
    let row = 512u + cases[v] * 16u + 3u * i;
    for (var k = 0u; k < 3u; k++) {
        let owner = edge_owner(mc_tables[row + k]);
        let o = voxel_at(l + corner(owner & 7u));
        triangles[3u * t + k] = vertex_offsets[o] + countOneBits(edge_flags[o] & ((1u << (owner >> 3u)) - 1u));
    }
}
