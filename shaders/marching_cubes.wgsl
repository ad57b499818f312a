// Marching cubes over the allocated bricks (CPU twin: memocc_core::cpu::marching_cubes),
// shaped for lavapipe, where every storage access is a loop over the SIMD lanes, one
// iteration per active lane and per component (a vec4 costs four scalars: measured,
// docs/ARCHITECTURE.md section 10), atomics too, and idle lanes cost as much as busy
// ones. So each voxel's TSDF and weight are loaded once, cases and edge flags are
// packed (a byte, a nibble per voxel), and lanes that do not need a load are masked.
// All passes run in one submission, no host round trip before the output is written:
// 1. `neighbours` (per brick x 27): the twin's neighbour_slots, so that every later
//    voxel lookup across a border is one load instead of a hash probe loop.
// 2. `column_bits` (one invocation per 8-voxel column along z, a workgroup of 64 per
//    brick): the column's sign and observed bits, z = 0..8, in one word.
// 3. `classify` (per column): every voxel's case (0: emits nothing) from the words of
//    the four corner columns.
// 4. `count` (per column): each voxel's edge flags, gathered from the cases of the
//    cubes around its edges (no atomics, no clear), and the column's vertex and
//    triangle counts. 5. `brick_scan` (per brick, 64 columns serially) and 6. `scan`
//    (one invocation, the bricks serially): exclusive offsets in slot, column, z order,
//    the twin's voxel order, so the mesh comes out in the twin's order; `scan` also
//    writes the totals and the indirect dispatch sizes of 8 and 9 (and can be rerun
//    after the host grows the outputs: it reads the brick totals, writes elsewhere).
// 7. `list` (per column): each voxel's global vertex offset, and compact lists of
//    vertex (voxel, axis) and triangle (voxel, i) items, so 8. `emit_vertices` and
//    9. `emit_triangles` run one invocation per output item with no idle lanes. Items
//    past the buffers' capacity are not written; the host sees the totals, grows, reruns.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(4) var tsdf_layer: texture_storage_2d<r32float, read>;
@group(0) @binding(5) var weight_layer: texture_storage_2d<r32float, read>;
// edge_mask[256], triangle_count[256], triangles[256][16] (edge numbers, EMPTY_KEY ends).
@group(0) @binding(6) var<storage, read> mc_tables: array<u32>;
// Per column (slot * 64 + x * 8 + y): column_bits' word.
@group(0) @binding(40) var<storage, read_write> bits_out: array<u32>;
@group(0) @binding(41) var<storage, read> bits: array<u32>; // `bits_out`
// Per voxel v: its case, byte v % 4 of word v / 4 (a column's two words as one vec2).
@group(0) @binding(7) var<storage, read_write> cases_out: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read> cases: array<u32>;
@group(0) @binding(38) var<storage, read> cases2: array<vec2<u32>>; // `cases`
// Per voxel v: its edge flags, nibble v % 8 of word v / 8 (one word per column).
@group(0) @binding(9) var<storage, read_write> edges_out: array<u32>;
@group(0) @binding(10) var<storage, read> edge_flags: array<u32>; // `edges_out`, after count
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
@group(0) @binding(26) var color_layer: texture_storage_2d<r32uint, read>; // memocc_core::bricks::TsdfLayers::color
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

// Slots of the bricks at `lo` + (0,0,0), (1,0,0), (0,1,0), (1,1,0) from own_slot's: four
// loads at workgroup-uniform indices; `pick` then chooses per lane without a load.
fn quad(lo: vec3<i32>) -> vec4<u32> {
    return vec4<u32>(neighbour_slot(lo), neighbour_slot(lo + vec3<i32>(1, 0, 0)), neighbour_slot(lo + vec3<i32>(0, 1, 0)), neighbour_slot(lo + vec3<i32>(1, 1, 0)));
}

// The slot of quad `q` at o (each 0 or 1: offset from the quad's `lo`).
fn pick(q: vec4<u32>, o: vec2<i32>) -> u32 {
    return select(select(q.x, q.y, o.x != 0), select(q.z, q.w, o.x != 0), o.y != 0);
}

// Per column: its bits z = 0..8 (z = 8 in the brick above, 0 where that brick is
// missing): inside (tsdf < 0) in bits 0..8, observed (weight > 0) in bits 16..24. Each
// voxel's TSDF and weight are loaded once here; classify then reads a corner column as
// one word.
@compute @workgroup_size(64)
fn column_bits(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
               @builtin(local_invocation_index) local: u32) {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return;
    }
    own_slot = slot;
    let q = slot * BRICK_VOXELS + local * 8u;
    var inside = lane_bits(layer4(tsdf_layer, q) < vec4<f32>(0.0)) | (lane_bits(layer4(tsdf_layer, q + 4u) < vec4<f32>(0.0)) << 4u);
    var seen = lane_bits(layer4(weight_layer, q) > vec4<f32>(0.0)) | (lane_bits(layer4(weight_layer, q + 4u) > vec4<f32>(0.0)) << 4u);
    let above = neighbour_slot(vec3<i32>(0, 0, 1));
    if (above != NO_SLOT) {
        let v = above * BRICK_VOXELS + local * 8u;
        inside |= select(0u, 256u, layer(tsdf_layer, v) < 0.0);
        seen |= select(0u, 256u, layer(weight_layer, v) > 0.0);
    }
    bits_out[slot * 64u + local] = inside | (seen << 16u);
}

// The bits of the column at (x, y) + d (d each 0 or 1; `q`: the quad from own brick), 0
// where its brick is missing.
fn corner_bits(q: vec4<u32>, x: i32, y: i32, d: vec2<i32>) -> u32 {
    let s = vec2<i32>(x, y) + d;
    let slot = pick(q, s >> vec2<u32>(3u));
    if (slot == NO_SLOT) {
        return 0u;
    }
    let l = vec2<u32>(s & vec2<i32>(7));
    return bits[slot * 64u + l.x * 8u + l.y];
}

// Corner columns' bits at height z as a plane's 4 corner bits (corners 0..3).
fn plane_of(m: vec4<u32>, z: u32) -> u32 {
    let b = (m >> vec4<u32>(z)) & vec4<u32>(1u);
    return b.x | (b.y << 1u) | (b.z << 2u) | (b.w << 3u);
}

// The case of the cube at height z from its corner columns' bits (0: emits nothing).
fn case_of(inside: vec4<u32>, seen: vec4<u32>, z: u32) -> u32 {
    let c = plane_of(inside, z) | (plane_of(inside, z + 1u) << 4u);
    let observed = (plane_of(seen, z) & plane_of(seen, z + 1u)) == 15u;
    return select(0u, c, c != 0u && c != 255u && observed);
}

// The cases of heights z0..z0+3, a byte each.
fn four_cases(inside: vec4<u32>, seen: vec4<u32>, z0: u32) -> u32 {
    return case_of(inside, seen, z0) | (case_of(inside, seen, z0 + 1u) << 8u) | (case_of(inside, seen, z0 + 2u) << 16u) | (case_of(inside, seen, z0 + 3u) << 24u);
}

// Per column: its 8 cubes' cases from the four corner columns' bits, as two words of
// four bytes (`cases` word v / 4 holds voxel v's case in byte v % 4).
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
    let q = quad(vec3<i32>(0, 0, 0));
    // Corner columns in Bourke's order of corners 0..3: (0,0) (1,0) (1,1) (0,1).
    let b = vec4<u32>(corner_bits(q, x, y, vec2<i32>(0, 0)), corner_bits(q, x, y, vec2<i32>(1, 0)), corner_bits(q, x, y, vec2<i32>(1, 1)), corner_bits(q, x, y, vec2<i32>(0, 1)));
    let inside = b & vec4<u32>(0x1FFu);
    let seen = b >> vec4<u32>(16u);
    cases_out[slot * 64u + local] = vec2<u32>(four_cases(inside, seen, 0u), four_cases(inside, seen, 4u));
}

// Cases of the column at (x, y) + d (d each -1 or 0): z = 0..7 as two words of bytes,
// z = -1 (in the brick below) apart; 0 where a brick is missing (it emits nothing).
struct ColumnCases {
    lo: u32,
    hi: u32,
    below: u32,
}

fn column_cases(x: i32, y: i32, d: vec2<i32>, own_quad: vec4<u32>, under_quad: vec4<u32>) -> ColumnCases {
    let s = vec2<i32>(x, y) + d;
    let o = (s >> vec2<u32>(3u)) + vec2<i32>(1); // the quads start at -1
    let l = vec2<u32>(s & vec2<i32>(7));
    let column = l.x * 8u + l.y;
    var out = ColumnCases(0u, 0u, 0u);
    let own = pick(own_quad, o);
    if (own != NO_SLOT) {
        let w = cases2[own * 64u + column];
        out.lo = w.x;
        out.hi = w.y;
    }
    let under = pick(under_quad, o);
    if (under != NO_SLOT) {
        out.below = cases[2u * (under * 64u + column) + 1u] >> 24u;
    }
    return out;
}

fn case_at(c: ColumnCases, z: i32) -> u32 {
    if (z < 0) {
        return c.below;
    }
    let u = u32(z);
    return (select(c.lo, c.hi, u >= 4u) >> (8u * (u & 3u))) & 255u;
}

// Whether case c (0 for a cube that emits nothing) has corners a and b on either side.
fn cut(c: u32, a: u32, b: u32) -> u32 {
    return ((c >> a) ^ (c >> b)) & 1u;
}

// Per column: each voxel's edge flags (x, y, z: bits 0..2 of a nibble; `edge_flags` word
// v / 8 holds voxel v's in nibble v % 8), gathered from the cases of the (up to four)
// emitting cubes around each of its edges (the twin's OR of every emitting cube's cut
// edges into their owners, without atomics), and the column's vertex and triangle
// counts.
@compute @workgroup_size(64)
fn count(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
         @builtin(local_invocation_index) local: u32) {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return;
    }
    own_slot = slot;
    let x = i32(local >> 3u);
    let y = i32(local & 7u);
    let own_quad = quad(vec3<i32>(-1, -1, 0));
    let under_quad = quad(vec3<i32>(-1, -1, -1));
    let c00 = column_cases(x, y, vec2<i32>(0, 0), own_quad, under_quad);
    let cm0 = column_cases(x, y, vec2<i32>(-1, 0), own_quad, under_quad);
    let c0m = column_cases(x, y, vec2<i32>(0, -1), own_quad, under_quad);
    let cmm = column_cases(x, y, vec2<i32>(-1, -1), own_quad, under_quad);
    let col = slot * 64u + local;
    var edges = 0u;
    var vertices = 0u;
    var tris = 0u;
    // No emitting cube around the column (most columns): zeros without the loop.
    let any_case = c00.lo | c00.hi | cm0.lo | cm0.hi | c0m.lo | c0m.hi | cmm.lo | cmm.hi | c00.below | cm0.below | c0m.below;
    if (any_case != 0u) {
        for (var z = 0; z < 8; z++) {
            let a = case_at(c00, z);
            let a_down = case_at(c00, z - 1);
            let m0 = case_at(cm0, z);
            let m0_down = case_at(cm0, z - 1);
            let zm = case_at(c0m, z);
            let zm_down = case_at(c0m, z - 1);
            let mm = case_at(cmm, z);
            // Edge numbers of EDGE_CORNERS: the edge along +x from this voxel is edge 0 of
            // its own cube, 2 of the cube at -y, 4 of the cube below, 6 of the one at -y, -z.
            let fx = cut(a, 0u, 1u) | cut(zm, 3u, 2u) | cut(a_down, 4u, 5u) | cut(zm_down, 7u, 6u);
            let fy = cut(a, 0u, 3u) | cut(m0, 1u, 2u) | cut(a_down, 4u, 7u) | cut(m0_down, 5u, 6u);
            let fz = cut(a, 0u, 4u) | cut(m0, 1u, 5u) | cut(zm, 3u, 7u) | cut(mm, 2u, 6u);
            let f = fx | (fy << 1u) | (fz << 2u);
            edges |= f << (4u * u32(z));
            vertices += countOneBits(f);
            if (a != 0u) {
                tris += mc_tables[256u + a];
            }
        }
    }
    edges_out[col] = edges;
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
    let base = slot * BRICK_VOXELS + local * 8u;
    let f = edge_flags[slot * 64u + local];
    let cs = cases2[slot * 64u + local];
    // Most columns hold no vertex and no triangle: out before the divergent loop.
    if ((f | cs.x | cs.y) == 0u) {
        return;
    }
    let col = 2u * (slot * 64u + local);
    var next_vertex = offsets[2u * slot] + column_offsets[col];
    var next_tri = offsets[2u * slot + 1u] + column_offsets[col + 1u];
    for (var z = 0u; z < 8u; z++) {
        let v = base + z;
        let flags = (f >> (4u * z)) & 7u;
        let c = (select(cs.x, cs.y, z >= 4u) >> (8u * (z & 3u))) & 255u;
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
    if (v == NO_SLOT || !(layer(weight_layer, v) > 0.0)) {
        return vec2<f32>(0.0, 0.0);
    }
    return vec2<f32>(layer(tsdf_layer, v), 1.0);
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
    let base = tp.lattice.xyz + vec3<f32>(coords[slot].xyz) * tp.voxel.z; // TsdfParams::brick_corner
    let step = vec3<i32>(select(vec3<u32>(0u), vec3<u32>(1u), vec3<u32>(0u, 1u, 2u) == vec3<u32>(axis)));
    let rb = l + step;
    let w = voxel_at(rb);
    let fa = layer(tsdf_layer, v);
    let fb = layer(tsdf_layer, w);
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
    let ca = unpack_color(textureLoad(color_layer, layer_texel(v)).x);
    let cb = unpack_color(textureLoad(color_layer, layer_texel(w)).x);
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
    let row = 512u + ((cases[v >> 2u] >> (8u * (v & 3u))) & 255u) * 16u + 3u * i;
    for (var k = 0u; k < 3u; k++) {
        let owner = edge_owner(mc_tables[row + k]);
        let o = voxel_at(l + corner(owner & 7u));
        let flags = edge_flags[o >> 3u] >> (4u * (o & 7u));
        triangles[3u * t + k] = vertex_offsets[o] + countOneBits(flags & ((1u << (owner >> 3u)) - 1u));
    }
}
