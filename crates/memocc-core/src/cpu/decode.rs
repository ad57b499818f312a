//! CPU twin of shaders/decode.wgsl.

use rayon::prelude::*;

use super::fuse::{skips_unseen, support_channels};
use crate::brick_slots::SlotTable;
use crate::params::{mode, PassParams, LABELS_PER_WORD, UNOBSERVED};
use crate::weights::Head;

/// Per voxel label: 0 free, 1..=K a class, K + 1 occupied with unknown class,
/// 255 never observed (`c = 0`).
///
/// With a head: `argmax(Conv3d(C -> K+1, 1x1x1)(r))` over 0..=K. Without one, the
/// evidence argmax: occupied when the occupied evidence (channels 1..C) exceeds the free
/// evidence (channel 0), or for `logodds` when the log-odds are positive; the label is
/// the strongest class, K + 1 when no class has evidence. `bayes` holds log-scores, so
/// it takes the plain argmax over every channel.
///
/// r is the readout where the frame saw the voxel, else the memory, which fuse left equal
/// to it without writing the readout (`fuse::skips_unseen`); `obs` gives v.
///
/// The labels are packed four to a u32, voxel i in byte i % 4 (least significant
/// first), as the shader writes them; [`unpack_labels`] gives one byte per voxel.
///
/// Runs over the active bricks (bricks in parallel, rayon) and rewrites the label of
/// each voxel the frame sees, or of every voxel of them when `PassParams::every_brick`;
/// a voxel not seen keeps its label, since in the modes that leave it alone nothing it is
/// decoded from changed.
#[allow(clippy::too_many_arguments)]
pub fn decode(p: &PassParams, slots: &SlotTable, active: &[u32], head: Option<&Head>, readout: &[f32], memory: &[f32], support: &[u32], obs: &[f32], confidence: &[f32], aux: &[f32], labels: &mut [u32]) {
    let (n, c) = (p.voxel_count(), p.channels());
    let decoded: Vec<(usize, u32)> = active
        .par_iter()
        .flat_map_iter(|&brick| {
            slots
                .brick_voxels(brick)
                .filter_map(|(voxel, _)| {
                    let seen = obs[c * n + voxel] != 0.0;
                    let from_memory = skips_unseen(p.mode()) && !seen;
                    (p.every_brick() || seen).then(|| (voxel, decode_voxel(p, head, if from_memory { memory } else { readout }, support, confidence, aux, voxel)))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    write_labels(&decoded, labels);
}

/// The shader's `settle`, before `active_bricks::reset` and over the previous frame's
/// active bricks: the voxels that frame saw are decoded from their memory, the label
/// they have unless this frame sees them again (a voxel's readout is its memory where
/// the frame does not see it). Nothing to do when every voxel is decoded anyway.
#[allow(clippy::too_many_arguments)]
pub fn settle(p: &PassParams, slots: &SlotTable, previous: &[u32], head: Option<&Head>, memory: &[f32], support: &[u32], obs: &[f32], confidence: &[f32], aux: &[f32], labels: &mut [u32]) {
    if p.every_brick() || !skips_unseen(p.mode()) {
        return;
    }
    let (n, c) = (p.voxel_count(), p.channels());
    let seen: Vec<usize> = previous.iter().flat_map(|&b| slots.brick_voxels(b)).map(|(voxel, _)| voxel).filter(|&voxel| obs[c * n + voxel] != 0.0).collect();
    let decoded: Vec<(usize, u32)> = seen.into_par_iter().map(|voxel| (voxel, decode_voxel(p, head, memory, support, confidence, aux, voxel))).collect();
    write_labels(&decoded, labels);
}

fn write_labels(decoded: &[(usize, u32)], labels: &mut [u32]) {
    let per_word = LABELS_PER_WORD as usize;
    for &(voxel, label) in decoded {
        let shift = 8 * (voxel % per_word);
        let word = &mut labels[voxel / per_word];
        *word = (*word & !(0xFF << shift)) | label << shift;
    }
}

/// The label of one voxel from `r` (C x N: the readout, or the memory), walking the
/// channels of its support: r is zero outside it (the readout is not written there).
fn decode_voxel(p: &PassParams, head: Option<&Head>, r: &[f32], support: &[u32], confidence: &[f32], aux: &[f32], voxel: usize) -> u32 {
    let (n, c, k) = (p.voxel_count(), p.channels(), p.classes());
    let r = |ch: usize| r[ch * n + voxel];
    if !(confidence[voxel] > 0.0) {
        return UNOBSERVED as u32;
    }
    let channels = || support_channels(support, n, voxel);
    if let Some(head) = head {
        let mut best = (0u32, f32::MIN);
        for class in 0..=k {
            let mut logit = head.b[class];
            for ch in channels() {
                logit += head.w[class * c + ch] * r(ch);
            }
            if logit > best.1 {
                best = (class as u32, logit);
            }
        }
        return best.0;
    }
    if p.mode() == mode::BAYES {
        let mut best = (0u32, f32::MIN);
        for ch in channels() {
            if r(ch) > best.1 {
                best = (ch as u32, r(ch));
            }
        }
        return best.0;
    }
    // One walk over the channels, as the shader's.
    let (mut free, mut occupied) = (0.0f32, 0.0f32);
    let mut best = (k as u32 + 1, 0.0f32);
    for ch in channels() {
        if ch == 0 {
            free = r(0);
            continue;
        }
        occupied += r(ch);
        if ch <= k && r(ch) > best.1 {
            best = (ch as u32, r(ch));
        }
    }
    let is_occupied = if p.mode() == mode::LOGODDS { aux[voxel] > 0.0 } else { occupied > free };
    if !is_occupied {
        return 0;
    }
    best.0
}

/// One byte per voxel from the packed words of [`decode`].
pub fn unpack_labels(words: &[u32], voxels: usize) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).take(voxels).collect()
}
