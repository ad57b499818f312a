// Pass 3 (CPU twin: memocc_core::cpu::gates): the write gate G_W and read gate G_R,
// each Conv3d(2C+2 -> H, 1x1x1) -> ReLU -> Conv3d(H -> 1, 3x3x3, zero padding) over
// z = [x (C), v, h_prev (C), rho]. Two entry points because the 3x3x3 layer needs
// every neighbour's hidden units: `hidden`, then `conv`.
// `weights` is Weights::packed() (layout in prelude.wgsl): hidden units in vec4 groups,
// so both layers load four units at once and `hidden` keeps its accumulators in vec4
// registers (at most MAX_HIDDEN / 4 = 4 groups per gate, by uniform branches) instead
// of a dynamically indexed private array, which spills. `hidden_units` holds group q of
// gate g at (g * groups + q) * N + voxel.

// The packed weights (memocc_core::weights), vec4 i at texel (i % WEIGHT_ROW, i / WEIGHT_ROW):
// an image, because every lane reads the same weight inside branches and loops, where
// lavapipe loads a storage word lane by lane and a storage texel with one gather.
@group(0) @binding(1) var weights: texture_storage_2d<rgba32float, read>;
const WEIGHT_ROW: u32 = 2048u;

fn weight(i: u32) -> vec4<f32> {
    return textureLoad(weights, vec2<u32>(i % WEIGHT_ROW, i / WEIGHT_ROW));
}
@group(0) @binding(2) var<storage, read> obs: array<f32>;
@group(0) @binding(3) var<storage, read> memory: array<f32>;
@group(0) @binding(4) var<storage, read> confidence: array<f32>;
// Both gates' hidden units, vec4 group q of gate g at texel (g * groups + q) * N + voxel
// (`layer_texel`): written by `hidden`, read by `conv` (an image: conv reads each
// voxel's 3 x 3 x 6 neighbours at per-lane places, a gather on lavapipe).
@group(0) @binding(5) var hidden_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(10) var hidden_units: texture_storage_2d<rgba32float, read>;
@group(0) @binding(6) var<storage, read_write> gates: array<f32>;
@group(0) @binding(7) var<storage, read> lists: array<u32>;
@group(0) @binding(8) var<storage, read> supports: array<u32>; // the memory's, lift's
// Per voxel: 1 where `hidden_units` holds its units for x = 0, v = 0 and its present
// memory and confidence (see `hidden`).
@group(0) @binding(9) var<storage, read_write> hidden_fresh: array<u32>;

// rho = clamp(c / tau, 0, 1), the last input of z (0 in smec-no-confidence).
fn rho(voxel: u32) -> f32 {
    if (fusion_mode() == MODE_NO_CONFIDENCE) {
        return 0.0;
    }
    return clamp(confidence[voxel] / params.memory.x, 0.0, 1.0);
}

// The slots of the 3x3x3 bricks around this workgroup's brick, loaded once by the first
// 27 invocations (a workgroup lies in one brick: BRICK_VOXELS is a multiple of WG), so
// a neighbour's id in conv costs no table lookup (the twin: brick_slots::Halo).
var<workgroup> near_slots: array<u32, 27>;

// Before any invocation returns: the barrier needs them all. `a`: the workgroup's entry
// of the list.
fn load_near_slots(list_start: u32, count: u32, a: u32, local: u32) {
    if (local < 27u && a < count) {
        let n = unpack_brick(lists[list_start + a]) + vec3<u32>(local / 9u, (local / 3u) % 3u, local % 3u) - vec3<u32>(1u);
        var slot = NO_SLOT;
        if (all(n < brick_dims())) {
            slot = lists[slot_table_start() + brick_index(n)];
        }
        near_slots[local] = slot;
    }
    workgroupBarrier();
}

// The id of the voxel at `at` (in the grid, at most one voxel beyond the brick whose
// first voxel is `origin`), NO_VOXEL where its brick has no slot.
fn near_voxel(at: vec3<u32>, origin: vec3<u32>) -> u32 {
    let side = (at + vec3<u32>(8u) - origin) / 8u;
    return voxel_id(at, near_slots[side.x * 9u + side.y * 3u + side.z]);
}

// The accumulators of both gates' hidden units, four per register (groups past
// hidden_groups() stay zero and are never stored).
var<private> write0: vec4<f32>;
var<private> write1: vec4<f32>;
var<private> write2: vec4<f32>;
var<private> write3: vec4<f32>;
var<private> read0: vec4<f32>;
var<private> read1: vec4<f32>;
var<private> read2: vec4<f32>;
var<private> read3: vec4<f32>;

// Row `row` of both gates' [rows][P] blocks starting at vec4 `block` of the write gate:
// added to the accumulators times `zj`. Exact: a zero input adds nothing.
fn accumulate_row(block: u32, row: u32, zj: f32) {
    if (zj == 0.0) {
        return;
    }
    let groups = hidden_groups();
    let w = block + row * groups;
    let r = w + gate_stride() / 4u;
    write0 += weight(w) * zj;
    read0 += weight(r) * zj;
    if (groups > 1u) {
        write1 += weight(w + 1u) * zj;
        read1 += weight(r + 1u) * zj;
    }
    if (groups > 2u) {
        write2 += weight(w + 2u) * zj;
        read2 += weight(r + 2u) * zj;
    }
    if (groups > 3u) {
        write3 += weight(w + 3u) * zj;
        read3 += weight(r + 3u) * zj;
    }
}

// Input j of z (w1 is the first block of a gate).
fn accumulate(j: u32, zj: f32) {
    accumulate_row(0u, j, zj);
}

// Group q of gate g's hidden units after the ReLU.
fn store_group(g: u32, q: u32, voxel: u32, units: vec4<f32>) {
    textureStore(hidden_out, layer_texel((g * hidden_groups() + q) * voxel_count() + voxel), max(units, vec4<f32>(0.0)));
}

// Every voxel of the dilated bricks (the active ones and their neighbours): a seen
// voxel's 3x3x3 layer reads its neighbours' units, and testing each voxel for a seen one
// among its 27 cost more than computing them (cpu::gates::hidden, which computes them
// all; here an unseen voxel's units are kept while they hold, `needs_units`).
// HIDDEN_VOXELS voxels of a brick column an invocation: the loop over those that need
// their units runs as often as its busiest lane needs, so a column whose units all
// hold costs one masked pass of `compute_units`, not one per voxel.
@compute @workgroup_size(WG)
fn hidden(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
          @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let a = t / (BRICK_VOXELS / HIDDEN_VOXELS);
    if (a >= lists[LISTS_DILATED_COUNT]) {
        return;
    }
    let entry = lists[dilated_list_start() + a];
    let slot = lists[entry_slot_entry(entry)];
    let first = (t % (BRICK_VOXELS / HIDDEN_VOXELS)) * HIDDEN_VOXELS;
    var pending = 0u;
    for (var j = 0u; j < HIDDEN_VOXELS; j++) {
        let voxel = brick_voxel(entry, slot, first + j);
        if (voxel != NO_VOXEL && needs_units(voxel)) {
            pending |= 1u << j;
        }
    }
    while (pending != 0u) {
        let j = firstTrailingBit(pending);
        pending &= pending - 1u;
        compute_units(brick_voxel(entry, slot, first + j));
    }
}

// Whether the units of `voxel` are computed this frame, and its `hidden_fresh` then.
// An unseen voxel's units depend only on its memory and confidence, which only a frame
// that sees it changes (in the modes that skip unseen voxels): the units the last frame
// that computed them left still hold, unless the voxel was seen since (its x went in,
// and fuse changed its state) or the host replaced the state (it clears
// `hidden_fresh`). Most voxels of the dilated bricks are unseen.
fn needs_units(voxel: u32) -> bool {
    let v = obs[channel_count() * voxel_count() + voxel];
    let idle = v == 0.0 && skips_unseen(fusion_mode()) && params.flags.x == 0u;
    if (idle && hidden_fresh[voxel] != 0u) {
        return false;
    }
    hidden_fresh[voxel] = select(0u, 1u, idle);
    return true;
}

// Both gates' units of `voxel` from its z.
fn compute_units(voxel: u32) {
    let n = voxel_count();
    let v = obs[channel_count() * n + voxel];
    // The biases b1 (the block after w1) start the sums.
    write0 = vec4<f32>(0.0); write1 = write0; write2 = write0; write3 = write0;
    read0 = write0; read1 = write0; read2 = write0; read3 = write0;
    accumulate_row(gate_inputs() * hidden_groups(), 0u, 1.0);
    // z in input order, only where it may be non-zero: x on lift's support of it (zero
    // where the voxel is unseen), v, h on the memory's support, rho (cpu::gates::gate_inputs).
    let c = channel_count();
    for (var w = 0u; w < support_words(); w++) {
        var bits = select(supports[xsupport_at(w, voxel)], 0u, v == 0.0);
        while (bits != 0u) {
            let k = next_channel(&bits, w);
            accumulate(k, obs[k * n + voxel]);
        }
    }
    accumulate(c, v);
    for (var w = 0u; w < support_words(); w++) {
        var bits = supports[support_at(w, voxel)];
        while (bits != 0u) {
            let k = next_channel(&bits, w);
            accumulate(c + 1u + k, memory[k * n + voxel]);
        }
    }
    accumulate(2u * c + 1u, rho(voxel));
    let groups = hidden_groups();
    store_group(0u, 0u, voxel, write0);
    store_group(1u, 0u, voxel, read0);
    if (groups > 1u) {
        store_group(0u, 1u, voxel, write1);
        store_group(1u, 1u, voxel, read1);
    }
    if (groups > 2u) {
        store_group(0u, 2u, voxel, write2);
        store_group(1u, 2u, voxel, read2);
    }
    if (groups > 3u) {
        store_group(0u, 3u, voxel, write3);
        store_group(1u, 3u, voxel, read3);
    }
}

// kw's share of the three dot products of a tap row (0 past the kernel).
fn pick_tap(kw: i32, d0: f32, d1: f32, d2: f32) -> f32 {
    return select(select(select(0.0, d2, kw == 2), d1, kw == 1), d0, kw == 0);
}

// The 3x3x3 layer of gate g at the COLUMN_VOXELS (= 4, a vec4 of sums) voxels from `at`
// along z: PyTorch cross-correlation, zero padding (also where a neighbour's brick has
// no slot), (kd, kh, kw) = (x, y, z). The voxels' 3 x 3 x (COLUMN_VOXELS + 2) neighbours
// are read once each and every weight once for all of them (per voxel: a quarter of the
// weight loads and half of the units' of one voxel at a time; lavapipe loads a word
// lane by lane inside any branch or loop). The sums run in another order than the
// twin's (unit, then tap), as before this layout: floats agree within the parity
// tests' tolerance.
fn conv_column(g: u32, at: vec3<u32>, origin: vec3<u32>) -> vec4<f32> {
    let n = voxel_count();
    let groups = hidden_groups();
    // w2 is the block after w1 and b1; b2 the vec4 after it.
    let base = (g * gate_stride()) / 4u + (gate_inputs() + 1u) * groups;
    let dims = params.grid_dims.xyz;
    var acc = vec4<f32>(weight(base + 27u * groups).x);
    for (var q = 0u; q < groups; q++) {
        let units = (g * groups + q) * n;
        for (var kd = 0u; kd < 3u; kd++) {
            for (var kh = 0u; kh < 3u; kh++) {
                let row = base + (kd * 3u + kh) * 3u * groups + q;
                let w0 = weight(row);
                let w1 = weight(row + groups);
                let w2 = weight(row + 2u * groups);
                for (var p = 0u; p < COLUMN_VOXELS + 2u; p++) {
                    // u32 wrap-around turns "-1" into a huge index that fails the bound.
                    let nb = at + vec3<u32>(kd, kh, p) - vec3<u32>(1u);
                    let id = select(NO_VOXEL, near_voxel(nb, origin), all(nb < dims));
                    if (id != NO_VOXEL) {
                        let h = textureLoad(hidden_units, layer_texel(units + id));
                        let d0 = dot(w0, h);
                        let d1 = dot(w1, h);
                        let d2 = dot(w2, h);
                        let k = i32(p);
                        acc += vec4<f32>(pick_tap(k, d0, d1, d2), pick_tap(k - 1, d0, d1, d2), pick_tap(k - 2, d0, d1, d2), pick_tap(k - 3, d0, d1, d2));
                    }
                }
            }
        }
    }
    return acc;
}

// Over the active bricks, COLUMN_VOXELS voxels of a column an invocation (dispatched from
// LISTS_ACTIVE_COLUMN_ARGS); writes the seen voxels only (fuse reads no others).
@compute @workgroup_size(WG)
fn conv(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    let a = t / (BRICK_VOXELS / COLUMN_VOXELS);
    load_near_slots(LISTS_HEADER, lists[LISTS_ACTIVE_COUNT], a, local);
    if (a >= lists[LISTS_ACTIVE_COUNT]) {
        return;
    }
    let entry = lists[LISTS_HEADER + a];
    let first = (t % (BRICK_VOXELS / COLUMN_VOXELS)) * COLUMN_VOXELS;
    let slot = near_slots[13];
    let n = voxel_count();
    let c = channel_count();
    var voxels = vec4<u32>(NO_VOXEL);
    var v = vec4<f32>(0.0);
    for (var j = 0u; j < COLUMN_VOXELS; j++) {
        voxels[j] = brick_voxel(entry, slot, first + j);
        if (voxels[j] != NO_VOXEL) {
            v[j] = obs[c * n + voxels[j]];
        }
    }
    if (all(v == vec4<f32>(0.0))) {
        return;
    }
    let at = brick_cell(entry, first);
    let origin = brick_cell(entry, 0u);
    let alpha = sigmoid4(conv_column(0u, at, origin)) * v;
    var beta = params.depth.w * v;
    if (fusion_mode() != MODE_FIXED_BETA) {
        beta = sigmoid4(conv_column(1u, at, origin)) * v;
    }
    for (var j = 0u; j < COLUMN_VOXELS; j++) {
        if (v[j] != 0.0) {
            gates[voxels[j]] = alpha[j];
            gates[n + voxels[j]] = beta[j];
        }
    }
}
