// Pass 4, per voxel (CPU twin: memocc_core::cpu::fuse): the memory update of every
// fusion mode and the readout r that decode reads. Paper eqs. 3-5:
//   h = v (alpha x + (1 - alpha) h') + (1 - v) h',  y = (1 - beta) x + beta h',
//   c = clamp(c' + v, 0, c_max),  readout r = v y + (1 - v) h
// (eq. 4 alone would read unseen voxels as the empty observation; r keeps the memory).
// Over the active bricks; x counts as zero where v is (lift wrote no x there).

@group(0) @binding(1) var<storage, read> obs: array<f32>;
@group(0) @binding(2) var<storage, read> gates: array<f32>;
@group(0) @binding(3) var<storage, read_write> memory: array<f32>;
@group(0) @binding(4) var<storage, read_write> confidence: array<f32>;
@group(0) @binding(6) var<storage, read_write> ring: array<f32>;
// r, channel k of a voxel at texel k * N + voxel (`layer_texel`): an image, which decode
// gathers (it reads r at per-lane places, a storage load lane by lane on lavapipe).
@group(0) @binding(7) var readout: texture_storage_2d<r32float, write>;
@group(0) @binding(8) var<storage, read> lists: array<u32>;
@group(0) @binding(9) var<storage, read_write> supports: array<u32>; // the memory's, lift's

fn write_readout(i: u32, r: f32) {
    textureStore(readout, layer_texel(i), vec4<f32>(r));
}

// fuse_gated and fuse_counts walk the memory's support (every channel in the modes
// without a sparse one), which main has already joined with x's: h and x are zero
// outside it, and stay so (cpu::fuse).

// x[k]; with sparse supports zero where k is not in this frame's support of x (bits `xw`
// of k's word): lift may not have written the other channels. Without (x written in
// full, by lift or project_vote, which keeps no support) x_at's value.
fn x_on(k: u32, voxel: u32, xw: u32) -> f32 {
    if (!seen_now) {
        return 0.0;
    }
    if (params.flags.y != 0u && ((xw >> (k % 32u)) & 1u) == 0u) {
        return 0.0;
    }
    return obs[k * voxel_count() + voxel];
}

// memocc_core::cpu::fuse constants.
const LN_HIT: f32 = -0.10536052;
const LN_MISS: f32 = -2.3025851;
const LOGODDS_HIT: f32 = 0.85;
const LOGODDS_MISS: f32 = -0.4;
const LOGODDS_MIN: f32 = -2.0;
const LOGODDS_MAX: f32 = 3.5;

// This frame's v, for x_at.
var<private> seen_now: bool;

fn x_at(k: u32, voxel: u32) -> f32 {
    if (!seen_now) {
        return 0.0;
    }
    return obs[k * voxel_count() + voxel];
}

fn fuse_gated(voxel: u32, v: f32, c_prev: f32) {
    let n = voxel_count();
    let mode = fusion_mode();
    var alpha = gates[voxel];
    var beta = gates[n + voxel];
    if (mode == MODE_MEAN) {
        alpha = 1.0 / (c_prev + 1.0);
        beta = 0.0;
    } else if (mode == MODE_LAST) {
        alpha = 1.0;
        beta = 0.0;
    }
    let memory_readout = mode == MODE_WRITE_ONLY || mode == MODE_MEAN || mode == MODE_LAST;
    for (var w = 0u; w < support_words(); w++) {
        var bits = supports[support_at(w, voxel)];
        let xw = supports[xsupport_at(w, voxel)];
        while (bits != 0u) {
            let k = next_channel(&bits, w);
            let i = k * n + voxel;
            let h_prev = memory[i];
            let x = x_on(k, voxel, xw);
            let h = v * (alpha * x + (1.0 - alpha) * h_prev) + (1.0 - v) * h_prev;
            let y = (1.0 - beta) * x + beta * h_prev;
            memory[i] = h;
            write_readout(i, select(v * y + (1.0 - v) * h, h, memory_readout));
        }
    }
}

fn fuse_window(voxel: u32) {
    let n = voxel_count();
    let c = channel_count();
    let len = params.window.x;
    let slot_size = (c + 1u) * n;
    for (var k = 0u; k < c; k++) {
        ring[params.window.y * slot_size + k * n + voxel] = x_at(k, voxel);
    }
    ring[params.window.y * slot_size + c * n + voxel] = obs[c * n + voxel];
    var seen = 0.0;
    for (var s = 0u; s < len; s++) {
        seen += ring[s * slot_size + c * n + voxel];
    }
    for (var k = 0u; k < c; k++) {
        var sum = 0.0;
        for (var s = 0u; s < len; s++) {
            let base = s * slot_size;
            sum += ring[base + c * n + voxel] * ring[base + k * n + voxel];
        }
        // Not seen in the window: keep the last estimate rather than forget the voxel.
        var h = memory[k * n + voxel];
        if (seen > 0.0) {
            h = sum / seen;
        }
        memory[k * n + voxel] = h;
        write_readout(k * n + voxel, h);
    }
}

fn fuse_counts(voxel: u32, v: f32) {
    let n = voxel_count();
    let c = channel_count();
    let mode = fusion_mode();
    // Per point: w points (1 for a free view) with class shares x.
    let w = obs[(c + 1u) * n + voxel];
    var occupied = 0.0; // logodds: the occupied and the free share of x
    var free = 0.0;
    for (var word = 0u; word < support_words(); word++) {
        var bits = supports[support_at(word, voxel)];
        let xw = supports[xsupport_at(word, voxel)];
        while (bits != 0u) {
            let k = next_channel(&bits, word);
            let x = x_on(k, voxel, xw);
            var add = x;
            if (mode == MODE_BAYES) {
                add = x * LN_HIT + (1.0 - x) * LN_MISS;
            }
            let h = memory[k * n + voxel] + v * w * add;
            memory[k * n + voxel] = h;
            write_readout(k * n + voxel, h);
            if (k >= 1u) {
                occupied += x;
            } else {
                free = x;
            }
        }
    }
    if (mode == MODE_LOGODDS) {
        let step = select(LOGODDS_MISS, LOGODDS_HIT, occupied > free);
        let i = log_odds_at(voxel);
        confidence[i] = clamp(confidence[i] + v * step, LOGODDS_MIN, LOGODDS_MAX);
    }
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t / BRICK_VOXELS >= lists[LISTS_ACTIVE_COUNT]) {
        return;
    }
    let entry = lists[LISTS_HEADER + t / BRICK_VOXELS];
    let voxel = brick_voxel(entry, lists[entry_slot_entry(entry)], t % BRICK_VOXELS);
    if (voxel == NO_VOXEL) {
        return;
    }
    let n = voxel_count();
    let c = channel_count();
    let mode = fusion_mode();
    let v = obs[c * n + voxel];
    seen_now = v != 0.0;
    // memocc_core::cpu::fuse::skips_unseen: an unseen voxel keeps its state and reads its
    // memory in decode (its readout is not written).
    if (v == 0.0 && skips_unseen(mode)) {
        return;
    }
    // A sparse support takes in this frame's channels of x (only seen voxels get here).
    if (params.flags.y != 0u) {
        for (var w = 0u; w < support_words(); w++) {
            supports[support_at(w, voxel)] = supports[support_at(w, voxel)] | supports[xsupport_at(w, voxel)];
        }
    }
    let c_prev = confidence[voxel];
    switch mode {
        case MODE_NO_MEMORY: {
            for (var k = 0u; k < c; k++) {
                memory[k * n + voxel] = 0.0;
                write_readout(k * n + voxel, v * x_at(k, voxel));
            }
        }
        case MODE_WINDOW: {
            fuse_window(voxel);
        }
        case MODE_VOTE, MODE_BAYES, MODE_LOGODDS: {
            fuse_counts(voxel, v);
        }
        default: {
            fuse_gated(voxel, v, c_prev);
        }
    }
    confidence[voxel] = select(clamp(c_prev + v, 0.0, params.memory.y), v, mode == MODE_NO_MEMORY);
}
