// The bricks of the semantic grid that a frame can see (CPU twin:
// memocc_core::cpu::active_bricks, whose module comment gives the rule), so lift, gates,
// fuse and decode run over their voxels only, dispatched indirectly from the counts left
// here. Entry points, recorded in one compute pass in this order:
//   tiles_of_depth  per TILE x TILE block of the depth image: its farthest valid depth;
//   mark   per brick of the grid: may the frame see a voxel of it? (thread 0 also
//          keeps the previous active count and zeroes the counts for `list`);
//   (decode.wgsl's settle, over the previous frame's bricks this frame does not mark)
//   reset  over the previous frame's active bricks (its lists are still here): zero the
//          splat counters where it left points, and v;
//   list   per brick: append the marked ones to the active list, the ones with a marked
//          brick among their 27 to the dilated list (the gates' 1x1x1 layer), and
//          mark those dilated (marks, second half);
//   allocate one workgroup: slots for the dilated bricks that have none, in brick order
//          (memocc_core::brick_slots::SlotTable::allocate);
//   finish one invocation: the indirect dispatch arguments of both lists.
// `lists` layout (memocc_core::cpu::active_bricks::lists): LISTS_* in prelude.wgsl.

@group(0) @binding(1) var<storage, read_write> lists: array<atomic<u32>>;
@group(0) @binding(2) var<storage, read_write> marks: array<u32>;
@group(0) @binding(3) var<storage, read_write> hits: array<u32>;
@group(0) @binding(4) var<storage, read_write> obs: array<f32>;
// The same lists buffer, read-only for `reset`, which is dispatched from it.
@group(0) @binding(5) var<storage, read> previous: array<u32>;
@group(0) @binding(6) var depth_image: texture_storage_2d<r32float, read>; // sanitised depth
@group(0) @binding(7) var<storage, read_write> tiles: array<f32>;

const TILE: u32 = 16u; // memocc_core::cpu::active_bricks::TILE

fn tile_dims() -> vec2<u32> {
    return (params.image.xy + vec2<u32>(TILE - 1u)) / TILE;
}

@compute @workgroup_size(WG)
fn reset(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
         @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let a = t / BRICK_VOXELS;
    if (a >= previous[LISTS_PREVIOUS_ACTIVE_COUNT]) {
        return;
    }
    let entry = previous[LISTS_HEADER + a];
    let voxel = brick_voxel(entry, previous[entry_slot_entry(entry)], t % BRICK_VOXELS);
    if (voxel == NO_VOXEL) {
        return;
    }
    let n = voxel_count();
    let c = channel_count();
    if (arrayLength(&hits) > c * n && hits[c * n + voxel] != 0u) {
        for (var ch = 0u; ch <= c; ch++) {
            hits[ch * n + voxel] = 0u;
        }
    }
    obs[c * n + voxel] = 0.0;
}

@compute @workgroup_size(WG)
fn tiles_of_depth(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
                  @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let td = tile_dims();
    if (t >= td.x * td.y) {
        return;
    }
    let first = vec2<u32>(t % td.x, t / td.x) * TILE;
    let last = min(first + vec2<u32>(TILE), params.image.xy);
    var deepest = 0.0;
    for (var y = first.y; y < last.y; y++) {
        for (var x = first.x; x < last.x; x++) {
            deepest = max(deepest, textureLoad(depth_image, vec2<u32>(x, y)).x);
        }
    }
    tiles[t] = deepest;
}

// The twin's tile_of: the tile holding pixel coordinate x of n tiles, clamped.
fn tile_of(x: f32, n: u32) -> u32 {
    return min(u32(clamp(x, 0.0, f32(n * TILE - 1u))) / TILE, n - 1u);
}

// The twin's maybe_seen: the brick's box grown by half a voxel, its eight corners in
// the camera frame.
fn maybe_seen(b: vec3<u32>) -> bool {
    if (params.flags.x != 0u) {
        return true;
    }
    let s = params.grid_min.w;
    let edge = 8.0 * s;
    let far = params.depth.y + params.depth.z + s;
    let k = params.intrinsics;
    var z_min = 0x1.fffffep+127f;
    var z_max = -0x1.fffffep+127f;
    var uv_min = vec2<f32>(0x1.fffffep+127f);
    var uv_max = vec2<f32>(-0x1.fffffep+127f);
    var in_front = true;
    let size = vec2<f32>(f32(params.image.x), f32(params.image.y));
    // The twin's `inside`: some corner on the image's side of each side plane.
    var inside = vec4<bool>(false);
    for (var corner = 0u; corner < 8u; corner++) {
        let side = vec3<f32>(vec3<u32>(corner >> 2u, corner >> 1u, corner) & vec3<u32>(1u));
        let q = params.grid_min.xyz + vec3<f32>(b) * edge - 0.5 * s + side * (edge + s);
        let c = apply_rows(params.camera_from_scene, q);
        z_min = min(z_min, c.z);
        z_max = max(z_max, c.z);
        inside = inside | vec4<bool>(
            k.x * c.x + (k.z + 1.5) * c.z >= 0.0,
            k.x * c.x + (k.z - size.x - 0.5) * c.z <= 0.0,
            k.y * c.y + (k.w + 1.5) * c.z >= 0.0,
            k.y * c.y + (k.w - size.y - 0.5) * c.z <= 0.0,
        );
        if (c.z > 0.0) {
            let uv = vec2<f32>(k.x * c.x / c.z + k.z, k.y * c.y / c.z + k.w);
            uv_min = min(uv_min, uv);
            uv_max = max(uv_max, uv);
        } else {
            in_front = false;
        }
    }
    if (z_max <= 0.0 || z_min > far) {
        return false;
    }
    if (!in_front) {
        return all(inside); // cut by the camera plane: only the side planes bound it
    }
    if (!(all(uv_max >= vec2<f32>(-1.5)) && all(uv_min <= size + 0.5))) {
        return false;
    }
    if (ray_lift()) {
        return true; // ray mode sees the frustum, with no depth
    }
    let td = tile_dims();
    let t0 = vec2<u32>(tile_of(uv_min.x - 1.5, td.x), tile_of(uv_min.y - 1.5, td.y));
    let t1 = vec2<u32>(tile_of(uv_max.x + 1.5, td.x), tile_of(uv_max.y + 1.5, td.y));
    var deepest = 0.0;
    for (var ty = t0.y; ty <= t1.y; ty++) {
        for (var tx = t0.x; tx <= t1.x; tx++) {
            deepest = max(deepest, tiles[ty * td.x + tx]);
        }
    }
    return deepest > 0.0 && z_min <= deepest + params.depth.z + s;
}

fn brick_of_thread(t: u32) -> vec3<u32> {
    let nb = brick_dims();
    return vec3<u32>(t / (nb.y * nb.z), (t / nb.z) % nb.y, t % nb.z);
}

@compute @workgroup_size(WG)
fn mark(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t == 0u) {
        atomicStore(&lists[LISTS_PREVIOUS_ACTIVE_COUNT], atomicLoad(&lists[LISTS_ACTIVE_COUNT]));
        atomicStore(&lists[LISTS_ACTIVE_COUNT], 0u);
        atomicStore(&lists[LISTS_DILATED_COUNT], 0u);
    }
    let nb = brick_dims();
    if (t >= nb.x * nb.y * nb.z) {
        return;
    }
    marks[t] = u32(maybe_seen(brick_of_thread(t)));
}

@compute @workgroup_size(WG)
fn list(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let nb = brick_dims();
    let count = nb.x * nb.y * nb.z;
    if (t >= count) {
        return;
    }
    let b = brick_of_thread(t);
    let entry = pack_brick(b);
    if (marks[t] != 0u) {
        let a = atomicAdd(&lists[LISTS_ACTIVE_COUNT], 1u);
        atomicStore(&lists[LISTS_HEADER + a], entry);
    }
    var near_active = false;
    for (var n = 0u; n < 27u; n++) {
        let nbr = b + vec3<u32>(n / 9u, (n / 3u) % 3u, n % 3u) - vec3<u32>(1u);
        if (all(nbr < nb)) {
            near_active = near_active || marks[brick_index(nbr)] != 0u;
        }
    }
    if (near_active) {
        let a = atomicAdd(&lists[LISTS_DILATED_COUNT], 1u);
        atomicStore(&lists[dilated_list_start() + a], entry);
    }
    marks[count + t] = u32(near_active);
}

var<workgroup> new_bricks: array<u32, WG>;

// One workgroup: each invocation takes a run of bricks in brick order, counts those
// dilated without a slot, and hands them the slots after the runs before its own.
@compute @workgroup_size(WG)
fn allocate(@builtin(local_invocation_index) local: u32) {
    let count = brick_count();
    let run = (count + WG - 1u) / WG;
    let first = min(local * run, count);
    let last = min(first + run, count);
    let table = slot_table_start();
    var wanted = 0u;
    for (var b = first; b < last; b++) {
        wanted += u32(marks[count + b] != 0u && atomicLoad(&lists[table + b]) == NO_SLOT);
    }
    new_bricks[local] = wanted;
    let base = atomicLoad(&lists[LISTS_SLOT_COUNT]);
    workgroupBarrier();
    var slot = base;
    for (var i = 0u; i < local; i++) {
        slot += new_bricks[i];
    }
    let capacity = pool_slots();
    var refused = 0u;
    for (var b = first; b < last; b++) {
        if (marks[count + b] == 0u || atomicLoad(&lists[table + b]) != NO_SLOT) {
            continue;
        }
        if (slot < capacity) {
            atomicStore(&lists[table + b], slot);
            atomicStore(&lists[slot_bricks_start() + slot], pack_brick(brick_of_thread(b)));
        } else {
            refused++;
        }
        slot++;
    }
    if (refused > 0u) {
        atomicAdd(&lists[LISTS_REFUSED], refused);
    }
    if (local == WG - 1u) {
        atomicStore(&lists[LISTS_SLOT_COUNT], min(slot, capacity));
    }
}

// Workgroups for `bricks` bricks of `per_brick` invocations, split in 2-D past 65535.
fn write_args(at: u32, bricks: u32, per_brick: u32) {
    let groups = (bricks * per_brick + WG - 1u) / WG;
    let x = max(min(groups, 65535u), 1u);
    atomicStore(&lists[at], x);
    atomicStore(&lists[at + 1u], (groups + x - 1u) / x);
    atomicStore(&lists[at + 2u], 1u);
}

@compute @workgroup_size(1)
fn finish() {
    let active_count = atomicLoad(&lists[LISTS_ACTIVE_COUNT]);
    write_args(LISTS_ACTIVE_ARGS, active_count, BRICK_VOXELS);
    write_args(LISTS_ACTIVE_COLUMN_ARGS, active_count, BRICK_VOXELS / COLUMN_VOXELS);
    write_args(LISTS_DILATED_ARGS, atomicLoad(&lists[LISTS_DILATED_COUNT]), BRICK_VOXELS / HIDDEN_VOXELS);
}
