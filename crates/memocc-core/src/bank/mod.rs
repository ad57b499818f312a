//! The long-term memory bank, LmeB (docs/ARCHITECTURE.md section 5): entries `(k_i, m_i)` of a
//! unit-norm key and a compressed scene token, with a last-use stamp and a scene id;
//! retrieval by cosine similarity at the first frame of a scene, and write-back with
//! least-recently-used replacement when a scene ends.
//!
//! - [`keys`]: the seeded projection, normalisation, the scene key of eq. 7.
//! - [`search`]: exact nearest-key search that stays fast at a million entries.
//! - [`file`]: the bank file (safetensors + JSON metadata), validated, saved
//!   atomically, updated under an advisory lock, tokens read from the file on demand.
//! - [`session`]: what a mapper does with a bank during one scene.
//!
//! Stamps are a logical clock, not wall time: every use (an insert, a hit) takes the
//! next tick, `max(stamps) + 1`, so the order is exact, immune to clock changes, and the
//! same whichever process made it.

pub mod file;
pub mod keys;
pub mod search;
pub mod session;

use std::sync::Arc;

use crate::cpu::pool::{ResampleParams, NO_WEIGHT};
use crate::{Error, FusionMode, GridSpec, Result};

pub use session::{BankSession, Recall, RecallMode, RecallOptions, SceneMemory};

/// Defaults of docs/ARCHITECTURE.md section 5.
pub const DEFAULT_CAPACITY: usize = 300;
pub const DEFAULT_THRESHOLD: f32 = 0.72;
pub const DEFAULT_TAU_RET: f32 = 0.5;
pub const DEFAULT_KEY_CELLS: [u32; 3] = [4, 4, 2];
pub const DEFAULT_KEY_DIM: usize = 256;
pub const DEFAULT_TOKEN_FACTOR: [u32; 3] = [4, 4, 4];
/// Largest key the bank takes: the error bound of [`search`] stays far below any useful
/// similarity gap up to here.
pub const MAX_KEY_DIM: usize = 4096;

/// What a bank is asked to do. `threshold` and `tau_ret` act at run time only; the rest
/// shape the keys and tokens and is recorded in the bank file.
#[derive(Clone, Debug, PartialEq)]
pub struct BankConfig {
    /// M_max: entries kept; past it the least recently used one is overwritten.
    pub capacity: usize,
    /// delta: a retrieval hits when the best cosine similarity is at least this.
    pub threshold: f32,
    /// tau_ret of the warm start `h_init = (1 - tau_ret) x_0 + tau_ret F_D(m)`.
    pub tau_ret: f32,
    /// Coarse cells per axis the frame's observation is pooled over for its key.
    pub key_cells: [u32; 3],
    /// Dk.
    pub key_dim: usize,
    /// The projection of the pooled observation onto a key.
    pub key_source: keys::KeySource,
    /// Voxels per token cell along each axis (F_E pools by this).
    pub token_factor: [u32; 3],
}

impl Default for BankConfig {
    fn default() -> Self {
        BankConfig {
            capacity: DEFAULT_CAPACITY,
            threshold: DEFAULT_THRESHOLD,
            tau_ret: DEFAULT_TAU_RET,
            key_cells: DEFAULT_KEY_CELLS,
            key_dim: DEFAULT_KEY_DIM,
            key_source: keys::KeySource::Gaussian { seed: keys::DEFAULT_PROJECTION_SEED },
            token_factor: DEFAULT_TOKEN_FACTOR,
        }
    }
}

impl BankConfig {
    /// The keys of a new bank for weights carrying `key`: the learned layer (and its Dk)
    /// when there is one, else the default seeded projection.
    pub fn with_learned_key(mut self, key: Option<&crate::weights::KeyWeights>) -> BankConfig {
        self.key_source = keys::KeySource::for_weights(key);
        self.key_dim = key.map_or(DEFAULT_KEY_DIM, |k| k.outputs());
        self
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |what: String| Err(Error::Config(format!("memory bank: {what}")));
        if self.capacity == 0 {
            return bad("capacity must be at least 1".into());
        }
        if !(-1.0..=1.0).contains(&self.threshold) {
            return bad(format!("threshold {} must be a cosine similarity in [-1, 1]", self.threshold));
        }
        if !(0.0..=1.0).contains(&self.tau_ret) {
            return bad(format!("tau_ret {} must be in [0, 1]", self.tau_ret));
        }
        if self.key_dim == 0 || self.key_dim > MAX_KEY_DIM {
            return bad(format!("key dimension {} must be 1..={MAX_KEY_DIM}", self.key_dim));
        }
        if self.key_cells.contains(&0) || self.token_factor.contains(&0) {
            return bad(format!("key cells {:?} and token factor {:?} must be at least 1 per axis", self.key_cells, self.token_factor));
        }
        Ok(())
    }
}

/// Whether a fusion mode's memory is an evidence estimate that a token can warm-start.
/// Window recomputes its memory from the ring, no-memory keeps none, and vote, bayes
/// and logodds hold counts and log-likelihoods, which a pooled token does not mean.
pub fn supports(mode: FusionMode) -> bool {
    matches!(
        mode,
        FusionMode::Smec | FusionMode::SmecNoConfidence | FusionMode::SmecWriteOnly | FusionMode::SmecFixedBeta | FusionMode::Mean | FusionMode::Last
    )
}

/// The refusal of a bank for a mode it cannot warm-start ([`supports`]).
pub fn check_mode(mode: FusionMode) -> Result<()> {
    if supports(mode) {
        return Ok(());
    }
    Err(Error::Config(format!(
        "fusion mode {mode} keeps no memory estimate a bank token can warm-start; use smec, smec-no-confidence, smec-write-only, smec-fixed-beta, mean or last"
    )))
}

/// Everything that fixes the shape and meaning of keys and tokens: a bank made with one
/// layout is refused by a mapper with another.
#[derive(Clone, Debug, PartialEq)]
pub struct BankLayout {
    pub grid: GridSpec,
    /// C of the mapper whose memory the tokens pool.
    pub channels: u32,
    pub key_cells: [u32; 3],
    pub key_dim: usize,
    pub key_source: keys::KeySource,
    pub token_factor: [u32; 3],
}

impl BankLayout {
    pub fn new(grid: GridSpec, channels: u32, config: &BankConfig) -> Result<BankLayout> {
        config.validate()?;
        grid.validate()?;
        // cell_start computes j * n in u32: keep it far from overflow.
        if grid.dims.iter().any(|&d| d > 65_535) {
            return Err(Error::Config(format!("memory bank: grid {:?} has an axis over 65535 voxels", grid.dims)));
        }
        if (0..3).any(|a| config.key_cells[a] > grid.dims[a]) {
            return Err(Error::Config(format!("memory bank: {:?} key cells do not fit a {:?} grid (at most one cell per voxel)", config.key_cells, grid.dims)));
        }
        let layout = BankLayout {
            grid,
            channels,
            key_cells: config.key_cells,
            key_dim: config.key_dim,
            key_source: config.key_source,
            token_factor: config.token_factor,
        };
        if layout.token_len() == 0 || channels == 0 {
            return Err(Error::Config("memory bank: a token needs at least one channel".into()));
        }
        Ok(layout)
    }

    /// Cells of the token grid: `ceil(n / factor)` per axis.
    pub fn token_dims(&self) -> [u32; 3] {
        [0, 1, 2].map(|a| self.grid.dims[a].div_ceil(self.token_factor[a]))
    }

    /// Dm = C x token cells.
    pub fn token_len(&self) -> usize {
        // Saturating, as GridSpec::voxel_count: usize is 32 bits on wasm32.
        self.token_dims().iter().fold(self.channels as usize, |n, &d| n.saturating_mul(d as usize))
    }

    /// Floats of a pooled observation, the input of the key projection: C x key cells.
    pub fn pooled_len(&self) -> usize {
        self.key_cells.iter().fold(self.channels as usize, |n, &d| n.saturating_mul(d as usize))
    }

    /// The key projection of this layout: the seeded one, or `learned` (the mapper's
    /// weights' `lmeb.key.*` layer) when the layout names it; refused when the layout's
    /// keys come from a layer the weights do not carry, or the layer does not fit.
    pub fn projection(&self, learned: Option<&crate::weights::KeyWeights>) -> Result<keys::Projection> {
        let refuse = |problem: String| Err(Error::BankMismatch { origin: "(the bank's key projection)".into(), problem });
        let projection = match self.key_source {
            keys::KeySource::Gaussian { seed } => keys::Projection::gaussian(self.pooled_len(), self.key_dim, seed),
            keys::KeySource::Learned { .. } => {
                let Some(key) = learned else {
                    return refuse(format!("the bank's keys come from a {}, and the mapper's weights carry no lmeb.key layer", self.key_source));
                };
                keys::Projection::learned(key)
            }
        };
        if projection.source != self.key_source {
            return refuse(format!("the bank's keys come from a {}, the mapper's weights carry a {}", self.key_source, projection.source));
        }
        if (projection.inputs, projection.outputs) != (self.pooled_len(), self.key_dim) {
            return refuse(format!(
                "the learned key layer maps {} inputs to {}, the bank needs C x key cells = {} inputs and Dk = {}",
                projection.inputs, projection.outputs, self.pooled_len(), self.key_dim
            ));
        }
        Ok(projection)
    }

    /// A frame's pooled observation from its observation planes in grid order (x, then
    /// v at plane C, as `Intermediates::dense_obs` gives them): the same sums, in the
    /// same order, as the mapper's brick-major pool.
    pub fn pool_dense_observation(&self, dense_obs: &[f32]) -> Vec<f32> {
        let mut p = ResampleParams::new(self.grid.dims, self.key_cells, self.channels);
        p.planes[1] = self.channels;
        crate::cpu::pool::pool(&p, dense_obs)
    }

    /// The warm start of a memory whose token is `F_E(memory)`, in grid order as the
    /// dense training grids hold it: `(1 - tau_ret) x_0 + tau_ret F_D(F_E(memory))`
    /// (memory and observation channel-major, C planes of N; the observation's v plane,
    /// if any, is not read). The same passes as the mapper's, over C-order planes.
    pub fn warm_start_dense(&self, memory: &[f32], observation: &[f32], tau_ret: f32) -> Vec<f32> {
        let mut pool = ResampleParams::new(self.grid.dims, self.token_dims(), self.channels);
        pool.planes[1] = NO_WEIGHT;
        let token = crate::cpu::pool::pool(&pool, memory);
        let mut up = ResampleParams::new(self.grid.dims, self.token_dims(), self.channels);
        (up.planes[3], up.scale[3]) = (1, tau_ret);
        crate::cpu::upsample::upsample(&up, &token, Some(observation))
    }

    /// Pool pass of a frame's key: the observation planes (x, then v at plane C)
    /// weighted by v, into floats `slot * pooled_len ..` of the output.
    pub fn key_pool_params(&self, slot: usize) -> ResampleParams {
        let mut p = ResampleParams::new(self.grid.dims, self.key_cells, self.channels).brick_major();
        p.planes[1] = self.channels;
        p.planes[2] = (slot * self.pooled_len()) as u32;
        p
    }

    /// Pool pass of `F_E`: the memory, unweighted, by the token factor.
    pub fn token_pool_params(&self) -> ResampleParams {
        let mut p = ResampleParams::new(self.grid.dims, self.token_dims(), self.channels).brick_major();
        p.planes[1] = NO_WEIGHT;
        p
    }

    /// Upsample pass of `F_D`; with `tau_ret`, blended with the observation into h_init.
    pub fn upsample_params(&self, tau_ret: Option<f32>) -> ResampleParams {
        let mut p = ResampleParams::new(self.grid.dims, self.token_dims(), self.channels).brick_major();
        if let Some(tau) = tau_ret {
            p.planes[3] = 1;
            p.scale[3] = tau;
        }
        p
    }

    /// The refusal of a bank made for another mapper, naming every difference.
    pub fn check_same(&self, other: &BankLayout, origin: &str) -> Result<()> {
        let mut problems = Vec::new();
        if self.grid != other.grid {
            problems.push(format!("grid {:?} vs the mapper's {:?}", self.grid, other.grid));
        }
        if self.channels != other.channels {
            problems.push(format!("C = {} channels vs the mapper's {}", self.channels, other.channels));
        }
        if self.key_cells != other.key_cells || self.key_dim != other.key_dim || self.key_source != other.key_source {
            problems.push(format!(
                "keys of {:?} cells, Dk {}, {} vs the mapper's {:?}, {}, {}",
                self.key_cells, self.key_dim, self.key_source, other.key_cells, other.key_dim, other.key_source
            ));
        }
        if self.token_factor != other.token_factor {
            problems.push(format!("token pooling by {:?} vs the mapper's {:?}", self.token_factor, other.token_factor));
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::BankMismatch { origin: origin.to_string(), problem: problems.join("; ") })
        }
    }
}

/// Where an entry's token lives: still in the loaded file (read on demand, file.rs) or
/// in memory (written since the load).
#[derive(Clone, Debug)]
pub(crate) enum Token {
    Stored(usize),
    Owned(Arc<[f32]>),
}

/// A bank in memory. Keys (f32 and their 8-bit scan copy), stamps and scene ids are
/// resident; tokens stay in the file until asked for.
#[derive(Clone, Debug)]
pub struct Bank {
    layout: BankLayout,
    capacity: usize,
    keys: Vec<f32>,
    index: search::Index,
    stamps: Vec<u64>,
    scene_ids: Vec<String>,
    tokens: Vec<Token>,
    stored: Option<file::StoredTokens>,
    /// The largest stamp in use (0 for an empty bank): kept so a tick is O(1).
    clock: u64,
}

/// A retrieval's answer.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Hit {
    pub entry: usize,
    pub similarity: f32,
}

impl Bank {
    pub fn new(layout: BankLayout, capacity: usize) -> Bank {
        Bank { index: search::Index::new(layout.key_dim), layout, capacity: capacity.max(1), keys: Vec::new(), stamps: Vec::new(), scene_ids: Vec::new(), tokens: Vec::new(), stored: None, clock: 0 }
    }

    pub fn layout(&self) -> &BankLayout {
        &self.layout
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn len(&self) -> usize {
        self.stamps.len()
    }
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }
    pub fn key(&self, entry: usize) -> &[f32] {
        let d = self.layout.key_dim;
        &self.keys[entry * d..(entry + 1) * d]
    }
    pub fn stamp(&self, entry: usize) -> u64 {
        self.stamps[entry]
    }
    pub fn stamps(&self) -> &[u64] {
        &self.stamps
    }
    pub fn scene_id(&self, entry: usize) -> &str {
        &self.scene_ids[entry]
    }

    /// The token of an entry (read from its file if it came from one: an error there,
    /// a file replaced under a network mount say, is returned, never a fault).
    /// A token with a non-finite value is refused here, where it is first read, so that
    /// a million-entry bank loads without reading its tokens.
    pub fn token(&self, entry: usize) -> Result<Vec<f32>> {
        let values = match &self.tokens[entry] {
            Token::Owned(t) => t.to_vec(),
            Token::Stored(row) => self.stored.as_ref().expect("stored tokens come with their store").row(*row)?,
        };
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            let origin = self.stored.as_ref().map(|m| m.origin.clone()).unwrap_or_else(|| "(in memory)".into());
            return Err(Error::Bank { origin, problem: format!("entry {entry} ({}): token value {i} is {}", self.scene_ids[entry], values[i]) });
        }
        Ok(values)
    }

    /// The next tick of the logical clock, `max(stamps) + 1`.
    fn tick(&mut self) -> u64 {
        self.clock += 1;
        self.clock
    }

    /// The nearest entry, hit or not.
    pub fn nearest(&self, key: &[f32]) -> Option<Hit> {
        search::nearest(&self.keys, &self.index, key).map(|(entry, similarity)| Hit { entry, similarity })
    }

    /// Retrieval: the nearest entry when its similarity is at least `threshold`. Does not
    /// refresh the stamp: [`Bank::touch`] does, where the bank is written.
    pub fn retrieve(&self, key: &[f32], threshold: f32) -> Option<Hit> {
        self.nearest(key).filter(|h| h.similarity >= threshold)
    }

    /// The least similar entry (Neg-TGI).
    pub fn farthest(&self, key: &[f32]) -> Option<Hit> {
        search::farthest(&self.keys, self.layout.key_dim, key).map(|(entry, similarity)| Hit { entry, similarity })
    }

    /// Refresh an entry's stamp: it becomes the most recently used.
    pub fn touch(&mut self, entry: usize) {
        self.stamps[entry] = self.tick();
    }

    /// The least recently used entry (lowest stamp; ties: lowest index).
    pub fn least_recently_used(&self) -> Option<usize> {
        (0..self.len()).min_by_key(|&i| (self.stamps[i], i))
    }

    fn check_entry(&self, key: &[f32], token: &[f32]) -> Result<()> {
        let bad = |problem: String| Err(Error::Bank { origin: "(entry being written)".into(), problem });
        if key.len() != self.layout.key_dim || token.len() != self.layout.token_len() {
            return bad(format!("key of {} and token of {} floats; the bank takes {} and {}", key.len(), token.len(), self.layout.key_dim, self.layout.token_len()));
        }
        if key.iter().chain(token).any(|v| !v.is_finite()) {
            return bad("a key or token value is not finite".into());
        }
        let norm = keys::dot(key, key).sqrt();
        if !((norm - 1.0).abs() <= search::NORM_TOLERANCE) {
            return bad(format!("key norm {norm}: keys must be unit vectors"));
        }
        Ok(())
    }

    /// Write-back of one entry: append while below capacity, else overwrite the least
    /// recently used entry; an entry of the same scene id and key is rewritten in place.
    /// Either way the entry takes the next stamp. Returns its index and, when one was
    /// overwritten, the scene id it replaced.
    pub fn insert(&mut self, key: &[f32], token: Vec<f32>, scene_id: &str) -> Result<(usize, Option<String>)> {
        self.check_entry(key, &token)?;
        let stamp = self.tick();
        let token = Token::Owned(token.into());
        let d = self.layout.key_dim;
        // The same scene with the same key, bit for bit (a resumed run that was killed
        // after its write-back, a job run twice): the one entry is rewritten, not doubled.
        if let Some(i) = self.find_key(key).filter(|&i| self.scene_ids[i] == scene_id) {
            self.stamps[i] = stamp;
            self.tokens[i] = token;
            return Ok((i, None));
        }
        if self.len() < self.capacity {
            self.keys.extend_from_slice(key);
            self.index.push(key);
            self.stamps.push(stamp);
            self.scene_ids.push(scene_id.to_string());
            self.tokens.push(token);
            return Ok((self.len() - 1, None));
        }
        let i = self.least_recently_used().expect("a full bank has entries");
        self.keys[i * d..(i + 1) * d].copy_from_slice(key);
        self.index.set(i, key);
        self.stamps[i] = stamp;
        let old = std::mem::replace(&mut self.scene_ids[i], scene_id.to_string());
        self.tokens[i] = token;
        Ok((i, Some(old)))
    }

    /// Remove entries (indices into the current bank); later entries move down.
    pub fn remove(&mut self, entries: &[usize]) -> Result<()> {
        if let Some(&bad) = entries.iter().find(|&&e| e >= self.len()) {
            return Err(Error::Config(format!("no entry {bad}: the bank has {} entries", self.len())));
        }
        let d = self.layout.key_dim;
        let mut gone = vec![false; self.len()];
        entries.iter().for_each(|&e| gone[e] = true);
        let keep: Vec<usize> = (0..self.len()).filter(|&i| !gone[i]).collect();
        self.keys = keep.iter().flat_map(|&i| self.keys[i * d..(i + 1) * d].to_vec()).collect();
        self.index.retain(&keep);
        self.stamps = keep.iter().map(|&i| self.stamps[i]).collect();
        self.scene_ids = keep.iter().map(|&i| self.scene_ids[i].clone()).collect();
        self.tokens = keep.iter().map(|&i| self.tokens[i].clone()).collect();
        self.clock = self.stamps.iter().copied().max().unwrap_or(0);
        Ok(())
    }

    /// Change the capacity; past the new one, the least recently used entries go.
    pub fn set_capacity(&mut self, capacity: usize) -> Result<Vec<String>> {
        if capacity == 0 {
            return Err(Error::Config("memory bank: capacity must be at least 1".into()));
        }
        self.capacity = capacity;
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by_key(|&i| (self.stamps[i], i));
        let excess = self.len().saturating_sub(capacity);
        let mut gone: Vec<usize> = order[..excess].to_vec();
        let names = gone.iter().map(|&i| self.scene_ids[i].clone()).collect();
        gone.sort_unstable();
        self.remove(&gone)?;
        Ok(names)
    }

    /// Renumber the stamps 1..=M in their current order (ties by index): the same LRU
    /// order with a small clock.
    pub fn renumber_stamps(&mut self) {
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by_key(|&i| (self.stamps[i], i));
        for (rank, i) in order.into_iter().enumerate() {
            self.stamps[i] = rank as u64 + 1;
        }
        self.clock = self.len() as u64;
    }

    /// Find an entry by its key, bitwise: how a write-back recognises the entry it was
    /// warm-started from after other processes may have rewritten the bank.
    pub fn find_key(&self, key: &[f32]) -> Option<usize> {
        self.keys.chunks_exact(self.layout.key_dim).position(|k| k.iter().zip(key).all(|(a, b)| a.to_bits() == b.to_bits()))
    }
}
