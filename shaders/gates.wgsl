// Pass 3 (CPU twin: memocc_core::cpu::gates): the write gate G_W and read gate G_R,
// each Conv3d(2C+2 -> H, 1x1x1) -> ReLU -> Conv3d(H -> 1, 3x3x3, zero padding) over
// z = [x (C), v, h_prev (C), rho]. Two entry points because the 3x3x3 layer needs
// every neighbour's hidden units: `hidden`, then `conv`.
// `weights` is Weights::packed() (layout in prelude.wgsl).

@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> obs: array<f32>;
@group(0) @binding(3) var<storage, read> memory: array<f32>;
@group(0) @binding(4) var<storage, read> confidence: array<f32>;
@group(0) @binding(5) var<storage, read_write> hidden_units: array<f32>;
@group(0) @binding(6) var<storage, read_write> gates: array<f32>;
@group(0) @binding(7) var<storage, read> lists: array<u32>;
@group(0) @binding(8) var<storage, read> supports: array<u32>; // the memory's, lift's

const MAX_HIDDEN: u32 = 16u; // memocc_core::weights::MAX_HIDDEN

// rho = clamp(c / tau, 0, 1), the last input of z (0 in smec-no-confidence).
fn rho(voxel: u32) -> f32 {
    if (params.channels.w == MODE_NO_CONFIDENCE) {
        return 0.0;
    }
    return clamp(confidence[voxel] / params.memory.x, 0.0, 1.0);
}

// Whether the frame sees the voxel or one of its 26 neighbours: only those hidden units
// are read (conv skips unseen voxels, and a seen voxel reads its 3x3x3 neighbourhood),
// and only those are written; the others keep what an earlier frame left, as in the twin.
fn near_seen(at: vec3<u32>) -> bool {
    let n = voxel_count();
    let v = channel_count() * n;
    let dims = params.grid_dims.xyz;
    var seen = false;
    for (var kd = 0u; kd < 3u; kd++) {
        for (var kh = 0u; kh < 3u; kh++) {
            for (var kw = 0u; kw < 3u; kw++) {
                let nb = at + vec3<u32>(kd, kh, kw) - vec3<u32>(1u);
                if (all(nb < dims)) {
                    seen = seen || obs[v + voxel_index(nb)] != 0.0;
                }
            }
        }
    }
    return seen;
}

var<private> acc_write: array<f32, MAX_HIDDEN>;
var<private> acc_read: array<f32, MAX_HIDDEN>;

// Input j of z into both gates' hidden accumulators. Exact: a zero input adds nothing.
fn accumulate(j: u32, zj: f32) {
    if (zj == 0.0) {
        return;
    }
    let h = hidden_count();
    let inputs = gate_inputs();
    let read_base = gate_stride();
    for (var unit = 0u; unit < h; unit++) {
        acc_write[unit] += weights[unit * inputs + j] * zj;
        acc_read[unit] += weights[read_base + unit * inputs + j] * zj;
    }
}

// Over the dilated bricks (the active ones and their neighbours).
@compute @workgroup_size(WG)
fn hidden(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
          @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t / BRICK_VOXELS >= lists[LISTS_DILATED_COUNT]) {
        return;
    }
    let bricks = (params.grid_dims.xyz + vec3<u32>(7u)) / 8u;
    let at = brick_cell(lists[LISTS_HEADER + bricks.x * bricks.y * bricks.z + t / BRICK_VOXELS], t % BRICK_VOXELS);
    if (any(at >= params.grid_dims.xyz) || !near_seen(at)) {
        return;
    }
    let voxel = voxel_index(at);
    let n = voxel_count();
    let v = obs[channel_count() * n + voxel];
    let h = hidden_count();
    let inputs = gate_inputs();
    let read_base = gate_stride();
    for (var unit = 0u; unit < h; unit++) {
        acc_write[unit] = weights[h * inputs + unit];
        acc_read[unit] = weights[read_base + h * inputs + unit];
    }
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
    for (var unit = 0u; unit < h; unit++) {
        hidden_units[unit * n + voxel] = max(acc_write[unit], 0.0);
        hidden_units[(h + unit) * n + voxel] = max(acc_read[unit], 0.0);
    }
}

// The 3x3x3 layer of gate g: PyTorch cross-correlation, zero padding, (kd, kh, kw) = (x, y, z).
fn conv_at(g: u32, at: vec3<u32>) -> f32 {
    let n = voxel_count();
    let h = hidden_count();
    let base = g * gate_stride() + h * gate_inputs() + h;
    let dims = params.grid_dims.xyz;
    var acc = weights[base + h * 27u];
    for (var unit = 0u; unit < h; unit++) {
        for (var kd = 0u; kd < 3u; kd++) {
            for (var kh = 0u; kh < 3u; kh++) {
                for (var kw = 0u; kw < 3u; kw++) {
                    // u32 wrap-around turns "-1" into a huge index that fails the bound.
                    let nb = at + vec3<u32>(kd, kh, kw) - vec3<u32>(1u);
                    if (all(nb < dims)) {
                        let tap = (kd * 3u + kh) * 3u + kw;
                        acc += weights[base + unit * 27u + tap] * hidden_units[(g * h + unit) * n + voxel_index(nb)];
                    }
                }
            }
        }
    }
    return acc;
}

// Over the active bricks; writes the seen voxels only (fuse reads no others).
@compute @workgroup_size(WG)
fn conv(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let t = thread_index(wg, num_wg, local);
    if (t / BRICK_VOXELS >= lists[LISTS_ACTIVE_COUNT]) {
        return;
    }
    let at = brick_cell(lists[LISTS_HEADER + t / BRICK_VOXELS], t % BRICK_VOXELS);
    if (any(at >= params.grid_dims.xyz)) {
        return;
    }
    let voxel = voxel_index(at);
    let n = voxel_count();
    let v = obs[channel_count() * n + voxel];
    if (v == 0.0) {
        return;
    }
    let alpha = sigmoid(conv_at(0u, at)) * v;
    var beta = params.depth.w * v;
    if (params.channels.w != MODE_FIXED_BETA) {
        beta = sigmoid(conv_at(1u, at)) * v;
    }
    gates[voxel] = alpha;
    gates[n + voxel] = beta;
}
