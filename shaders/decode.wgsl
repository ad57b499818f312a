// Pass 5, per voxel of the active bricks that the frame sees (every voxel of them when
// params.flags.x asks for every brick) (CPU twin: memocc_core::cpu::decode): the
// label of the voxel, written into its byte with two atomics (a word's four voxels may
// lie in two bricks). A voxel not seen reads its memory, which the frame does not change:
// `settle` decoded it from there at the start of the frame if the frame before saw it,
// and its label stands since. Labels: 0 free, 1..K a class, K+1 occupied with unknown
// class, 255 never observed (c = 0), as bytes packed four to a u32 (voxel i in byte
// i % 4, little end first), so a readback moves a byte per voxel and the buffer reads as
// u8 on the host.
// With a head: argmax of Conv3d(C -> K+1, 1x1x1)(r). Without: occupied when occupied
// evidence beats free evidence (logodds: log-odds > 0), label the strongest class;
// bayes holds log-scores and takes the plain argmax.

// The head (memocc_core::weights::Head::texels), rgba32float: texel (ch, q) holds channel
// ch's weights of labels 4q..4q+3, texel (C, q) their biases (a 1 x 1 placeholder without
// a head). A texel load is one gather on lavapipe, where a storage load is a loop over
// the lanes: the head's 81 x |support| weights per voxel were most of decode's time.
@group(0) @binding(1) var head: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var readout: texture_storage_2d<r32float, read>; // fuse.wgsl's
@group(0) @binding(3) var<storage, read> confidence: array<f32>;
@group(0) @binding(5) var<storage, read_write> labels: array<atomic<u32>>; // packed, see above
@group(0) @binding(6) var<storage, read> memory: array<f32>;
@group(0) @binding(7) var<storage, read> obs: array<f32>;
@group(0) @binding(8) var<storage, read> lists: array<u32>;
// The channels where r may be non-zero (fuse's support of the memory): decode walks those.
@group(0) @binding(9) var<storage, read> supports: array<u32>;
// Per voxel: 1 where its label is its readout's (a frame saw it) and no decode from its
// memory came since (`main`).
@group(0) @binding(4) var<storage, read_write> from_readout: array<u32>;
// active_bricks.wgsl's marks: this frame's bricks (`settle`).
@group(0) @binding(10) var<storage, read> marks: array<u32>;

// r: the readout where the frame saw the voxel, else its memory (fuse left the readout
// unwritten there, the memory equal to it; memocc_core::cpu::decode).
var<private> from_memory: bool;

fn r_at(k: u32, voxel: u32) -> f32 {
    if (from_memory) {
        return memory[k * voxel_count() + voxel];
    }
    return textureLoad(readout, layer_texel(k * voxel_count() + voxel)).x;
}

// The argmax so far of decode_head.
var<private> best: u32;
var<private> best_logit: f32;

// Label `label` with logit `logit`, labels in order: the first of equal logits wins (the
// twin's argmax); labels past K (the image's padding) never do.
fn consider(label: u32, logit: f32) {
    if (label <= params.channels.y && logit > best_logit) {
        best = label;
        best_logit = logit;
    }
}

// Texels of labels (four each) that one walk of the support sums: the walk's loads of
// support words and r are shared by HEAD_ROWS texels instead of one (two walks for
// EmbodiedScan's K = 80; decode 5.5-6.1 -> 3.1 ms at its grid, against 3.4 with 8
// rows and 3.2 with 21 in one walk).
const HEAD_ROWS: u32 = 11u;

fn decode_head(voxel: u32) -> u32 {
    let c = channel_count();
    let k = params.channels.y;
    best = 0u;
    best_logit = -0x1.fffffep+127f;
    // Texel q holds a channel's weights of labels 4q..4q+3; each label's logit sums its
    // bias, then the support's channels in order, as the twin's does. Rows past K's
    // (in the last walk) read whatever the image gives and are never considered.
    for (var q0 = 0u; 4u * q0 <= k; q0 += HEAD_ROWS) {
        var logits: array<vec4<f32>, HEAD_ROWS>;
        for (var j = 0u; j < HEAD_ROWS; j++) {
            logits[j] = textureLoad(head, vec2<u32>(c, q0 + j));
        }
        for (var w = 0u; w < support_words(); w++) {
            var bits = supports[support_at(w, voxel)];
            while (bits != 0u) {
                let ch = next_channel(&bits, w);
                let r = r_at(ch, voxel);
                for (var j = 0u; j < HEAD_ROWS; j++) {
                    logits[j] += textureLoad(head, vec2<u32>(ch, q0 + j)) * r;
                }
            }
        }
        for (var j = 0u; j < HEAD_ROWS; j++) {
            let label = 4u * (q0 + j);
            consider(label, logits[j].x);
            consider(label + 1u, logits[j].y);
            consider(label + 2u, logits[j].z);
            consider(label + 3u, logits[j].w);
        }
    }
    return best;
}

fn decode_evidence(voxel: u32) -> u32 {
    let k = params.channels.y;
    let mode = fusion_mode();
    // One walk over the support's channels (r is zero elsewhere): each is a load per lane
    // on lavapipe.
    var best_score = -0x1.fffffep+127f; // bayes: the plain argmax
    var bayes_best = 0u;
    var free = 0.0;
    var occupied = 0.0;
    var best = k + 1u;
    var best_value = 0.0;
    for (var w = 0u; w < support_words(); w++) {
        var bits = supports[support_at(w, voxel)];
        while (bits != 0u) {
            let ch = next_channel(&bits, w);
            let r = r_at(ch, voxel);
            if (r > best_score) {
                bayes_best = ch;
                best_score = r;
            }
            if (ch == 0u) {
                free = r;
                continue;
            }
            occupied += r;
            if (ch <= k && r > best_value) {
                best = ch;
                best_value = r;
            }
        }
    }
    if (mode == MODE_BAYES) {
        return bayes_best;
    }
    let is_occupied = select(occupied > free, confidence[log_odds_at(voxel)] > 0.0, mode == MODE_LOGODDS);
    if (!is_occupied) {
        return 0u;
    }
    return best;
}

// The label of a voxel from its readout, or from its memory when `memory_source`.
fn decode_voxel(voxel: u32, memory_source: bool) -> u32 {
    if (!(confidence[voxel] > 0.0)) {
        return UNOBSERVED;
    }
    from_memory = memory_source;
    if (has_head()) {
        return decode_head(voxel);
    }
    return decode_evidence(voxel);
}

fn write_label(voxel: u32, label: u32) {
    let shift = 8u * (voxel % LABELS_PER_WORD);
    let word = voxel / LABELS_PER_WORD;
    atomicAnd(&labels[word], ~(0xFFu << shift));
    atomicOr(&labels[word], label << shift);
}

// The voxel of invocation t over this frame's active list, NO_VOXEL past it.
fn listed_voxel(t: u32) -> u32 {
    if (t / BRICK_VOXELS >= lists[LISTS_ACTIVE_COUNT]) {
        return NO_VOXEL;
    }
    let entry = lists[LISTS_HEADER + t / BRICK_VOXELS];
    return brick_voxel(entry, lists[entry_slot_entry(entry)], t % BRICK_VOXELS);
}

// Over this frame's active bricks: the seen voxels from their readout; an unseen one
// whose label is still a readout's from its memory, as the dense schedule decodes it
// (the frame before saw it and this frame does not: `settle` leaves the bricks this frame
// lists to here, so a voxel seen again is decoded once).
@compute @workgroup_size(WG)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
        @builtin(local_invocation_index) local: u32) {
    let voxel = listed_voxel(thread_index(wg, num_wg, local));
    if (voxel == NO_VOXEL) {
        return;
    }
    let seen = obs[channel_count() * voxel_count() + voxel] != 0.0;
    let skips = skips_unseen(fusion_mode());
    // One call of decode_voxel for both cases: lavapipe runs a branch's code for every
    // lane, so two calls would cost two decodes wherever a group of lanes has both.
    let decode = params.flags.x != 0u || seen || (skips && from_readout[voxel] != 0u);
    if (decode) {
        write_label(voxel, decode_voxel(voxel, skips && !seen));
        from_readout[voxel] = u32(skips && seen);
    }
}

// Over the previous frame's active bricks (their list is still here; mark has run),
// COLUMN_VOXELS voxels of a brick column an invocation (their dispatch arguments are
// still the previous frame's too): a voxel that frame saw has the label of its readout;
// unless this frame sees it again its label is its memory's, as the dense schedule
// decodes it. For the bricks this frame does not mark nothing later decodes it, so
// decode it from memory now (this frame leaves its memory alone); the bricks it marks
// are `main`'s. Not needed when every voxel is decoded anyway. The voxels to decode are
// collected first and decoded in a loop, which runs as often as its busiest lane
// needs: a column with nothing to decode (most, and every one of a marked brick) costs
// one masked decode, not one per voxel.
@compute @workgroup_size(WG)
fn settle(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) num_wg: vec3<u32>,
          @builtin(local_invocation_index) local: u32) {
    if (params.flags.x != 0u || !skips_unseen(fusion_mode())) {
        return;
    }
    let t = thread_index(wg, num_wg, local);
    let a = t / (BRICK_VOXELS / COLUMN_VOXELS);
    if (a >= lists[LISTS_PREVIOUS_ACTIVE_COUNT]) {
        return;
    }
    let entry = lists[LISTS_HEADER + a];
    if (marks[brick_index(unpack_brick(entry))] != 0u) {
        return;
    }
    let slot = lists[entry_slot_entry(entry)];
    let first = (t % (BRICK_VOXELS / COLUMN_VOXELS)) * COLUMN_VOXELS;
    var pending = 0u;
    for (var j = 0u; j < COLUMN_VOXELS; j++) {
        let voxel = brick_voxel(entry, slot, first + j);
        if (voxel != NO_VOXEL && obs[channel_count() * voxel_count() + voxel] != 0.0) {
            pending |= 1u << j;
        }
    }
    while (pending != 0u) {
        let voxel = brick_voxel(entry, slot, first + firstTrailingBit(pending));
        pending &= pending - 1u;
        write_label(voxel, decode_voxel(voxel, true));
    }
}
