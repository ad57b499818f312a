// Pass 5, per word of LABELS_PER_WORD voxels (CPU twin: memocc_core::cpu::decode): the
// label of each voxel: 0 free, 1..K a class, K+1 occupied with unknown class, 255 never
// observed (c = 0), as bytes packed four to a u32 (voxel i in byte i % 4, little end
// first), so a readback moves a byte per voxel and the buffer reads as u8 on the host.
// With a head: argmax of Conv3d(C -> K+1, 1x1x1)(r). Without: occupied when occupied
// evidence beats free evidence (logodds: log-odds > 0), label the strongest class;
// bayes holds log-scores and takes the plain argmax.

@group(0) @binding(1) var<storage, read> weights: array<f32>;
@group(0) @binding(2) var<storage, read> readout: array<f32>;
@group(0) @binding(3) var<storage, read> confidence: array<f32>;
@group(0) @binding(4) var<storage, read> aux: array<f32>;
@group(0) @binding(5) var<storage, read_write> labels: array<u32>; // packed, see above
@group(0) @binding(6) var<storage, read> memory: array<f32>;
@group(0) @binding(7) var<storage, read> obs: array<f32>;

// r: the readout where the frame saw the voxel, else its memory (fuse left the readout
// unwritten there, the memory equal to it; memocc_core::cpu::decode).
var<private> from_memory: bool;

fn r_at(k: u32, voxel: u32) -> f32 {
    if (from_memory) {
        return memory[k * voxel_count() + voxel];
    }
    return readout[k * voxel_count() + voxel];
}

fn decode_head(voxel: u32) -> u32 {
    let c = channel_count();
    let k = params.channels.y;
    // The head follows both gates in Weights::packed().
    let w_base = 2u * gate_stride();
    let b_base = w_base + (k + 1u) * c;
    var best = 0u;
    var best_logit = -3.4028235e38;
    for (var label = 0u; label <= k; label++) {
        var logit = weights[b_base + label];
        for (var ch = 0u; ch < c; ch++) {
            logit += weights[w_base + label * c + ch] * r_at(ch, voxel);
        }
        if (logit > best_logit) {
            best = label;
            best_logit = logit;
        }
    }
    return best;
}

fn decode_evidence(voxel: u32) -> u32 {
    let c = channel_count();
    let k = params.channels.y;
    let mode = params.channels.w;
    if (mode == MODE_BAYES) {
        var best = 0u;
        var best_score = -3.4028235e38;
        for (var ch = 0u; ch < c; ch++) {
            if (r_at(ch, voxel) > best_score) {
                best = ch;
                best_score = r_at(ch, voxel);
            }
        }
        return best;
    }
    var occupied = 0.0;
    for (var ch = 1u; ch < c; ch++) {
        occupied += r_at(ch, voxel);
    }
    let is_occupied = select(occupied > r_at(0u, voxel), aux[voxel] > 0.0, mode == MODE_LOGODDS);
    if (!is_occupied) {
        return 0u;
    }
    var best = k + 1u;
    var best_value = 0.0;
    for (var label = 1u; label <= k; label++) {
        if (r_at(label, voxel) > best_value) {
            best = label;
            best_value = r_at(label, voxel);
        }
    }
    return best;
}

fn decode_voxel(voxel: u32) -> u32 {
    if (!(confidence[voxel] > 0.0)) {
        return UNOBSERVED;
    }
    from_memory = skips_unseen(params.channels.w) && obs[channel_count() * voxel_count() + voxel] == 0.0;
    if (params.memory.z != 0.0) {
        return decode_head(voxel);
    }
    return decode_evidence(voxel);
}

@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let word = thread_index(wg, num_wg, local);
    let first = word * LABELS_PER_WORD;
    if (first >= voxel_count()) {
        return;
    }
    var packed = 0u;
    for (var i = 0u; i < LABELS_PER_WORD && first + i < voxel_count(); i++) {
        packed |= decode_voxel(first + i) << (8u * i);
    }
    labels[word] = packed;
}
