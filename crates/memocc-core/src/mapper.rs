//! The CPU mapper: the twins run in the order of [`schedule`], the order the GPU
//! engine dispatches them in, with the same API as `memocc_gpu::GpuMapper` (both
//! implement `memocc_gpu::Mapper`). It is the reference the GPU is checked against and
//! the backend for machines without Vulkan.

use std::collections::VecDeque;
use std::time::Instant;

use crate::bank::{BankLayout, BankSession, Recall, SceneMemory};
use crate::brick_slots::SlotTable;
use crate::cpu::{self, active_bricks::ActiveBricks, fuse::MemoryState};
use crate::params::{label_words, PassParams, UNOBSERVED};
use crate::schedule::{schedule, Stage, StageTimes};
use crate::snapshot::{Array, Snapshot};
use crate::tsdf::{TsdfParams, TsdfVolume};
use crate::{Frame, Geometry, MapperConfig, Result};

/// The per-frame buffers of the last integrated frame, for parity tests and debugging,
/// by voxel id (`brick_slots`: the GPU and the twins hand out the same slots, so they
/// compare element for element; `slots.gather` gives grid order). Each pass writes only
/// the voxels it is defined on (`cpu::active_bricks` says which); elsewhere a buffer
/// holds what an earlier frame left, on the GPU as in the twins.
#[derive(Clone, Debug, PartialEq)]
pub struct Intermediates {
    /// The brick pool's table after the frame (kept across frames).
    pub slots: SlotTable,
    /// The bricks the frame could see, and those next to them.
    pub bricks: ActiveBricks,
    /// tsdf_surface: 1 where the TSDF's zero level set passes through the voxel, N
    /// (empty for the hits geometry).
    pub surface: Vec<u32>,
    /// splat: counters in 1/256 point, (C + 1) x N, plane C the point count (empty in ray mode).
    pub hits: Vec<u32>,
    /// lift: x, then v, then w, (C + 2) x N.
    pub obs: Vec<f32>,
    /// lift: the channels of x that are not zero, support planes
    /// (`cpu::fuse::support_words`); valid where v is set.
    pub xsupport: Vec<u32>,
    /// gates: hidden units, 2 x `Weights::padded_hidden` x N in vec4 groups
    /// (`cpu::gates::hidden_at`; empty when the mode has no gates).
    pub hidden: Vec<f32>,
    /// gates: alpha then beta, 2 x N (empty when the mode has no gates).
    pub gates: Vec<f32>,
    /// fuse: the readout r, C x N.
    pub readout: Vec<f32>,
}

impl Intermediates {
    /// The same buffers in grid order (`GridSpec::voxel_index`, N = the grid's voxels),
    /// zero where no brick slot holds a voxel; `slots` and `bricks` as they are.
    pub fn in_grid_order(&self) -> Intermediates {
        let slots = &self.slots;
        let n = slots.voxels();
        let planes = |buffer: &[f32]| slots.gather_planes(buffer, buffer.len() / n, 0.0);
        let words = |buffer: &[u32]| slots.gather_planes(buffer, buffer.len() / n, 0);
        // Hidden units are vec4 groups per voxel.
        let groups: Vec<[f32; 4]> = self.hidden.chunks_exact(4).map(|g| [g[0], g[1], g[2], g[3]]).collect();
        Intermediates {
            slots: self.slots.clone(),
            bricks: self.bricks.clone(),
            surface: words(&self.surface),
            hits: words(&self.hits),
            obs: planes(&self.obs),
            xsupport: words(&self.xsupport),
            hidden: slots.gather_planes(&groups, groups.len() / n, [0.0; 4]).into_iter().flatten().collect(),
            gates: planes(&self.gates),
            readout: planes(&self.readout),
        }
    }

    /// `obs` as the full loops would read it, (C + 2) x N for C `channels`: x on its
    /// support where the frame sees the voxel and zero elsewhere, v, and w where seen
    /// (lift leaves the rest as an earlier frame wrote it).
    pub fn dense_obs(&self, channels: usize) -> Vec<f32> {
        let c = channels;
        let n = self.obs.len() / (c + 2);
        let mut dense = vec![0.0f32; (c + 2) * n];
        for voxel in (0..n).filter(|&voxel| self.obs[c * n + voxel] != 0.0) {
            for k in cpu::fuse::support_channels(&self.xsupport, n, voxel) {
                dense[k * n + voxel] = self.obs[k * n + voxel];
            }
            dense[c * n + voxel] = self.obs[c * n + voxel];
            dense[(c + 1) * n + voxel] = self.obs[(c + 1) * n + voxel];
        }
        dense
    }
}

pub struct CpuMapper {
    config: MapperConfig,
    /// By voxel id (`brick_slots`), as the GPU holds it.
    state: MemoryState,
    /// Packed four to a word, as `cpu::decode` gives them.
    labels: Vec<u32>,
    /// The geometry layer (`Geometry::Tsdf`).
    geometry: Option<TsdfVolume>,
    frames: u32,
    /// The per-frame buffers, kept between frames as the GPU keeps its own.
    last: Intermediates,
    /// The state was replaced (`load_state`): the next frame decodes every voxel.
    state_replaced: bool,
    times: StageTimes,
    bank: Option<BankSession>,
    /// Label snapshots asked for by `request_labels`, oldest first.
    requested: VecDeque<Vec<u8>>,
}

impl CpuMapper {
    /// A mapper for `config`; without `pool_bricks`, the pool holds every brick whose
    /// buffers fit `config::CPU_BUFFER_BUDGET` a buffer (`MapperConfig::with_pool_for`).
    pub fn new(config: MapperConfig) -> Result<Self> {
        let config = config.with_pool_for(crate::config::CPU_BUFFER_BUDGET);
        config.validate()?;
        let n = config.pool_voxels();
        let state = MemoryState::empty(n, config.channels() as usize, config.fusion.window_len() as usize, config.sparse_support());
        let labels = vec![u32::from_le_bytes([UNOBSERVED; 4]); label_words(n)];
        let geometry = match config.geometry {
            Geometry::Tsdf { voxel, trunc } => Some(TsdfVolume::new(config.tsdf_config(voxel, trunc))?),
            Geometry::Hits => None,
        };
        let (c, h) = (config.channels() as usize, config.weights.padded_hidden());
        let gated = config.fusion.uses_gates();
        let last = Intermediates {
            slots: SlotTable::new(config.grid, config.pool_bricks()),
            bricks: ActiveBricks::default(),
            surface: Vec::new(),
            hits: vec![0; if config.lift == crate::LiftMode::Ray { 0 } else { (c + 1) * n }],
            obs: vec![0.0; (c + 2) * n],
            xsupport: vec![0; cpu::fuse::support_words(c) * n],
            hidden: vec![0.0; if gated { 2 * h * n } else { 0 }],
            gates: vec![0.0; if gated { 2 * n } else { 0 }],
            readout: vec![0.0; c * n],
        };
        Ok(CpuMapper { config, state, labels, geometry, frames: 0, last, state_replaced: false, times: StageTimes::default(), bank: None, requested: VecDeque::new() })
    }

    pub fn config(&self) -> &MapperConfig {
        &self.config
    }

    /// Fuse one frame. A frame that must not be fused (lost tracking, wrong buffer
    /// sizes) is refused with `Error::InvalidFrame` and leaves the map untouched.
    pub fn integrate(&mut self, frame: &Frame) -> Result<()> {
        let mut clock = Instant::now();
        let mut lap = || {
            let now = Instant::now();
            let elapsed = now - clock;
            clock = now;
            elapsed
        };
        self.config.check_frame(frame)?;
        let p = PassParams::new(&self.config, frame, self.frames).with_mapper_state(std::mem::take(&mut self.state_replaced), self.bank.is_some());
        let depth = frame.sanitized_depth(self.config.depth_max);
        let labels = frame.label_ids();
        let mut times = StageTimes { upload: lap(), ..Default::default() };
        let values = frame.pixel_values();
        let last = &mut self.last;
        for stage in schedule(&self.config, self.bank.is_some()) {
            match stage {
                Stage::Tsdf => {
                    let volume = self.geometry.as_mut().expect("scheduled with a TSDF");
                    volume.integrate(frame, &self.config.scene_from_world)?;
                }
                Stage::Bricks => {
                    let (head, s) = (self.config.weights.head.as_ref(), &self.state);
                    cpu::decode::settle(&p, &last.slots, &last.bricks.active, head, &s.memory, &s.support, &last.obs, &s.confidence, &s.aux, &mut self.labels);
                    cpu::active_bricks::reset(&p, &last.slots, &last.bricks.active, &mut last.hits, &mut last.obs);
                    last.bricks = cpu::active_bricks::active_bricks(&p, &mut last.slots, &depth);
                }
                Stage::Surface => {
                    let v = self.geometry.as_ref().expect("scheduled with a TSDF");
                    let tp = TsdfParams::for_mesh(&v.config, &v.index);
                    let frame = cpu::tsdf_surface::CrossingFrame { depth: &depth, labels: &labels, values, hits: &mut last.hits };
                    last.surface = cpu::tsdf_surface::tsdf_surface(&tp, &p, &last.slots, &v.index.table, &v.index.coords, &v.layers.tsdf, &v.layers.weight, &v.last_active, Some(frame));
                }
                Stage::Splat => cpu::splat::splat(&p, &last.slots, &depth, &labels, values, &last.surface, &mut last.hits),
                Stage::Lift => cpu::lift::lift(&p, &last.slots, &last.bricks.active, &depth, &labels, values, &last.hits, &last.surface, &mut last.obs, &mut last.xsupport),
                Stage::ProjectVote => last.obs = cpu::project_vote::project_vote(&p, &last.slots, &depth, &labels, values),
                Stage::Bank => {
                    let session = self.bank.as_mut().expect("scheduled with a bank");
                    let layout = session.layout().clone();
                    let pooled = cpu::pool::pool(&layout.key_pool_params(0), &last.obs);
                    if let Some(token) = session.frame(&pooled)? {
                        let tau = session.options().tau_ret;
                        self.state.memory = cpu::upsample::upsample(&layout.upsample_params(Some(tau)), &token, Some(&last.obs));
                        self.state.confidence.iter_mut().for_each(|c| *c = 0.0);
                        // The warm start fills every channel.
                        self.state.support = cpu::fuse::full_support(self.config.pool_voxels(), self.config.channels() as usize, true);
                    }
                }
                Stage::GatesHidden => {
                    let s = &self.state;
                    cpu::gates::hidden(&p, &last.slots, &last.bricks.dilated, &self.config.weights, &last.obs, &last.xsupport, &s.memory, &s.support, &s.confidence, &mut last.hidden);
                }
                Stage::GatesConv => cpu::gates::conv(&p, &last.slots, &last.bricks.active, &self.config.weights, &last.obs, &last.hidden, &mut last.gates),
                Stage::Fuse => cpu::fuse::fuse(&p, &last.slots, &last.bricks.active, &last.obs, &last.xsupport, &last.gates, &mut self.state, &mut last.readout),
                Stage::Decode => {
                    let (head, s) = (self.config.weights.head.as_ref(), &self.state);
                    cpu::decode::decode(&p, &last.slots, &last.bricks.active, head, &last.readout, &s.memory, &s.support, &last.obs, &s.confidence, &s.aux, &mut self.labels);
                }
            }
            times.record(stage, lap());
        }
        self.times = times;
        self.frames += 1;
        Ok(())
    }

    /// How long each stage of the last frame took.
    pub fn stage_times(&self) -> &StageTimes {
        &self.times
    }

    pub fn frames_integrated(&self) -> u32 {
        self.frames
    }

    /// Labels, one per voxel in grid order: 0 free, 1..=K class, K+1 occupied with
    /// unknown class, 255 never observed.
    pub fn read_labels(&self) -> Vec<u8> {
        let by_id = cpu::decode::unpack_labels(&self.labels, self.config.pool_voxels());
        self.last.slots.gather(&by_id, 0, UNOBSERVED)
    }

    /// Queue a snapshot of the labels after the last frame, for [`Self::next_labels`]
    /// (the GPU mapper reads these back without stalling its pipeline).
    pub fn request_labels(&mut self) {
        self.requested.push_back(self.read_labels());
    }

    /// The oldest snapshot queued by [`Self::request_labels`].
    pub fn next_labels(&mut self) -> Option<Vec<u8>> {
        self.requested.pop_front()
    }

    /// Confidence c per voxel in grid order (observation count, capped at c_max).
    pub fn read_confidence(&self) -> Vec<f32> {
        self.last.slots.gather(&self.state.confidence, 0, 0.0)
    }

    /// Memory h, C x N channel-major, in grid order.
    pub fn read_memory(&self) -> Vec<f32> {
        self.last.slots.gather_planes(&self.state.memory, self.config.channels() as usize, 0.0)
    }

    /// The whole persistent state (memory, confidence, log-odds, window ring) in grid
    /// order, as `load_state` takes it (the support is left empty).
    pub fn state(&self) -> MemoryState {
        dense_state(&self.config, &self.last.slots, &self.state)
    }

    /// Replace the persistent state (a warm start, or a test's chosen state), given in
    /// grid order; its support is derived from its memory. Every brick of the grid takes
    /// a slot (refused when the pool cannot hold them all).
    pub fn load_state(&mut self, state: MemoryState) -> Result<()> {
        check_state(&self.config, &state)?;
        let mut slots = self.last.slots.clone();
        if !slots.allocate_all() {
            return Err(pool_too_small(&self.config, "a state to load"));
        }
        let (n, c) = (self.config.pool_voxels(), self.config.channels() as usize);
        let mut state = pooled_state(&self.config, &slots, &state);
        state.derive_support(n, c, self.config.sparse_support());
        self.last.slots = slots;
        self.state = state;
        self.state_replaced = true;
        Ok(())
    }

    pub fn intermediates(&self) -> &Intermediates {
        &self.last
    }

    /// The geometry layer (`Geometry::Tsdf`), e.g. for its mesh.
    pub fn geometry(&self) -> Option<&TsdfVolume> {
        self.geometry.as_ref()
    }

    /// Use a long-term memory bank for this scene (docs/ARCHITECTURE.md section 5; what happens is
    /// in `bank::session`). Must come before the first frame; refused for a fusion mode
    /// whose memory a token cannot warm-start, or a session made for another layout.
    pub fn attach_bank(&mut self, session: BankSession) -> Result<()> {
        check_bank(&self.config, self.frames, &session)?;
        if !self.last.slots.allocate_all() {
            return Err(pool_too_small(&self.config, "a memory bank"));
        }
        self.bank = Some(session);
        Ok(())
    }

    /// The first frame's retrieval, once it ran.
    pub fn bank_recall(&self) -> Option<&Recall> {
        self.bank.as_ref().and_then(|s| s.recall())
    }

    /// Everything the next frame reads, raw (`snapshot` module): the persistent state
    /// and labels by voxel id, the slot table, the last frame's buffers, the geometry
    /// layer and the bank session. Refused while requested labels wait to be taken.
    pub fn snapshot(&self) -> Result<Snapshot> {
        if !self.requested.is_empty() {
            return Err(crate::Error::Config("snapshot with requested labels not yet taken (next_labels)".into()));
        }
        let mut s = Snapshot::new();
        s.set("backend", "cpu");
        let (state, last) = (&self.state, &self.last);
        for (name, values) in [("memory", &state.memory), ("confidence", &state.confidence), ("aux", &state.aux), ("ring", &state.ring), ("obs", &last.obs), ("hidden", &last.hidden), ("gates", &last.gates), ("readout", &last.readout)] {
            s.put(name, Array::F32(values.clone()));
        }
        for (name, words) in [("support", &state.support), ("labels", &self.labels), ("surface", &last.surface), ("hits", &last.hits), ("xsupport", &last.xsupport), ("bricks.active", &last.bricks.active), ("bricks.dilated", &last.bricks.dilated)] {
            s.put(name, Array::U32(words.clone()));
        }
        s.put("slots", Array::U32(last.slots.words()));
        s.set("slots.count", last.slots.count);
        s.set("slots.refused", last.slots.refused);
        s.set("frames", self.frames);
        s.set("state_replaced", self.state_replaced);
        if let Some(v) = &self.geometry {
            v.snapshot(&mut s);
        }
        if let Some(b) = &self.bank {
            b.snapshot(&mut s);
        }
        Ok(s)
    }

    /// Put back a [`Self::snapshot`] of a mapper made with this one's configuration
    /// (and, when it had one, with a bank session attached): every array is checked
    /// against this mapper's sizes before anything is replaced.
    pub fn restore(&mut self, s: Snapshot) -> Result<()> {
        let mut next = CpuMapper::new(self.config.clone())?;
        next.bank = self.bank.take();
        let restored = next.restore_into_fresh(s);
        match restored {
            Ok(()) => *self = next,
            Err(_) => self.bank = next.bank.take(),
        }
        restored
    }

    fn restore_into_fresh(&mut self, mut s: Snapshot) -> Result<()> {
        if s.get::<String>("backend").ok().as_deref() != Some("cpu") {
            return Err(crate::Error::Checkpoint { origin: s.origin.clone(), problem: "made by the GPU mapper; resume with --backend gpu".into() });
        }
        let next = self;
        let (state, last) = (&mut next.state, &mut next.last);
        for (name, values) in [("memory", &mut state.memory), ("confidence", &mut state.confidence), ("aux", &mut state.aux), ("ring", &mut state.ring), ("obs", &mut last.obs), ("hidden", &mut last.hidden), ("gates", &mut last.gates), ("readout", &mut last.readout)] {
            s.take_into_f32(name, values)?;
        }
        for (name, words) in [("support", &mut state.support), ("labels", &mut next.labels), ("hits", &mut last.hits), ("xsupport", &mut last.xsupport)] {
            s.take_into_u32(name, words)?;
        }
        last.surface = s.take_u32("surface", None)?;
        last.bricks = ActiveBricks { active: s.take_u32("bricks.active", None)?, dilated: s.take_u32("bricks.dilated", None)? };
        let words = s.take_u32("slots", Some(last.slots.words().len()))?;
        last.slots = SlotTable::from_words(next.config.grid, next.config.pool_bricks(), &words, s.get("slots.count")?, s.get("slots.refused")?);
        next.frames = s.get("frames")?;
        next.state_replaced = s.get("state_replaced")?;
        if let Some(v) = &mut next.geometry {
            v.restore(&mut s)?;
        }
        match (&mut next.bank, s.state.contains_key("bank.frames")) {
            (Some(b), true) => b.restore(&mut s)?,
            (None, false) => {}
            (had, _) => {
                let problem = if had.is_some() { "has no memory bank session; this run has one (--bank)" } else { "holds a memory bank session; this run has none (--bank)" };
                return Err(crate::Error::Checkpoint { origin: s.origin.clone(), problem: problem.into() });
            }
        }
        Ok(())
    }

    /// End of the scene: the bank entry it contributes (scene key and `F_E(h)`), for the
    /// caller to write back. None without a bank or when no frame saw anything; the
    /// bank is detached either way.
    pub fn finish_scene(&mut self) -> Option<SceneMemory> {
        let session = self.bank.take()?;
        let token = cpu::pool::pool(&session.layout().token_pool_params(), &self.state.memory);
        session.finish(token)
    }
}

/// Shared by both mappers: a state given in grid order fits the grid and channels.
pub fn check_state(config: &MapperConfig, state: &MemoryState) -> Result<()> {
    let (n, c) = (config.grid.voxel_count(), config.channels() as usize);
    let want = MemoryState::empty(n, c, config.fusion.window_len() as usize, false);
    let sizes = [
        (state.memory.len(), want.memory.len()),
        (state.confidence.len(), want.confidence.len()),
        (state.aux.len(), want.aux.len()),
        (state.ring.len(), want.ring.len()),
    ];
    if sizes.iter().any(|(got, want)| got != want) {
        return Err(crate::Error::Config(format!("state sizes {sizes:?} (got, expected) do not fit the grid")));
    }
    Ok(())
}

/// The refusal of what needs a slot for every brick of the grid.
pub fn pool_too_small(config: &MapperConfig, what: &str) -> crate::Error {
    crate::Error::Config(format!(
        "{what} needs a slot for each of the grid's {} bricks; the pool holds {} (--pool-bricks)",
        cpu::active_bricks::brick_count(&config.grid),
        config.pool_bricks()
    ))
}

/// A state by voxel id (support left empty) in grid order.
pub fn dense_state(config: &MapperConfig, slots: &SlotTable, state: &MemoryState) -> MemoryState {
    let (c, w) = (config.channels() as usize, config.fusion.window_len() as usize);
    MemoryState {
        memory: slots.gather_planes(&state.memory, c, 0.0),
        confidence: slots.gather(&state.confidence, 0, 0.0),
        aux: slots.gather(&state.aux, 0, 0.0),
        ring: slots.gather_planes(&state.ring, w * (c + 1), 0.0),
        support: Vec::new(),
    }
}

/// A state in grid order by voxel id, over the allocated bricks (support left empty).
pub fn pooled_state(config: &MapperConfig, slots: &SlotTable, state: &MemoryState) -> MemoryState {
    let (c, w) = (config.channels() as usize, config.fusion.window_len() as usize);
    MemoryState {
        memory: slots.scatter_planes(&state.memory, c),
        confidence: slots.scatter_planes(&state.confidence, 1),
        aux: slots.scatter_planes(&state.aux, 1),
        ring: slots.scatter_planes(&state.ring, w * (c + 1)),
        support: Vec::new(),
    }
}

/// Shared by both mappers: a bank fits when attached before the first frame, to a mode
/// whose memory it can warm-start, with the mapper's grid and channels.
pub fn check_bank(config: &MapperConfig, frames: u32, session: &BankSession) -> Result<()> {
    if frames > 0 {
        return Err(crate::Error::Config(format!("a memory bank must be attached before the first frame ({frames} already fused)")));
    }
    crate::bank::check_mode(config.fusion)?;
    let layout = session.layout();
    let want = BankLayout { grid: config.grid, channels: config.channels(), ..layout.clone() };
    layout.check_same(&want, "(the bank given to the mapper)")
}
