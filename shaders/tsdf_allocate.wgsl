// TSDF brick allocation (CPU twin: memocc_core::cpu::tsdf_allocate), one invocation per
// ALLOCATE_PIXELS sampled depth pixels (every tp.sampling.x-th pixel in x and y; samples
// row-major, sample (sx, sy) at pixel (sx, sy) * stride): walk the truncation band of its ray over the brick grid (3D DDA), insert
// every brick into the hash table, and append each table entry this frame touches for
// the first time to the active list (stamp dedupe). Overflows only raise flags: the
// host grows table or pool and reruns the pass, which is idempotent.
// Also: `finish` (one thread) turns the active count into the integration's indirect
// dispatch, and `rebuild_coords` (per table entry) rewrites coords after the pool grew.

@group(0) @binding(1) var<uniform> tp: TsdfParams;
@group(0) @binding(2) var depth_image: texture_storage_2d<r32float, read>; // raw depth
@group(0) @binding(3) var<storage, read_write> table: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> stamps: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> coords: array<vec4<i32>>;
@group(0) @binding(6) var<storage, read_write> state: array<atomic<u32>>;
@group(0) @binding(7) var<storage, read_write> active_list: array<u32>;
@group(0) @binding(8) var<storage, read_write> indirect: array<u32>;

fn raise(flag: u32) {
    atomicOr(&state[STATE_FLAGS], flag);
}

// Pixels per invocation: consecutive pixels of a row, whose bands cross nearly the same
// bricks, so `seen` (the last cells this invocation visited) skips most hash probes and
// atomics. Exact: inserting or stamping a brick twice changes nothing.
const ALLOCATE_PIXELS: u32 = 8u;
const NOT_A_CELL: vec3<i32> = vec3<i32>(2147483647);
var<private> seen0: vec3<i32> = NOT_A_CELL;
var<private> seen1: vec3<i32> = NOT_A_CELL;
var<private> seen2: vec3<i32> = NOT_A_CELL;
var<private> seen3: vec3<i32> = NOT_A_CELL;

fn visit(cell: vec3<i32>) {
    if (all(cell == seen0) || all(cell == seen1) || all(cell == seen2) || all(cell == seen3)) {
        return;
    }
    seen3 = seen2;
    seen2 = seen1;
    seen1 = seen0;
    seen0 = cell;
    insert_brick(cell);
}

// memocc_core::bricks::BrickIndex::insert_key + the stamp dedupe of tsdf_allocate.
fn insert_brick(cell: vec3<i32>) {
    let origin = tp.origin.xyz;
    let key = pack_brick_key(cell, origin);
    if (key == EMPTY_KEY) {
        raise(FLAG_OUT_OF_RANGE);
        if (atomicExchange(&state[STATE_REFUSED], 1u) == 0u) {
            atomicStore(&state[STATE_REFUSED + 1u], bitcast<u32>(cell.x));
            atomicStore(&state[STATE_REFUSED + 2u], bitcast<u32>(cell.y));
            atomicStore(&state[STATE_REFUSED + 3u], bitcast<u32>(cell.z));
        }
        return;
    }
    let mask = tp.table.x - 1u;
    let start = hash_brick_key(key) & mask;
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
                    coords[slot] = vec4<i32>(cell, 0);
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
        return;
    }
    // A plain load first: nearly every visit finds the entry already stamped, and an
    // uncontended load is far cheaper than a read-modify-write on a shared word.
    if (atomicLoad(&stamps[entry]) != tp.table.z && atomicExchange(&stamps[entry], tp.table.z) != tp.table.z) {
        active_list[atomicAdd(&state[STATE_ACTIVE], 1u)] = entry;
    }
}

// The axis whose next boundary comes first, ties to the lower axis.
fn first_axis(t: vec3<f32>) -> u32 {
    var k = 0u;
    var best = t.x;
    if (t.y < best) { k = 1u; best = t.y; }
    if (t.z < best) { k = 2u; }
    return k;
}

// memocc_core::cpu::tsdf_allocate::walk_bricks (1e30 stands for infinity). Vectors and
// selects instead of indexed private arrays, which lavapipe spills to memory.
fn walk_bricks(a: vec3<f32>, b: vec3<f32>) {
    if (!(all(abs(a) < vec3<f32>(1e30)) && all(abs(b) < vec3<f32>(1e30)))) {
        return;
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
        visit(cell);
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
}

// One invocation per ALLOCATE_PIXELS samples (the host dispatches samples / ALLOCATE_PIXELS
// rounded up; the last run may cross into the next row, which only costs cache hits).
// Large workgroups: lavapipe pays a fixed cost per workgroup that dwarfs a pixel's work.
const ALLOCATE_WG: u32 = 256u;

@compute @workgroup_size(ALLOCATE_WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let first = (group_index(wg, num_wg) * ALLOCATE_WG + local) * ALLOCATE_PIXELS;
    let samples = tp.sampling.y * tp.sampling.z;
    for (var i = 0u; i < ALLOCATE_PIXELS; i++) {
        if (first + i < samples) {
            allocate_sample(first + i);
        }
    }
}

fn allocate_sample(sample: u32) {
    let stride = tp.sampling.x;
    let sx = (sample % tp.sampling.y) * stride;
    let sy = (sample / tp.sampling.y) * stride;
    // Raw depth: valid when 0 < d <= depth_max (NaN and infinities fail).
    let d = textureLoad(depth_image, vec2<u32>(sx, sy)).x;
    if (!(d > 0.0 && d <= tp.tsdf.z)) {
        return;
    }
    let k = tp.depth_intrinsics;
    let px = f32(sx);
    let py = f32(sy);
    let trunc = tp.tsdf.x;
    let near_d = d - trunc;
    let far_d = d + trunc;
    let near = apply_rows(tp.scene_from_camera, back_project(k, px, py, near_d));
    let far = apply_rows(tp.scene_from_camera, back_project(k, px, py, far_d));
    walk_bricks(near * tp.voxel.w, far * tp.voxel.w);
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
