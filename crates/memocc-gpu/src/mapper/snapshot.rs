//! [`GpuMapper::snapshot`] and [`GpuMapper::restore`]: every buffer that outlives a
//! frame, word for word (`memocc_core::snapshot`), for resumable runs.

use memocc_core::snapshot::{Array, Snapshot};

use super::GpuMapper;
use crate::readback::read;
use crate::{GpuTsdf, Result};

impl GpuMapper {
    /// The buffers a frame leaves for the next, by name (the per-frame inputs and the
    /// uniform are written anew by every frame, the weights by the configuration; the
    /// gates' hidden units and their fresh marks are not kept: a restore has every
    /// voxel's units computed again, to the same values, before any is read; nor is the
    /// readout, which decode reads only where the same frame's fuse wrote it).
    fn persistent(&self) -> [(&'static str, &wgpu::Buffer); 12] {
        [
            ("gpu.hits", &self.hits),
            ("gpu.obs", &self.obs),
            ("gpu.gates", &self.gates),
            ("gpu.memory", &self.memory),
            ("gpu.confidence", &self.confidence),
            ("gpu.supports", &self.supports),
            ("gpu.ring", &self.ring),
            ("gpu.labels", &self.labels),
            ("gpu.from_readout", &self.from_readout),
            ("gpu.surface", &self.surface),
            ("gpu.lists", &self.lists),
            ("gpu.marks", &self.marks),
        ]
    }

    /// Everything the next frame reads, raw, after the frames in flight (waits for
    /// them). Refused while requested labels wait to be taken (`next_labels`).
    pub fn snapshot(&self) -> Result<Snapshot> {
        if !self.label_reads.is_empty() {
            return Err(memocc_core::Error::Config("snapshot with requested labels not yet taken (next_labels)".into()).into());
        }
        let mut s = Snapshot::new();
        s.set("backend", "gpu");
        for (name, buffer) in self.persistent() {
            s.put(name, Array::U32(read(&self.ctx, name, buffer, buffer.size() as usize / 4)?));
        }
        s.set("frames", self.frames);
        s.set("state_replaced", self.state_replaced);
        if let Some(g) = &self.geometry {
            g.snapshot(&mut s)?;
        }
        if let Some(b) = &self.bank {
            b.snapshot(&self.ctx, &mut s)?;
        }
        Ok(s)
    }

    /// Put back a [`Self::snapshot`] of a GPU mapper made with this configuration (and
    /// the same bank attached, when it had one). Every array is checked against this
    /// mapper's buffers before any is written.
    pub fn restore(&mut self, mut s: Snapshot) -> Result<()> {
        let refuse = |s: &Snapshot, problem: String| -> crate::Error { memocc_core::Error::Checkpoint { origin: s.origin.clone(), problem }.into() };
        if s.get::<String>("backend").ok().as_deref() != Some("gpu") {
            return Err(refuse(&s, "made by the CPU mapper; resume with --backend cpu".into()));
        }
        if self.bank.is_some() != s.state.contains_key("gpu.bank.frames") {
            let has = |yes: bool| if yes { "has a" } else { "has no" };
            return Err(refuse(&s, format!("the checkpoint {} memory bank session, this run {} (--bank)", has(self.bank.is_none()), has(self.bank.is_some()))));
        }
        let mut words = Vec::new();
        for (name, buffer) in self.persistent() {
            words.push(s.take_u32(name, Some(buffer.size() as usize / 4))?);
        }
        let (frames, state_replaced) = (s.get("frames")?, s.get("state_replaced")?);
        let geometry = match &self.geometry {
            Some(g) => Some(GpuTsdf::from_snapshot(&self.ctx, g.config().clone(), &mut s)?),
            None => None,
        };
        if let Some(b) = &mut self.bank {
            b.restore(&self.ctx, &self.obs, &mut s)?;
        }
        for ((_, buffer), words) in self.persistent().into_iter().zip(&words) {
            self.ctx.queue.write_buffer(buffer, 0, bytemuck::cast_slice(words));
        }
        self.geometry = geometry;
        self.frames = frames;
        self.state_replaced = state_replaced;
        self.forget_hidden_units();
        self.ctx.check()
    }
}
