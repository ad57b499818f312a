//! CPU twin of shaders/decode.wgsl.

use super::fuse::skips_unseen;
use crate::params::{label_words, mode, PassParams, LABELS_PER_WORD, UNOBSERVED};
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
/// The labels come packed four to a u32, voxel i in byte i % 4 (least significant
/// first), as the shader writes them; [`unpack_labels`] gives one byte per voxel.
pub fn decode(p: &PassParams, head: Option<&Head>, readout: &[f32], memory: &[f32], obs: &[f32], confidence: &[f32], aux: &[f32]) -> Vec<u32> {
    let (n, c, k) = (p.voxel_count(), p.channels(), p.classes());
    let skips = skips_unseen(p.mode());
    let r = |voxel: usize, ch: usize| if skips && obs[c * n + voxel] == 0.0 { memory[ch * n + voxel] } else { readout[ch * n + voxel] };
    let labels: Vec<u32> = (0..n)
        .map(|voxel| {
            if !(confidence[voxel] > 0.0) {
                return UNOBSERVED as u32;
            }
            if let Some(head) = head {
                let mut best = (0u32, f32::MIN);
                for class in 0..=k {
                    let mut logit = head.b[class];
                    for ch in 0..c {
                        logit += head.w[class * c + ch] * r(voxel, ch);
                    }
                    if logit > best.1 {
                        best = (class as u32, logit);
                    }
                }
                return best.0;
            }
            if p.mode() == mode::BAYES {
                let mut best = (0u32, f32::MIN);
                for ch in 0..c {
                    if r(voxel, ch) > best.1 {
                        best = (ch as u32, r(voxel, ch));
                    }
                }
                return best.0;
            }
            let mut occupied = 0.0f32;
            for ch in 1..c {
                occupied += r(voxel, ch);
            }
            let is_occupied = if p.mode() == mode::LOGODDS { aux[voxel] > 0.0 } else { occupied > r(voxel, 0) };
            if !is_occupied {
                return 0;
            }
            let mut best = (k as u32 + 1, 0.0f32);
            for class in 1..=k {
                if r(voxel, class) > best.1 {
                    best = (class as u32, r(voxel, class));
                }
            }
            best.0
        })
        .collect();
    let per_word = LABELS_PER_WORD as usize;
    (0..label_words(n)).map(|w| labels[w * per_word..n.min((w + 1) * per_word)].iter().enumerate().fold(0, |word, (i, &l)| word | l << (8 * i))).collect()
}

/// One byte per voxel from the packed words of [`decode`].
pub fn unpack_labels(words: &[u32], voxels: usize) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).take(voxels).collect()
}
