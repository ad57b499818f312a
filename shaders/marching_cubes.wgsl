// Marching cubes over the allocated bricks (CPU twin: memocc_core::cpu::marching_cubes),
// in the twin's three passes, each with one workgroup per brick (slot):
// 1. `classify` (per voxel): the cube case (0: emits nothing) and atomicOr of the edge
//    flags into each cut edge's owner voxel (which may sit in a neighbour brick).
// 2. `count` (one thread per brick, serial over its 512 voxels): the voxel's vertex and
//    triangle offsets inside its brick, packed into `cases` next to the case
//    (case | vertex offset << 8 | triangle offset << 20: at most 1536 and 2560), and
//    the brick's totals, which the host scans into brick offsets (a few thousand words).
// 3. `emit` (per voxel): vertices and triangles at brick offset + voxel offset.
// Corners in the next brick are found through the hash: neighbour slots are
// looked up only by the voxels that reach across the border.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(4) var<storage, read> tsdf: array<f32>;
@group(0) @binding(5) var<storage, read> weight: array<f32>;
// edge_mask[256], triangle_count[256], triangles[256][16] (edge numbers, EMPTY_KEY ends).
@group(0) @binding(6) var<storage, read> mc_tables: array<u32>;
@group(0) @binding(7) var<storage, read_write> cases: array<u32>;
@group(0) @binding(8) var<storage, read_write> edges: array<atomic<u32>>;
@group(0) @binding(9) var<storage, read> edge_flags: array<u32>; // `edges`, after classify
@group(0) @binding(10) var<storage, read_write> brick_totals: array<u32>;
@group(0) @binding(11) var<storage, read> brick_offsets: array<u32>;
@group(0) @binding(12) var<storage, read> color0: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read> color1: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read> color2: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read> color3: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> positions: array<f32>;
@group(0) @binding(17) var<storage, read_write> normals: array<f32>;
@group(0) @binding(18) var<storage, read_write> colors: array<u32>;
@group(0) @binding(19) var<storage, read_write> triangles: array<u32>;
@group(0) @binding(20) var<storage, read> mc_state: array<u32>; // x: bricks to mesh

// EDGE_OWNER of memocc_core::cpu::marching_cubes_tables, 5 bits per edge
// (corner | axis << 3): edges 0..5 in the first word, 6..11 in the second.
const EDGE_OWNERS_LO: u32 = 0u | (9u << 5u) | (3u << 10u) | (8u << 15u) | (4u << 20u) | (13u << 25u);
const EDGE_OWNERS_HI: u32 = 7u | (12u << 5u) | (16u << 10u) | (17u << 15u) | (18u << 20u) | (19u << 25u);

// The brick of this workgroup. Neighbour slots are looked up when a voxel reaches
// across the border (a third of the voxels), not cached in workgroup memory: a barrier
// turns every invocation of a lavapipe workgroup into a coroutine, which costs far more.
var<private> own_slot: u32;
var<private> own_brick: vec3<i32>;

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

// The slot of this workgroup's brick (setting own_slot / own_brick), or NO_SLOT for a
// workgroup past the last brick.
fn load_brick(wg: vec3<u32>, num_wg: vec3<u32>) -> u32 {
    let slot = group_index(wg, num_wg);
    if (slot >= mc_state[0]) {
        return NO_SLOT;
    }
    own_slot = slot;
    own_brick = coords[slot].xyz;
    return slot;
}

// Layer index of the voxel at r (relative to the brick's corner, -8..16), or NO_SLOT
// where its brick is missing or beyond the key range (neighbour_slots of the twin).
fn voxel_at(r: vec3<i32>) -> u32 {
    let o = r >> vec3<u32>(3u);
    var slot = own_slot;
    if (any(o != vec3<i32>(0))) {
        let key = pack_brick_key(own_brick + o, tp.origin.xyz);
        if (key == EMPTY_KEY) {
            return NO_SLOT;
        }
        slot = find_slot(key);
        if (slot == NO_SLOT) {
            return NO_SLOT;
        }
    }
    let l = vec3<u32>(r & vec3<i32>(7));
    return slot * BRICK_VOXELS + (l.x * 8u + l.y) * 8u + l.z;
}

fn local_of(local: u32) -> vec3<i32> {
    return vec3<i32>(vec3<u32>(local >> 6u, (local >> 3u) & 7u, local & 7u));
}

@compute @workgroup_size(512)
fn classify(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
            @builtin(local_invocation_index) local: u32) {
    let slot = load_brick(wg, num_wg);
    if (slot == NO_SLOT) {
        return;
    }
    let l = local_of(local);
    var case_index = 0u;
    for (var i = 0u; i < 8u; i++) {
        let v = voxel_at(l + corner(i));
        if (v == NO_SLOT) {
            return;
        }
        if (!(weight[v] > 0.0)) {
            return;
        }
        if (tsdf[v] < 0.0) {
            case_index |= 1u << i;
        }
    }
    let mask = mc_tables[case_index];
    if (mask == 0u) {
        return;
    }
    cases[slot * BRICK_VOXELS + local] = case_index;
    for (var e = 0u; e < 12u; e++) {
        if ((mask & (1u << e)) != 0u) {
            let owner = edge_owner(e);
            atomicOr(&edges[voxel_at(l + corner(owner & 7u))], 1u << (owner >> 3u));
        }
    }
}

@compute @workgroup_size(WG)
fn count(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
         @builtin(local_invocation_index) local: u32) {
    let slot = thread_index(wg, num_wg, local);
    if (slot >= mc_state[0]) {
        return;
    }
    var vertices = 0u;
    var tris = 0u;
    for (var i = 0u; i < BRICK_VOXELS; i++) {
        let v = slot * BRICK_VOXELS + i;
        let c = cases[v];
        cases[v] = c | (vertices << 8u) | (tris << 20u);
        vertices += countOneBits(edge_flags[v]);
        tris += mc_tables[256u + c];
    }
    brick_totals[2u * slot] = vertices;
    brick_totals[2u * slot + 1u] = tris;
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

// Global index of the vertex on the edge along `axis` owned by voxel o.
fn vertex_index(o: u32, axis: u32) -> u32 {
    let slot = o / BRICK_VOXELS;
    return brick_offsets[2u * slot] + ((cases[o] >> 8u) & 0xFFFu) + countOneBits(edge_flags[o] & ((1u << axis) - 1u));
}

@compute @workgroup_size(512)
fn emit(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let slot = load_brick(wg, num_wg);
    if (slot == NO_SLOT) {
        return;
    }
    let v = slot * BRICK_VOXELS + local;
    let flags = edge_flags[v];
    let packed = cases[v];
    let case_index = packed & 0xFFu;
    if (flags == 0u && case_index == 0u) {
        return;
    }
    let l = local_of(local);
    let voxel = tp.voxel.x;
    let brick = tp.voxel.z;
    let b = coords[slot];
    let base = vec3<f32>(f32(b.x) * brick, f32(b.y) * brick, f32(b.z) * brick);
    var next = brick_offsets[2u * slot] + ((packed >> 8u) & 0xFFFu);
    for (var axis = 0u; axis < 3u; axis++) {
        if ((flags & (1u << axis)) == 0u) {
            continue;
        }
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
        next++;
    }
    let tri_count = mc_tables[256u + case_index];
    let first = brick_offsets[2u * slot + 1u] + (packed >> 20u);
    for (var i = 0u; i < tri_count; i++) {
        for (var k = 0u; k < 3u; k++) {
            let owner = edge_owner(mc_tables[512u + case_index * 16u + 3u * i + k]);
            let o = voxel_at(l + corner(owner & 7u));
            triangles[3u * (first + i) + k] = vertex_index(o, owner >> 3u);
        }
    }
}
