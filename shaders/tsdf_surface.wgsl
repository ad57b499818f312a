// Where the fused TSDF's zero level set crosses the semantic grid (CPU twin:
// memocc_core::cpu::tsdf_surface), over the bricks the frame touched: for each voxel
// and each of its forward edges (+x, +y, +z; the far end in the next brick through the
// hash) with both ends observed and a sign change, the crossing point (marching cubes'
// vertex) counts one crossing on that axis for the semantic voxel containing it; an observed voxel
// with tsdf < 0 that touches a semantic voxel's centre sets that voxel's CENTRE_INSIDE
// (the twin's module comment says why both). A crossing the frame sees adds its pixel's
// class evidence to the splat counters and flags the voxel SEEN_CROSSING (splat then
// leaves it out: the twin's tsdf_surface says why). Dispatched from tsdf_integrate's indirect
// counts: one workgroup per INTEGRATE_BRICKS bricks, eight invocations per brick, the
// invocation `lane` taking the brick's columns (x = lane, y) along z: a column's TSDF
// and weights are two vec4 loads each, turned into sign and observed bits, and its
// crossings come from the bits of the column, its +x and +y neighbours and the voxel
// above, by bit operations; only crossings and centres then take a loop iteration
// (lavapipe loads storage lane by lane inside loops, and a loop runs as often as its
// busiest lane: a walk over the 64 voxels of a plane with five loads each cost ~20 ns a
// voxel). `surface` is cleared by the host before the pass; counts are atomic adds, the
// flag an atomic or.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var<storage, read> table: array<u32>;
@group(0) @binding(3) var<storage, read> coords: array<vec4<i32>>;
@group(0) @binding(4) var<storage, read> state: array<u32>;
@group(0) @binding(5) var<storage, read> active_list: array<u32>;
@group(0) @binding(6) var tsdf_layer: texture_storage_2d<r32float, read>;
@group(0) @binding(7) var weight_layer: texture_storage_2d<r32float, read>;
@group(0) @binding(8) var<storage, read_write> surface: array<atomic<u32>>;
@group(0) @binding(9) var<storage, read> lists: array<u32>; // the semantic brick pool's slot table
// The frame's semantics, read at the crossings it sees (splat.wgsl's inputs and counters).
@group(0) @binding(10) var depth_image: texture_storage_2d<r32float, read>; // sanitised depth
@group(0) @binding(11) var label_image: texture_storage_2d<r32uint, read>;
@group(0) @binding(12) var<storage, read> values: array<f32>;
@group(0) @binding(13) var<storage, read_write> hits: array<atomic<u32>>;


fn add(channel: u32, voxel: u32, units: u32) {
    atomicAdd(&hits[channel * voxel_count() + voxel], units);
}

// The twin's Evidence::add: where the frame sees the crossing at `point` (a valid depth
// within one TSDF voxel of its depth), its pixel's evidence as splat.wgsl adds a depth
// point's (memocc_core::cpu::pixel_evidence), plane C only for features; whether it does.
fn add_crossing_evidence(point: vec3<f32>, voxel: u32) -> bool {
    let seen = project_point(point, false);
    if (seen.pixel < 0) {
        return false;
    }
    let pixel = u32(seen.pixel);
    let d = textureLoad(depth_image, pixel_texel(pixel)).x;
    if (!(d > 0.0 && abs(d - seen.z) <= tp.voxel.x)) {
        return false;
    }
    let c = channel_count();
    let classes = params.channels.y;
    let kind = semantics_kind();
    if (kind == SEM_PROBS) {
        var any = false;
        for (var class_index = 0u; class_index < classes; class_index++) {
            let q = quantise_prob(values[pixel * classes + class_index]);
            if (q > 0u) {
                add(1u + class_index, voxel, q);
                any = true;
            }
        }
        if (!any) {
            add(classes + 1u, voxel, HIT_UNIT);
        }
    } else if (kind == SEM_FEATURES) {
        for (var ch = 0u; ch < c; ch++) {
            add(ch, voxel, quantise_feature(values[pixel * c + ch]));
        }
    } else {
        add(label_channel(textureLoad(label_image, pixel_texel(pixel)).x), voxel, HIT_UNIT);
    }
    // Plane C, the weight, keeps counting depth points (splat), but a features mean
    // needs the crossings' count.
    if (kind == SEM_FEATURES) {
        add(c, voxel, HIT_UNIT);
    }
    return true;
}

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

// A column of 8 TSDF voxels along z: values, and sign (tsdf < 0) bits 0..7 with
// observed (weight > 0) bits 16..23; all zero for a missing brick (NO_SLOT).
struct Column {
    lo: vec4<f32>,
    hi: vec4<f32>,
    bits: u32,
}

// Column `column` (x * 8 + y) of the brick in `slot`; only its first voxel (z = 0) when
// `bottom_only` (the voxel above a column of the brick below).
fn load_column(slot: u32, column: u32, bottom_only: bool) -> Column {
    var out = Column(vec4<f32>(0.0), vec4<f32>(0.0), 0u);
    if (slot == NO_SLOT) {
        return out;
    }
    let v = slot * BRICK_VOXELS + column * 8u;
    out.lo = layer4(tsdf_layer, v);
    var seen = lane_bits(layer4(weight_layer, v) > vec4<f32>(0.0));
    if (!bottom_only) {
        out.hi = layer4(tsdf_layer, v + 4u);
        seen |= lane_bits(layer4(weight_layer, v + 4u) > vec4<f32>(0.0)) << 4u;
    }
    out.bits = lane_bits(out.lo < vec4<f32>(0.0)) | (lane_bits(out.hi < vec4<f32>(0.0)) << 4u) | (seen << 16u);
    if (bottom_only) {
        out.bits &= 0x10001u;
    }
    return out;
}

// The centre of voxel l of the brick whose corner is `base` (the twin's arithmetic).
fn voxel_centre_at(base: vec3<f32>, l: vec3<u32>) -> vec3<f32> {
    return base + (vec3<f32>(l) + 0.5) * tp.voxel.x;
}

fn value_at(c: Column, z: u32) -> f32 {
    return select(c.lo[z & 3u], c.hi[z & 3u], z >= 4u);
}

// The edges of column `own` along `axis` (number `axis_index`) whose ends cross zero
// (`cut`: a bit per z; far ends in `far`, or for z = 7 along z in `top`): one crossing
// each for the semantic voxel holding its crossing point.
fn crossings(cut_bits: u32, own: Column, far: Column, top: Column, base: vec3<f32>, xy: vec2<u32>, axis: vec3<f32>, axis_index: u32, cache: ptr<function, vec2<u32>>) {
    var cut = cut_bits;
    while (cut != 0u) {
        let z = firstTrailingBit(cut);
        cut &= cut - 1u;
        let fa = value_at(own, z);
        var fb = value_at(far, z);
        if (axis_index == 2u) {
            fb = select(value_at(own, z + 1u), top.lo.x, z == 7u);
        }
        let s = fa / (fa - fb);
        let centre = voxel_centre_at(base, vec3<u32>(xy, z));
        let point = centre + axis * (s * tp.voxel.x);
        let found = semantic_voxel(voxel_cell_of_point(point), cache);
        if (found != NO_VOXEL) {
            atomicAdd(&surface[found], 1u << (CROSSING_BITS * axis_index));
            if (add_crossing_evidence(point, found)) {
                atomicOr(&surface[found], SEEN_CROSSING);
            }
        }
    }
}

// Along one axis: whether the TSDF voxel centred at p touches the centre of the semantic
// voxel containing p (within TOUCH of its edge: on a lattice anchored at the grid's
// corner that centre lies on a face of TSDF voxels, and each voxel of the face counts),
// inside the grid (voxel_cell_of_point and voxel_centre, per axis).
const TOUCH: f32 = 0.5005; // memocc_core::cpu::tsdf_surface::TOUCH
fn touches_centre(p: f32, axis: u32) -> bool {
    let f = floor((p - params.grid_min[axis]) * params.inv_voxel.x);
    let inside = f >= 0.0 && f < f32(params.grid_dims[axis]);
    let centre = params.grid_min[axis] + (f + 0.5) * params.grid_min.w;
    return inside && abs(centre - p) <= TOUCH * tp.voxel.x;
}

@compute @workgroup_size(64)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let a = group_index(wg, num_wg) * INTEGRATE_BRICKS + (local >> 3u);
    if (a >= state[STATE_ACTIVE]) {
        return;
    }
    let x = local & 7u;
    let slot = table[2u * active_list[a] + 1u];
    let b = coords[slot].xyz;
    let next = vec3<u32>(next_brick_slot(b, vec3<i32>(1, 0, 0)), next_brick_slot(b, vec3<i32>(0, 1, 0)), next_brick_slot(b, vec3<i32>(0, 0, 1)));
    let base = tp.lattice.xyz + vec3<f32>(b) * tp.voxel.z; // TsdfParams::brick_corner
    var cache = vec2<u32>(0xFFFFFFFFu, NO_SLOT);
    // y from 7 down, so that the +y neighbour of column y is the column before it.
    var after = load_column(next.y, x * 8u, false);
    for (var i = 0u; i < 8u; i++) {
        let y = 7u - i;
        let column = x * 8u + y;
        let own = load_column(slot, column, false);
        let beside = load_column(select(slot, next.x, x == 7u), select(column + 8u, y, x == 7u), false);
        let top = load_column(next.z, column, true);
        let sign = own.bits & 0xFFu;
        let seen = (own.bits >> 16u) & 0xFFu;
        let sign9 = sign | ((top.bits & 1u) << 8u);
        let seen9 = seen | ((top.bits >> 8u) & 256u);
        let centre0 = voxel_centre_at(base, vec3<u32>(x, y, 0u));
        crossings((sign ^ beside.bits) & seen & (beside.bits >> 16u) & 0xFFu, own, beside, top, base, vec2<u32>(x, y), vec3<f32>(1.0, 0.0, 0.0), 0u, &cache);
        crossings((sign ^ after.bits) & seen & (after.bits >> 16u) & 0xFFu, own, after, top, base, vec2<u32>(x, y), vec3<f32>(0.0, 1.0, 0.0), 1u, &cache);
        crossings((sign9 ^ (sign9 >> 1u)) & seen9 & (seen9 >> 1u) & 0xFFu, own, own, top, base, vec2<u32>(x, y), vec3<f32>(0.0, 0.0, 1.0), 2u, &cache);
        // Observed voxels behind the surface that hold a semantic voxel's centre.
        if (touches_centre(centre0.x, 0u) && touches_centre(centre0.y, 1u)) {
            var inside = sign & seen;
            while (inside != 0u) {
                let z = firstTrailingBit(inside);
                inside &= inside - 1u;
                let centre = voxel_centre_at(base, vec3<u32>(x, y, z));
                if (touches_centre(centre.z, 2u)) {
                    let id = semantic_voxel(voxel_cell_of_point(centre), &cache);
                    if (id != NO_VOXEL) {
                        atomicOr(&surface[id], CENTRE_INSIDE);
                    }
                }
            }
        }
        after = own;
    }
}
