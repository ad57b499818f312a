//! What a mapper does with the bank during one scene, the same on the CPU and the GPU
//! (the mappers only run the pool and upsample passes and hand the results here):
//!
//! 1. Every fused frame: its observation pooled over the key cells becomes a frame key
//!    (`normalize(P pooled + b)`, [`keys::Projection`]: seeded, or the weights' learned
//!    `lmeb.key.*` layer, whichever the bank's layout names).
//! 2. The first fused frame of the scene retrieves: the nearest entry by cosine
//!    similarity, a hit when it is at least the threshold delta. On a hit the mapper
//!    warm-starts (TGI): `h_init = (1 - tau_ret) x_0 + tau_ret F_D(m)` over every voxel
//!    and channel, confidence reset to 0, and then fuses that same frame normally (its
//!    gates see `h_init` as the previous memory). On a miss nothing changes.
//! 3. When the scene ends: the scene key of eq. 7 (normalised mean of the frame keys)
//!    and the token `F_E(h_final)` form a [`SceneMemory`], which the caller writes into
//!    the bank file under its lock ([`SceneMemory::apply`] inside `file::update`).
//!
//! Retrieval reads a snapshot of the bank taken when the scene started; the hit's stamp
//! is refreshed at write-back, in the bank as it is then (found by its key, since other
//! processes may have moved it), so that one lock covers the whole change.

use std::sync::Arc;

use super::keys::{scene_key, Projection};
use crate::weights::KeyWeights;
use super::{Bank, BankConfig, BankLayout, Hit};
use crate::snapshot::{Array, Snapshot};
use crate::Result;

/// Which entry the first frame warm-starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecallMode {
    /// TGI: the nearest entry, when its similarity reaches the threshold.
    Nearest,
    /// Neg-TGI, the ablation of the paper's Table VII: the least similar entry, always,
    /// a deliberately mismatched token. Its stamp is not refreshed.
    Mismatched,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecallOptions {
    pub threshold: f32,
    pub tau_ret: f32,
    pub mode: RecallMode,
}

impl RecallOptions {
    pub fn from_config(config: &BankConfig) -> RecallOptions {
        RecallOptions { threshold: config.threshold, tau_ret: config.tau_ret, mode: RecallMode::Nearest }
    }
}

/// What the first frame's retrieval found.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Recall {
    /// The nearest entry and its similarity (None: an empty bank, or a first frame
    /// that saw nothing and so has no key).
    pub nearest: Option<Hit>,
    /// The entry the memory was warm-started from (None: a miss).
    pub used: Option<Hit>,
    /// Scene id of the entry used.
    pub used_scene: Option<String>,
    /// Its key, to find it again at write-back (Nearest mode only).
    refresh_key: Option<Vec<f32>>,
}

/// A scene's contribution to the bank, ready to be written.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMemory {
    /// Unit norm (eq. 7).
    pub key: Vec<f32>,
    /// `F_E(h_final)`: C x token cells, channel-major.
    pub token: Vec<f32>,
    /// Set by the caller (memocc run: the scene folder's name).
    pub scene_id: String,
    /// Frames whose keys went into `key`.
    pub frames: usize,
    refresh_key: Option<Vec<f32>>,
}

/// What a write-back did.
#[derive(Clone, Debug, PartialEq)]
pub struct WriteBack {
    pub entry: usize,
    /// Scene id of the least recently used entry overwritten, when the bank was full.
    pub replaced: Option<String>,
    /// The entry whose stamp the hit refreshed, when it is still in the bank.
    pub refreshed: Option<usize>,
    pub entries: usize,
}

impl SceneMemory {
    /// Refresh the hit's stamp (if its entry is still there), then insert: append below
    /// capacity, else overwrite the least recently used entry (never the one just
    /// refreshed, which now has the newest stamp).
    pub fn apply(&self, bank: &mut Bank) -> Result<WriteBack> {
        self.apply_with_capacity(bank, None)
    }

    /// [`Self::apply`] that also changes the bank's capacity (`--bank-capacity`) between
    /// the refresh and the insert, so a shrink evicts the least recently used entries
    /// and never the one this scene was warm-started from (with a capacity of one, the
    /// new entry then takes its place, as any insert into a full bank would).
    pub fn apply_with_capacity(&self, bank: &mut Bank, capacity: Option<usize>) -> Result<WriteBack> {
        let mut refreshed = self.refresh_key.as_deref().and_then(|k| bank.find_key(k));
        if let Some(i) = refreshed {
            bank.touch(i);
        }
        if let Some(c) = capacity.filter(|&c| c != bank.capacity()) {
            bank.set_capacity(c)?;
            // Entries moved down: find the refreshed one again (it has the newest stamp).
            refreshed = refreshed.and_then(|_| self.refresh_key.as_deref().and_then(|k| bank.find_key(k)));
        }
        let (entry, replaced) = bank.insert(&self.key, self.token.clone(), &self.scene_id)?;
        // An overwrite can only have hit the refreshed entry if the bank holds one entry.
        let refreshed = refreshed.filter(|&i| i != entry || replaced.is_none());
        Ok(WriteBack { entry, replaced, refreshed, entries: bank.len() })
    }
}

impl std::fmt::Debug for BankSession {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BankSession").field("entries", &self.bank.len()).field("options", &self.options).field("frames", &self.frames).field("recall", &self.recall).finish()
    }
}

pub struct BankSession {
    bank: Arc<Bank>,
    options: RecallOptions,
    projection: Projection,
    frame_keys: Vec<Vec<f32>>,
    frames: usize,
    recall: Option<Recall>,
}

impl BankSession {
    /// A session retrieving from `bank` for a mapper whose grid and channels give
    /// `layout`, whose weights carry the key layer `learned` (if any); refused when the
    /// bank was made for another layout or its keys by another projection.
    pub fn new(bank: Arc<Bank>, layout: &BankLayout, options: RecallOptions, learned: Option<&KeyWeights>) -> Result<BankSession> {
        bank.layout().check_same(layout, "(the bank given to the mapper)")?;
        if !(0.0..=1.0).contains(&options.tau_ret) || !(-1.0..=1.0).contains(&options.threshold) {
            return Err(crate::Error::Config(format!("memory bank: tau_ret {} must be in [0, 1] and the threshold {} in [-1, 1]", options.tau_ret, options.threshold)));
        }
        let projection = layout.projection(learned)?;
        Ok(BankSession { bank, options, projection, frame_keys: Vec::new(), frames: 0, recall: None })
    }

    pub fn layout(&self) -> &BankLayout {
        self.bank.layout()
    }

    pub fn options(&self) -> &RecallOptions {
        &self.options
    }

    pub fn bank(&self) -> &Bank {
        &self.bank
    }

    /// Whether the next frame is the scene's first (the one that retrieves).
    pub fn awaits_first_frame(&self) -> bool {
        self.recall.is_none()
    }

    /// One fused frame's pooled observation (C x key cells). For the scene's first
    /// frame, retrieve: returns the token to warm-start from, or None on a miss.
    pub fn frame(&mut self, pooled: &[f32]) -> Result<Option<Vec<f32>>> {
        let key = self.projection.key(pooled);
        self.frames += 1;
        let first = self.recall.is_none();
        let mut token = None;
        if first {
            let nearest = key.as_deref().and_then(|k| self.bank.nearest(k));
            let used = match self.options.mode {
                RecallMode::Nearest => nearest.clone().filter(|h| h.similarity >= self.options.threshold),
                RecallMode::Mismatched => key.as_deref().and_then(|k| self.bank.farthest(k)),
            };
            if let Some(hit) = &used {
                token = Some(self.bank.token(hit.entry)?);
            }
            let refresh_key = used.as_ref().filter(|_| self.options.mode == RecallMode::Nearest).map(|h| self.bank.key(h.entry).to_vec());
            let used_scene = used.as_ref().map(|h| self.bank.scene_id(h.entry).to_string());
            self.recall = Some(Recall { nearest, used, used_scene, refresh_key });
        }
        if let Some(k) = key {
            self.frame_keys.push(k);
        }
        Ok(token)
    }

    /// The session's progress into `s` (the bank itself stays where it is: a resumed
    /// run attaches a session on the same bank file and restores this into it).
    pub fn snapshot(&self, s: &mut Snapshot) {
        s.put("bank.frame_keys", Array::F32(self.frame_keys.concat()));
        s.set("bank.frame_key_count", self.frame_keys.len());
        s.set("bank.frames", self.frames);
        s.set("bank.recall", &self.recall);
    }

    pub fn restore(&mut self, s: &mut Snapshot) -> Result<()> {
        let count: usize = s.get("bank.frame_key_count")?;
        let keys = s.take_f32("bank.frame_keys", None)?;
        let frame_keys = match keys.len().checked_div(count) {
            Some(len) if len > 0 && len * count == keys.len() => keys.chunks_exact(len).map(<[f32]>::to_vec).collect(),
            None if keys.is_empty() => Vec::new(),
            _ => return Err(crate::Error::Checkpoint { origin: s.origin.clone(), problem: format!("{} key values do not split into {count} frame keys", keys.len()) }),
        };
        let (frames, recall) = (s.get("bank.frames")?, s.get("bank.recall")?);
        self.frame_keys = frame_keys;
        self.frames = frames;
        self.recall = recall;
        Ok(())
    }

    /// What the first frame's retrieval found (None before the first frame).
    pub fn recall(&self) -> Option<&Recall> {
        self.recall.as_ref()
    }

    /// End of the scene: the scene key (eq. 7) and `token = F_E(h_final)`. None when no
    /// frame saw anything (there is nothing to remember).
    pub fn finish(self, token: Vec<f32>) -> Option<SceneMemory> {
        let key = scene_key(self.frame_keys.iter().map(Vec::as_slice))?;
        let refresh_key = self.recall.and_then(|r| r.refresh_key);
        Some(SceneMemory { key, token, scene_id: String::new(), frames: self.frame_keys.len(), refresh_key })
    }
}
