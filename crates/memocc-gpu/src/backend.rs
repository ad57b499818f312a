//! One interface over both mappers, so the CLI and the tests drive either the same
//! way: [`Mapper`], implemented by [`GpuMapper`] and by the CPU twins' `CpuMapper`, and
//! [`Backend`], which makes one or the other.

use memocc_core::bank::{BankSession, Recall, SceneMemory};
use memocc_core::brick_slots::SlotTable;
use memocc_core::cpu::fuse::MemoryState;
use memocc_core::snapshot::Snapshot;
use memocc_core::tsdf::Mesh;
use memocc_core::{CpuMapper, Frame, Intermediates, MapperConfig};

use crate::{Context, GpuMapper, Result};

/// What a mapper does, on either backend.
pub trait Mapper {
    fn config(&self) -> &MapperConfig;
    /// "gpu" or "cpu".
    fn backend(&self) -> &'static str;
    /// Fuse one frame; a refused frame (Err) leaves the map untouched.
    fn integrate(&mut self, frame: &Frame) -> Result<()>;
    fn frames_integrated(&self) -> u32;
    /// Labels, one byte per voxel in grid order (waits for the GPU).
    fn read_labels(&self) -> Result<Vec<u8>>;
    fn read_confidence(&self) -> Result<Vec<f32>>;
    fn read_state(&self) -> Result<MemoryState>;
    fn load_state(&mut self, state: MemoryState) -> Result<()>;
    /// The per-frame buffers of the last frame.
    fn read_intermediates(&self) -> Result<Intermediates>;
    /// Queue a readback of the labels after the last frame; take it with `next_labels`.
    fn request_labels(&mut self);
    /// The oldest requested labels; with `wait` false, None until they are on the host.
    fn next_labels(&mut self, wait: bool) -> Result<Option<Vec<u8>>>;
    /// Use a long-term memory bank for this scene (before its first frame).
    fn attach_bank(&mut self, session: BankSession) -> Result<()>;
    /// What the scene's first frame retrieved.
    fn bank_recall(&self) -> Option<&Recall>;
    /// End of the scene: the entry it contributes to the bank.
    fn finish_scene(&mut self) -> Result<Option<SceneMemory>>;
    /// Marching cubes over the geometry layer (None with `Geometry::Hits`).
    fn geometry_mesh(&self) -> Result<Option<Mesh>>;
    /// The brick pool of the semantic layers: slots used, and bricks refused when full.
    fn brick_pool(&self) -> Result<SlotTable>;
    /// Everything the next frame reads, raw, for a resumable run (`memocc_core::snapshot`).
    fn snapshot(&self) -> Result<Snapshot>;
    /// Put back a snapshot of a mapper of this backend and configuration.
    fn restore(&mut self, snapshot: Snapshot) -> Result<()>;
}

impl Mapper for GpuMapper {
    fn config(&self) -> &MapperConfig {
        GpuMapper::config(self)
    }
    fn backend(&self) -> &'static str {
        "gpu"
    }
    fn integrate(&mut self, frame: &Frame) -> Result<()> {
        GpuMapper::integrate(self, frame)
    }
    fn frames_integrated(&self) -> u32 {
        GpuMapper::frames_integrated(self)
    }
    fn read_labels(&self) -> Result<Vec<u8>> {
        GpuMapper::read_labels(self)
    }
    fn read_confidence(&self) -> Result<Vec<f32>> {
        GpuMapper::read_confidence(self)
    }
    fn read_state(&self) -> Result<MemoryState> {
        GpuMapper::read_state(self)
    }
    fn load_state(&mut self, state: MemoryState) -> Result<()> {
        GpuMapper::load_state(self, &state)
    }
    fn read_intermediates(&self) -> Result<Intermediates> {
        GpuMapper::read_intermediates(self)
    }
    fn request_labels(&mut self) {
        GpuMapper::request_labels(self)
    }
    fn next_labels(&mut self, wait: bool) -> Result<Option<Vec<u8>>> {
        GpuMapper::next_labels(self, wait)
    }
    fn attach_bank(&mut self, session: BankSession) -> Result<()> {
        GpuMapper::attach_bank(self, session)
    }
    fn bank_recall(&self) -> Option<&Recall> {
        GpuMapper::bank_recall(self)
    }
    fn finish_scene(&mut self) -> Result<Option<SceneMemory>> {
        GpuMapper::finish_scene(self)
    }
    fn geometry_mesh(&self) -> Result<Option<Mesh>> {
        self.geometry().map(|g| g.mesh()).transpose()
    }
    fn brick_pool(&self) -> Result<SlotTable> {
        self.read_slots()
    }
    fn snapshot(&self) -> Result<Snapshot> {
        GpuMapper::snapshot(self)
    }
    fn restore(&mut self, snapshot: Snapshot) -> Result<()> {
        GpuMapper::restore(self, snapshot)
    }
}

impl Mapper for CpuMapper {
    fn config(&self) -> &MapperConfig {
        CpuMapper::config(self)
    }
    fn backend(&self) -> &'static str {
        "cpu"
    }
    fn integrate(&mut self, frame: &Frame) -> Result<()> {
        Ok(CpuMapper::integrate(self, frame)?)
    }
    fn frames_integrated(&self) -> u32 {
        CpuMapper::frames_integrated(self)
    }
    fn read_labels(&self) -> Result<Vec<u8>> {
        Ok(CpuMapper::read_labels(self))
    }
    fn read_confidence(&self) -> Result<Vec<f32>> {
        Ok(CpuMapper::read_confidence(self))
    }
    fn read_state(&self) -> Result<MemoryState> {
        Ok(self.state().clone())
    }
    fn load_state(&mut self, state: MemoryState) -> Result<()> {
        Ok(CpuMapper::load_state(self, state)?)
    }
    fn read_intermediates(&self) -> Result<Intermediates> {
        Ok(self.intermediates().clone())
    }
    fn request_labels(&mut self) {
        CpuMapper::request_labels(self)
    }
    fn next_labels(&mut self, _wait: bool) -> Result<Option<Vec<u8>>> {
        Ok(CpuMapper::next_labels(self))
    }
    fn attach_bank(&mut self, session: BankSession) -> Result<()> {
        Ok(CpuMapper::attach_bank(self, session)?)
    }
    fn bank_recall(&self) -> Option<&Recall> {
        CpuMapper::bank_recall(self)
    }
    fn finish_scene(&mut self) -> Result<Option<SceneMemory>> {
        Ok(CpuMapper::finish_scene(self))
    }
    fn geometry_mesh(&self) -> Result<Option<Mesh>> {
        Ok(self.geometry().map(|v| v.mesh()))
    }
    fn brick_pool(&self) -> Result<SlotTable> {
        Ok(self.intermediates().slots.clone())
    }
    fn snapshot(&self) -> Result<Snapshot> {
        Ok(CpuMapper::snapshot(self)?)
    }
    fn restore(&mut self, snapshot: Snapshot) -> Result<()> {
        Ok(CpuMapper::restore(self, snapshot)?)
    }
}

/// Where mappers run: a GPU context, or the CPU twins.
#[derive(Debug)]
pub enum Backend {
    Gpu(Box<Context>),
    Cpu,
}

impl Backend {
    pub fn describe(&self) -> String {
        match self {
            Backend::Gpu(ctx) => format!("gpu: {}", ctx.describe()),
            Backend::Cpu => "cpu (CPU twins)".into(),
        }
    }

    /// Pipelines built so far on the GPU context (None on the CPU).
    pub fn pipelines_built(&self) -> Option<usize> {
        match self {
            Backend::Gpu(ctx) => Some(ctx.pipelines_built()),
            Backend::Cpu => None,
        }
    }

    /// A mapper on this backend. GPU mappers share the context's pipelines.
    pub fn mapper(&self, config: &MapperConfig) -> Result<Box<dyn Mapper>> {
        Ok(match self {
            Backend::Gpu(ctx) => Box::new(GpuMapper::new(ctx, config.clone())?),
            Backend::Cpu => Box::new(CpuMapper::new(config.clone())?),
        })
    }
}
