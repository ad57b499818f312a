// TSDF brick allocation (CPU twin: memocc_core::cpu::tsdf_allocate), one invocation per
// ALLOCATE_PIXELS sampled depth pixels (every tp.sampling.x-th pixel in x and y; samples
// row-major, sample (sx, sy) at pixel (sx, sy) * stride): walk the truncation band of
// each sample's ray over the brick grid (3D DDA), insert every brick into the hash
// table, and append each table entry this frame touches for the first time to the
// active list (stamp dedupe). Overflows only raise flags: the host grows table or pool
// and reruns the pass, which is idempotent.
// Also: `finish` (one thread) turns the active count into the integration's indirect
// dispatch, and `rebuild_coords` (per table entry) rewrites coords after the pool grew.
//
// Shape: lavapipe runs both sides of every branch for all 8 lanes (only a loop stops
// early, when no lane goes on), so code inside the per-sample walk is paid by every
// sample. The walk therefore only gathers the invocation's distinct bricks into a set
// of CELL_SET keys; the costly insert runs after it, once per distinct brick (a loop of
// as many rounds as the lane with the most), and most of those find their brick in
// `recent_bricks` with one texel load.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var depth_image: texture_storage_2d<r32float, read>; // raw depth
@group(0) @binding(3) var<storage, read_write> table: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> stamps: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> coords: array<vec4<i32>>;
@group(0) @binding(6) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> active_list: array<u32>;
@group(0) @binding(8) var<storage, read_write> indirect: array<u32>;
// A filter before the hash table: texel (h & 0xFFFF) of a brick key's hash h (RECENT_ROWS
// rows of LAYER_WIDTH texels) holds (h & 0xFFFF0000) | tag once this pass inserted and
// stamped that brick (tag: the pass's stamp mod 65535, plus 1; the host makes the image
// anew before a tag repeats). The hash is a bijection, so a match names the brick
// exactly; two lanes writing one texel only cost a later probe. A texel load is a
// gather on lavapipe, where each probe of the table is a loop over the lanes.
@group(0) @binding(9) var recent_bricks: texture_storage_2d<r32uint, read_write>;
const RECENT_ROWS: u32 = 16u; // 65536 texels: the hash's low 16 bits

fn raise(flag: u32) {
    atomicOr(&state[STATE_FLAGS], flag);
}

// Consecutive samples of a row per invocation: their bands cross nearly the same bricks.
const ALLOCATE_PIXELS: u32 = 8u;

// The invocation's distinct brick keys so far (EMPTY_KEY: free), in two vectors and
// selects: lavapipe spills indexed private arrays to memory.
const CELL_SET: u32 = 8u;
var<private> set_low: vec4<u32>;
var<private> set_high: vec4<u32>;
var<private> set_count: u32;
// Cells of the current sample's walk that an earlier round already took.
var<private> walk_skip: u32;

fn set_clear() {
    set_low = vec4<u32>(EMPTY_KEY);
    set_high = vec4<u32>(EMPTY_KEY);
    set_count = 0u;
}

// Add `key`; false when it is new and the set is full.
fn set_add(key: u32) -> bool {
    if (any(set_low == vec4<u32>(key)) || any(set_high == vec4<u32>(key))) {
        return true;
    }
    if (set_count == CELL_SET) {
        return false;
    }
    set_low = select(set_low, vec4<u32>(key), vec4<u32>(set_count) == vec4<u32>(0u, 1u, 2u, 3u));
    set_high = select(set_high, vec4<u32>(key), vec4<u32>(set_count) == vec4<u32>(4u, 5u, 6u, 7u));
    set_count++;
    return true;
}

fn set_key(i: u32) -> u32 {
    let v = select(set_high, set_low, i < 4u);
    let j = i & 3u;
    return select(select(v.w, v.z, j == 2u), select(v.y, v.x, j == 0u), j < 2u);
}

// A brick of the walk: refused when beyond the key range, else into the set. False when
// the set is full (the walk stops; the next round starts again from this cell).
fn visit(cell: vec3<i32>) -> bool {
    let key = pack_brick_key(cell, tp.origin.xyz);
    if (key == EMPTY_KEY) {
        raise(FLAG_OUT_OF_RANGE);
        if (atomicExchange(&state[STATE_REFUSED], 1u) == 0u) {
            atomicStore(&state[STATE_REFUSED + 1u], bitcast<u32>(cell.x));
            atomicStore(&state[STATE_REFUSED + 2u], bitcast<u32>(cell.y));
            atomicStore(&state[STATE_REFUSED + 3u], bitcast<u32>(cell.z));
        }
        return true;
    }
    return set_add(key);
}

// Insert a key of the set unless `recent_bricks` says this pass already did.
fn insert_recent(key: u32) {
    let hash = hash_brick_key(key);
    let index = hash & 0xFFFFu;
    let texel = layer_texel(index);
    let mark = (hash & 0xFFFF0000u) | u32(tp.origin.w);
    if (textureLoad(recent_bricks, texel).x != mark && insert_brick(key, hash)) {
        textureStore(recent_bricks, texel, vec4<u32>(mark));
    }
}

// memocc_core::bricks::BrickIndex::insert_key + the stamp dedupe of tsdf_allocate; true
// when the brick is in the table and stamped.
fn insert_brick(key: u32, hash: u32) -> bool {
    let mask = tp.table.x - 1u;
    let start = hash & mask;
    let probes = min(tp.table.w, mask + 1u);
    var probe = 0u;
    var entry = EMPTY_KEY;
    loop {
        if (probe >= probes) {
            break;
        }
        let e = (start + probe) & mask;
        let k = atomicLoad(&table[2u * e]);
        if (k == key) {
            entry = e;
            break;
        }
        if (k == EMPTY_KEY) {
            let r = atomicCompareExchangeWeak(&table[2u * e], EMPTY_KEY, key);
            if (r.exchanged) {
                let slot = atomicAdd(&state[STATE_COUNT], 1u);
                atomicStore(&table[2u * e + 1u], slot);
                if (slot < tp.table.y) {
                    coords[slot] = vec4<i32>(unpack_brick_key(key, tp.origin.xyz), 0);
                } else {
                    raise(FLAG_POOL_FULL);
                }
                entry = e;
                break;
            }
            if (r.old_value == key) {
                entry = e;
                break;
            }
            // A weak exchange may fail spuriously with the entry still free: retry it.
            if (r.old_value == EMPTY_KEY) {
                continue;
            }
        }
        probe++;
    }
    if (entry == EMPTY_KEY) {
        raise(FLAG_TABLE_FULL);
        return false;
    }
    // A plain load first: nearly every visit finds the entry already stamped, and an
    // uncontended load is far cheaper than a read-modify-write on a shared word.
    if (atomicLoad(&stamps[entry]) != tp.table.z && atomicExchange(&stamps[entry], tp.table.z) != tp.table.z) {
        active_list[atomicAdd(&state[STATE_ACTIVE], 1u)] = entry;
    }
    return true;
}

// The axis whose next boundary comes first, ties to the lower axis.
fn first_axis(t: vec3<f32>) -> u32 {
    var k = 0u;
    var best = t.x;
    if (t.y < best) { k = 1u; best = t.y; }
    if (t.z < best) { k = 2u; }
    return k;
}

// memocc_core::cpu::tsdf_allocate::walk_bricks (1e30 stands for infinity), visiting cells
// from the walk_skip-th on; false when the set filled (walk_skip then names the cell the
// next round starts from). Vectors and selects instead of indexed private arrays, which
// lavapipe spills to memory.
fn walk_bricks(a: vec3<f32>, b: vec3<f32>) -> bool {
    if (!(all(abs(a) < vec3<f32>(1e30)) && all(abs(b) < vec3<f32>(1e30)))) {
        return true;
    }
    var cell = vec3<i32>(floor(a));
    let last = vec3<i32>(floor(b));
    let dir = b - a;
    let up = last > cell;
    let down = last < cell;
    let step = select(select(vec3<i32>(0), vec3<i32>(-1), down), vec3<i32>(1), up);
    let cf = vec3<f32>(cell);
    var t_max = select(select(vec3<f32>(1e30), (cf - a) / dir, down), (cf + 1.0 - a) / dir, up);
    let t_delta = select(select(vec3<f32>(1e30), -1.0 / dir, down), 1.0 / dir, up);
    let span = abs(last - cell);
    let steps = 1u + u32(span.x + span.y + span.z);
    for (var i = 0u; i < steps; i++) {
        if (i >= walk_skip && !visit(cell)) {
            walk_skip = i;
            return false;
        }
        if (i + 1u == steps) {
            break;
        }
        let k = first_axis(t_max);
        if (k == 0u) {
            cell.x += step.x;
            t_max.x = select(t_max.x + t_delta.x, 1e30, cell.x == last.x);
        } else if (k == 1u) {
            cell.y += step.y;
            t_max.y = select(t_max.y + t_delta.y, 1e30, cell.y == last.y);
        } else {
            cell.z += step.z;
            t_max.z = select(t_max.z + t_delta.z, 1e30, cell.z == last.z);
        }
    }
    return true;
}

// One invocation per ALLOCATE_PIXELS samples (the host dispatches samples / ALLOCATE_PIXELS
// rounded up; the last run may cross into the next row, which only costs set entries).
// Large workgroups: lavapipe pays a fixed cost per workgroup that dwarfs a pixel's work.
// Rounds: walk samples into the set until it fills, insert the set; a round that filled
// starts the next at the cell that did not fit (each round takes at least one cell).
const ALLOCATE_WG: u32 = 256u;

@compute @workgroup_size(ALLOCATE_WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let first = (group_index(wg, num_wg) * ALLOCATE_WG + local) * ALLOCATE_PIXELS;
    let end = min(first + ALLOCATE_PIXELS, tp.sampling.y * tp.sampling.z);
    var next = first;
    walk_skip = 0u;
    loop {
        if (next >= end) {
            break;
        }
        set_clear();
        // One division per round, not per sample: lavapipe divides integers lane by lane.
        var sample = vec2<u32>(next % tp.sampling.y, next / tp.sampling.y);
        loop {
            if (next >= end || !allocate_sample(sample * tp.sampling.x)) {
                break;
            }
            next++;
            walk_skip = 0u;
            sample.x += 1u;
            if (sample.x == tp.sampling.y) {
                sample = vec2<u32>(0u, sample.y + 1u);
            }
        }
        for (var i = 0u; i < set_count; i++) {
            insert_recent(set_key(i));
        }
    }
}

// The sample at pixel `pixel`: false when the set filled during its walk.
fn allocate_sample(pixel: vec2<u32>) -> bool {
    // Raw depth: valid when 0 < d <= depth_max (NaN and infinities fail).
    let d = textureLoad(depth_image, pixel).x;
    if (!(d > 0.0 && d <= tp.tsdf.z)) {
        return true;
    }
    let k = tp.depth_intrinsics;
    let px = f32(pixel.x);
    let py = f32(pixel.y);
    let trunc = tp.tsdf.x;
    let near_d = d - trunc;
    let far_d = d + trunc;
    let near = apply_rows(tp.scene_from_camera, back_project(k, px, py, near_d));
    let far = apply_rows(tp.scene_from_camera, back_project(k, px, py, far_d));
    return walk_bricks((near - tp.lattice.xyz) * tp.voxel.w, (far - tp.lattice.xyz) * tp.voxel.w);
}

// One thread: the indirect dispatch of the integration, one workgroup per 8 active bricks
// (split in 2-D past 65535), or none when any flag is up, so a frame that must be rerun
// after growth (or refused) leaves the TSDF untouched.
@compute @workgroup_size(1)
fn finish() {
    // tsdf_integrate.wgsl's INTEGRATE_BRICKS bricks per workgroup.
    let n = (atomicLoad(&state[STATE_ACTIVE]) + 7u) / 8u;
    var x = min(n, 65535u);
    var y = 1u;
    if (x > 0u) {
        y = (n + x - 1u) / x;
    }
    if (atomicLoad(&state[STATE_FLAGS]) != 0u) {
        x = 0u;
    }
    indirect[0] = x;
    indirect[1] = y;
    indirect[2] = 1u;
}

// Per table entry, after the pool grew: the coordinates of every slot (those handed
// out past the old capacity could not record theirs). BrickIndex::grow_pool's loop.
@compute @workgroup_size(WG)
fn rebuild_coords(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
                  @builtin(local_invocation_index) local: u32) {
    let e = thread_index(wg, num_wg, local);
    if (e >= tp.table.x) {
        return;
    }
    let key = atomicLoad(&table[2u * e]);
    let slot = atomicLoad(&table[2u * e + 1u]);
    if (key != EMPTY_KEY && slot < tp.table.y) {
        coords[slot] = vec4<i32>(unpack_brick_key(key, tp.origin.xyz), 0);
    }
}
