//! CPU twin of shaders/fuse.wgsl: the memory update of every fusion mode and the readout.

use rayon::prelude::*;

use super::BrickWrites;
use crate::brick_slots::SlotTable;
use crate::params::{mode, PassParams};

/// Bayes (Kimera-Semantics) log-likelihoods of the observed class and of the others.
pub const LN_HIT: f32 = -0.105_360_52; // ln 0.9
pub const LN_MISS: f32 = -std::f32::consts::LN_10; // ln 0.1
/// OctoMap's occupancy log-odds: hit, miss, clamp.
pub const LOGODDS_HIT: f32 = 0.85;
pub const LOGODDS_MISS: f32 = -0.4;
pub const LOGODDS_MIN: f32 = -2.0;
pub const LOGODDS_MAX: f32 = 3.5;

/// What persists between frames. `memory` is h (C x N), `confidence` c (N), `aux` the
/// occupancy log-odds of `logodds` (N), `ring` the last W observations of `window:W`
/// ((C + 1) x N per slot, x then v), `support` the channels of each voxel's memory that
/// may be non-zero ([`support_words`] planes of N, bit k % 32 of word k / 32 for channel
/// k; h is exactly zero outside it), so that gates, fuse and decode walk those channels
/// only: a voxel's memory holds the few classes it was ever seen as, of K = 80.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryState {
    pub memory: Vec<f32>,
    pub confidence: Vec<f32>,
    pub aux: Vec<f32>,
    pub ring: Vec<f32>,
    pub support: Vec<u32>,
}

impl MemoryState {
    /// The state before the first frame; `sparse` (`FusionMode::sparse_support`): an
    /// empty support, else every channel (modes whose memory is not sparse).
    pub fn empty(voxels: usize, channels: usize, window: usize, sparse: bool) -> Self {
        MemoryState {
            memory: vec![0.0; channels * voxels],
            confidence: vec![0.0; voxels],
            aux: vec![0.0; voxels],
            ring: vec![0.0; window * (channels + 1) * voxels],
            support: full_support(voxels, channels, !sparse),
        }
    }

    /// The support of a memory given from outside (`load_state`, a warm start):
    /// [`derive_support`].
    pub fn derive_support(&mut self, voxels: usize, channels: usize, sparse: bool) {
        self.support = derive_support(&self.memory, voxels, channels, sparse);
    }
}

/// The support of `memory` (C x N): the channels that are non-zero, or every channel
/// when not `sparse`.
pub fn derive_support(memory: &[f32], voxels: usize, channels: usize, sparse: bool) -> Vec<u32> {
    let mut support = full_support(voxels, channels, !sparse);
    if sparse {
        for k in 0..channels {
            for voxel in 0..voxels {
                if memory[k * voxels + voxel] != 0.0 {
                    support[(k / 32) * voxels + voxel] |= 1 << (k % 32);
                }
            }
        }
    }
    support
}

/// Words of one voxel's channel support: ceil(C / 32).
pub fn support_words(channels: usize) -> usize {
    channels.div_ceil(32)
}

/// Support planes with every channel set (`all`), or none.
pub fn full_support(voxels: usize, channels: usize, all: bool) -> Vec<u32> {
    let mut support = vec![0u32; support_words(channels) * voxels];
    if all {
        for (w, plane) in support.chunks_mut(voxels.max(1)).enumerate() {
            let bits = (channels - 32 * w).min(32);
            plane.fill(if bits == 32 { u32::MAX } else { (1 << bits) - 1 });
        }
    }
    support
}

/// The channels set in a voxel's support words (planes of `n`), ascending. Mirrors the
/// bit walks of gates.wgsl, fuse.wgsl and decode.wgsl.
pub fn support_channels(support: &[u32], n: usize, voxel: usize) -> impl Iterator<Item = usize> + '_ {
    let words = support.len() / n.max(1);
    (0..words).flat_map(move |w| {
        let mut bits = support[w * n + voxel];
        std::iter::from_fn(move || {
            if bits == 0 {
                return None;
            }
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            Some(32 * w + k)
        })
    })
}

/// Whether a voxel the frame does not see (v = 0) is left alone in `mode`: its memory,
/// confidence and log-odds do not change and its readout equals its memory, so fuse
/// skips it (readout stays 0) and decode reads its memory (`decode::decode`). Not
/// `smec-no-memory` (its confidence is this frame's v) nor `window:N` (its ring moves).
pub fn skips_unseen(fusion_mode: u32) -> bool {
    !matches!(fusion_mode, mode::NO_MEMORY | mode::WINDOW)
}

/// Update the state in place and write the readout r (C x N) that decode reads, over
/// the voxels of the active bricks, bricks in parallel (rayon); the voxels that
/// [`skips_unseen`] leaves alone are not touched (their readout is not written).
/// (paper eqs. 3-5): `h = v (alpha x + (1 - alpha) h') + (1 - v) h'`,
/// `y = (1 - beta) x + beta h'`, `c = clamp(c' + v, 0, c_max)`, and the readout
/// `r = v y + (1 - v) h`: eq. 4 alone would read every voxel the frame does not see as
/// the current (empty) observation, so unseen voxels read their memory instead.
/// x counts as zero where v is (lift writes no x there).
///
/// With a sparse support (`PassParams::sparse_support`) a seen voxel's channels are those
/// of its support and of this frame's x (`xsupport`, from lift): elsewhere h and x are
/// zero and stay so, and the readout is not written (decode walks the support). The new
/// support is their union. Other modes walk every channel.
#[allow(clippy::too_many_arguments)]
pub fn fuse(p: &PassParams, slots: &SlotTable, active: &[u32], obs: &[f32], xsupport: &[u32], gates: &[f32], state: &mut MemoryState, readout: &mut [f32]) {
    let (n, c) = (p.voxel_count(), p.channels());
    let c_max = p.memory[1];
    let m = p.mode();
    let words = support_words(c);
    let (memory, confidence) = (BrickWrites::new(&mut state.memory), BrickWrites::new(&mut state.confidence));
    let (aux, ring, readout) = (BrickWrites::new(&mut state.aux), BrickWrites::new(&mut state.ring), BrickWrites::new(readout));
    let support = BrickWrites::new(&mut state.support);
    active.par_iter().for_each(|&brick| {
        let mut union = vec![0u32; words];
        let mut channels: Vec<usize> = Vec::with_capacity(c);
        for (voxel, _) in slots.brick_voxels(brick) {
            let v = obs[c * n + voxel];
            if v == 0.0 && skips_unseen(m) {
                continue;
            }
            channels.clear();
            if p.sparse_support() {
                for (w, word) in union.iter_mut().enumerate() {
                    *word = support.get(w * n + voxel) | xsupport[w * n + voxel];
                    support.set(w * n + voxel, *word);
                }
                channels.extend(support_channels(&union, 1, 0));
            } else {
                channels.extend(0..c);
            }
            let c_prev = confidence.get(voxel);
            // With sparse supports x off its support is zero (lift may not have written it
            // there); else x is written in full (by lift, or project_vote, which keeps none).
            let off_support = |k: usize| p.sparse_support() && xsupport[(k / 32) * n + voxel] >> (k % 32) & 1 == 0;
            let x = |k: usize| if v == 0.0 || off_support(k) { 0.0 } else { obs[k * n + voxel] };
            match m {
                mode::SMEC | mode::NO_CONFIDENCE | mode::WRITE_ONLY | mode::FIXED_BETA | mode::MEAN | mode::LAST => {
                    let (alpha, beta) = match m {
                        mode::MEAN => (1.0 / (c_prev + 1.0), 0.0),
                        mode::LAST => (1.0, 0.0),
                        _ => (gates[voxel], gates[n + voxel]),
                    };
                    let memory_readout = matches!(m, mode::WRITE_ONLY | mode::MEAN | mode::LAST);
                    for &k in &channels {
                        let h_prev = memory.get(k * n + voxel);
                        let h = v * (alpha * x(k) + (1.0 - alpha) * h_prev) + (1.0 - v) * h_prev;
                        let y = (1.0 - beta) * x(k) + beta * h_prev;
                        memory.set(k * n + voxel, h);
                        readout.set(k * n + voxel, if memory_readout { h } else { v * y + (1.0 - v) * h });
                    }
                }
                mode::NO_MEMORY => {
                    for k in 0..c {
                        memory.set(k * n + voxel, 0.0);
                        readout.set(k * n + voxel, v * x(k));
                    }
                }
                mode::WINDOW => {
                    let (len, slot) = (p.window[0] as usize, p.window[1] as usize);
                    let slot_size = (c + 1) * n;
                    for k in 0..c {
                        ring.set(slot * slot_size + k * n + voxel, x(k));
                    }
                    ring.set(slot * slot_size + c * n + voxel, v);
                    let mut seen = 0.0f32;
                    for s in 0..len {
                        seen += ring.get(s * slot_size + c * n + voxel);
                    }
                    for k in 0..c {
                        let mut sum = 0.0f32;
                        for s in 0..len {
                            let base = s * slot_size;
                            sum += ring.get(base + c * n + voxel) * ring.get(base + k * n + voxel);
                        }
                        // Not seen in the window: keep the last estimate rather than forget the voxel.
                        let h = if seen > 0.0 { sum / seen } else { memory.get(k * n + voxel) };
                        memory.set(k * n + voxel, h);
                        readout.set(k * n + voxel, h);
                    }
                }
                mode::VOTE | mode::BAYES | mode::LOGODDS => {
                    // Per point: w points (1 for a free view) with class shares x.
                    let w = obs[(c + 1) * n + voxel];
                    for &k in &channels {
                        let add = if m == mode::BAYES { x(k) * LN_HIT + (1.0 - x(k)) * LN_MISS } else { x(k) };
                        let h = memory.get(k * n + voxel) + v * w * add;
                        memory.set(k * n + voxel, h);
                        readout.set(k * n + voxel, h);
                    }
                    if m == mode::LOGODDS {
                        let mut occupied = 0.0f32;
                        for &k in channels.iter().filter(|&&k| k >= 1) {
                            occupied += x(k);
                        }
                        // x[0] is zero off the walk (lift may not have written it).
                        let free = if channels.first() == Some(&0) { x(0) } else { 0.0 };
                        let step = if occupied > free { LOGODDS_HIT } else { LOGODDS_MISS };
                        aux.set(voxel, (aux.get(voxel) + v * step).clamp(LOGODDS_MIN, LOGODDS_MAX));
                    }
                }
                _ => unreachable!("fusion mode code {m} is not defined"),
            }
            confidence.set(voxel, if m == mode::NO_MEMORY { v } else { (c_prev + v).clamp(0.0, c_max) });
        }
    });
}
