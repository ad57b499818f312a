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
// The same weights four floats at a time: one input's 16 (padded) units are four vec4s.
@group(0) @binding(7) var<storage, read> weights4: array<vec4<f32>>;

fn gate_input(voxel: u32, j: u32) -> f32 {
    let n = voxel_count();
    let c = channel_count();
    if (j <= c) {
        return obs[j * n + voxel];
    }
    if (j < 2u * c + 1u) {
        return memory[(j - c - 1u) * n + voxel];
    }
    if (params.channels.w == MODE_NO_CONFIDENCE) {
        return 0.0;
    }
    return clamp(confidence[voxel] / params.memory.x, 0.0, 1.0);
}

// Both gates' units of one voxel live in eight vec4 accumulators (registers), never in
// a dynamically indexed private array (which spills, on lavapipe and on real GPUs).
@compute @workgroup_size(WG)
fn hidden(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
          @builtin(local_invocation_index) local: u32) {
    let voxel = thread_index(wg, num_wg, local);
    let n = voxel_count();
    if (voxel >= n) {
        return;
    }
    let inputs = gate_inputs();
    let read = gate_stride() / 4u;       // the read gate's first vec4
    let bias = inputs * MAX_HIDDEN / 4u; // b1's first vec4 within a gate
    var w0 = weights4[bias];
    var w1 = weights4[bias + 1u];
    var w2 = weights4[bias + 2u];
    var w3 = weights4[bias + 3u];
    var r0 = weights4[read + bias];
    var r1 = weights4[read + bias + 1u];
    var r2 = weights4[read + bias + 2u];
    var r3 = weights4[read + bias + 3u];
    for (var j = 0u; j < inputs; j++) {
        let zj = gate_input(voxel, j);
        // Exact: a zero input adds nothing, and most of z is zero (one-hot x, sparse h).
        if (zj != 0.0) {
            let i = 4u * j;
            w0 += weights4[i] * zj;
            w1 += weights4[i + 1u] * zj;
            w2 += weights4[i + 2u] * zj;
            w3 += weights4[i + 3u] * zj;
            r0 += weights4[read + i] * zj;
            r1 += weights4[read + i + 1u] * zj;
            r2 += weights4[read + i + 2u] * zj;
            r3 += weights4[read + i + 3u] * zj;
        }
    }
    store_units(0u, voxel, w0, w1, w2, w3);
    store_units(hidden_count(), voxel, r0, r1, r2, r3);
}

// ReLU of the H units held in a..d into planes first..first + H of hidden_units.
fn store_units(first: u32, voxel: u32, a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>) {
    let n = voxel_count();
    for (var unit = 0u; unit < hidden_count(); unit++) {
        var four = d;
        switch unit / 4u {
            case 0u: { four = a; }
            case 1u: { four = b; }
            case 2u: { four = c; }
            default: {}
        }
        hidden_units[(first + unit) * n + voxel] = max(four[unit % 4u], 0.0);
    }
}

// The 3x3x3 layer of gate g: PyTorch cross-correlation, zero padding, (kd, kh, kw) = (x, y, z).
fn conv_at(g: u32, voxel: u32) -> f32 {
    let n = voxel_count();
    let h = hidden_count();
    let base = g * gate_stride() + gate_inputs() * MAX_HIDDEN + MAX_HIDDEN; // w2
    let dims = params.grid_dims.xyz;
    let at = voxel_coords(voxel);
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

@compute @workgroup_size(WG)
fn conv(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let voxel = thread_index(wg, num_wg, local);
    let n = voxel_count();
    if (voxel >= n) {
        return;
    }
    let v = obs[channel_count() * n + voxel];
    var alpha = 0.0;
    var beta = 0.0;
    // Exact: both gates are multiplied by v, so unseen voxels skip the 3x3x3 sums.
    if (v != 0.0) {
        alpha = sigmoid(conv_at(0u, voxel)) * v;
        if (params.channels.w == MODE_FIXED_BETA) {
            beta = params.depth.w * v;
        } else {
            beta = sigmoid(conv_at(1u, voxel)) * v;
        }
    }
    gates[voxel] = alpha;
    gates[n + voxel] = beta;
}
