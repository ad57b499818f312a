//! What the host reads and writes of a [`GpuMapper`]'s state: the buffers a renderer
//! binds (by voxel id, with the brick pool's slot table), readbacks in grid order, and
//! `load_state`.

use memocc_core::brick_slots::SlotTable;
use memocc_core::cpu::active_bricks::{self, ActiveBricks};
use memocc_core::cpu::fuse::{derive_support, support_words, MemoryState};
use memocc_core::params::{label_words, UNOBSERVED};
use memocc_core::{GridSpec, Intermediates, LiftMode};

use super::GpuMapper;
use crate::readback::{read, PendingRead};
use crate::Result;

/// What a GPU grid buffer holds, so a renderer can read it in its own shaders.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridLayout {
    pub grid: GridSpec,
    /// Planes of `voxels` ids, channel-major. Ids are slot-major over the brick pool
    /// (`memocc_core::brick_slots`): voxel (ix, iy, iz) is id `slot * 512 + local` with
    /// `slot` from the table in [`GpuMapper::slot_table_buffer`], NO_SLOT (0xFFFFFFFF)
    /// where no frame has seen its brick.
    pub channels: u32,
    pub voxels: usize,
    pub element: Element,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Element {
    /// One byte per voxel, four to a u32: voxel i is byte i % 4 (least significant
    /// first) of word i / 4. 0 free, 1..=K class, K+1 occupied unknown class, 255 unobserved.
    LabelU8Packed,
    F32,
}

impl GpuMapper {
    fn layout(&self, channels: u32, element: Element) -> GridLayout {
        GridLayout { grid: self.config.grid, channels, voxels: self.config.pool_voxels(), element }
    }

    /// The label grid on the GPU (bytes packed four to a u32), for a renderer to draw
    /// without a readback.
    pub fn labels_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.labels, self.layout(1, Element::LabelU8Packed))
    }

    /// Confidence c on the GPU (f32 per voxel id; the buffer holds the log-odds of
    /// `logodds` after its N values).
    pub fn confidence_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.confidence, self.layout(1, Element::F32))
    }

    /// Memory h on the GPU (f32, C planes).
    pub fn memory_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.memory, self.layout(self.config.channels(), Element::F32))
    }

    /// The brick pool's slot table on the GPU (`SlotTable::words`: the slot of each
    /// brick of the grid, then the brick of each slot), as (buffer, first byte): a
    /// renderer finds voxel ids through it.
    pub fn slot_table_buffer(&self) -> (&wgpu::Buffer, u64) {
        (&self.lists, 4 * active_bricks::lists::slot_table(active_bricks::brick_count(&self.config.grid)) as u64)
    }

    /// The brick pool's table, read back (waits).
    pub fn read_slots(&self) -> Result<SlotTable> {
        use active_bricks::lists::*;
        let (grid, capacity) = (self.config.grid, self.config.pool_bricks());
        let words: Vec<u32> = read(&self.ctx, "brick lists", &self.lists, words(active_bricks::brick_count(&grid), capacity as usize))?;
        Ok(slots_from_lists(grid, capacity, &words))
    }

    /// Upload a table (every brick given a slot on the host: a warm start, a loaded state).
    pub(super) fn write_slots(&self, slots: &SlotTable) {
        use active_bricks::lists::*;
        let q = &self.ctx.queue;
        let bricks = active_bricks::brick_count(&self.config.grid);
        q.write_buffer(&self.lists, 4 * SLOT_COUNT as u64, bytemuck::cast_slice(&[slots.count, slots.refused]));
        q.write_buffer(&self.lists, 4 * slot_table(bricks) as u64, bytemuck::cast_slice(&slots.words()));
    }

    /// Labels and the slot table as they are after the last submitted frame, without
    /// waiting: the table is copied with the labels, as the ids they are stored by.
    fn start_label_read(&self) -> LabelRead {
        let bricks = active_bricks::brick_count(&self.config.grid);
        let size = 4 * label_words(self.config.pool_voxels()) as u64;
        let table = 4 * active_bricks::lists::words(bricks, self.config.pool_bricks() as usize) as u64;
        (PendingRead::start(&self.ctx, "labels", &self.labels, size), PendingRead::start(&self.ctx, "brick lists", &self.lists, table))
    }

    /// Labels in grid order from a finished `start_label_read`.
    fn finish_label_read(&self, (labels, lists): LabelRead) -> Result<Vec<u8>> {
        let bytes = labels.wait(&self.ctx)?;
        let words = lists.wait(&self.ctx)?;
        let slots = slots_from_lists(self.config.grid, self.config.pool_bricks(), bytemuck::cast_slice(&words));
        Ok(slots.gather(&bytes, 0, UNOBSERVED))
    }

    /// Labels, one byte per voxel in grid order (see [`Element::LabelU8Packed`]); waits.
    pub fn read_labels(&self) -> Result<Vec<u8>> {
        self.finish_label_read(self.start_label_read())
    }

    /// Start reading back the labels after the last submitted frame, without waiting;
    /// [`Self::next_labels`] hands them over in request order. Per-frame evaluation
    /// uses this so the frames in flight keep the GPU busy.
    pub fn request_labels(&mut self) {
        let read = self.start_label_read();
        self.label_reads.push_back(read);
    }

    /// The oldest requested labels: None when none are pending, or (with `wait` false)
    /// when the oldest is not on the host yet.
    pub fn next_labels(&mut self, wait: bool) -> Result<Option<Vec<u8>>> {
        let Some(front) = self.label_reads.front_mut() else { return Ok(None) };
        if !wait && !(front.0.is_ready(&self.ctx)? && front.1.is_ready(&self.ctx)?) {
            return Ok(None);
        }
        let read = self.label_reads.pop_front().expect("non-empty");
        self.finish_label_read(read).map(Some)
    }

    /// Confidence c per voxel in grid order.
    pub fn read_confidence(&self) -> Result<Vec<f32>> {
        let by_id: Vec<f32> = read(&self.ctx, "confidence", &self.confidence, self.config.pool_voxels())?;
        Ok(self.read_slots()?.gather(&by_id, 0, 0.0))
    }

    /// Memory h, C x N channel-major, in grid order.
    pub fn read_memory(&self) -> Result<Vec<f32>> {
        let c = self.config.channels() as usize;
        let by_id: Vec<f32> = read(&self.ctx, "memory", &self.memory, c * self.config.pool_voxels())?;
        Ok(self.read_slots()?.gather_planes(&by_id, c, 0.0))
    }

    /// The whole persistent state in grid order, as `memocc_core::CpuMapper::state`
    /// gives it (support left empty).
    pub fn read_state(&self) -> Result<MemoryState> {
        Ok(memocc_core::dense_state(&self.config, &self.read_slots()?, &self.read_pooled_state()?))
    }

    /// The persistent state by voxel id (`memocc_core::brick_slots`), as the twins hold it.
    pub fn read_pooled_state(&self) -> Result<MemoryState> {
        let n = self.config.pool_voxels();
        let c = self.config.channels() as usize;
        let window = self.config.fusion.window_len() as usize;
        // One readback for both: the log-odds follow the confidence in its buffer.
        let mut confidence: Vec<f32> = read(&self.ctx, "confidence and log-odds", &self.confidence, 2 * n)?;
        let aux = confidence.split_off(n);
        Ok(MemoryState {
            memory: read(&self.ctx, "memory", &self.memory, c * n)?,
            confidence,
            aux,
            ring: read(&self.ctx, "window ring", &self.ring, window * (c + 1) * n)?,
            support: read(&self.ctx, "channel supports", &self.supports, support_words(c) * n)?,
        })
    }

    /// Replace the persistent state (a warm start, or a test's chosen state), given in
    /// grid order as `read_state` gives it; labels are decoded again at the next frame,
    /// the support is derived from the memory. Every brick takes a slot (refused when
    /// the pool cannot hold them all).
    pub fn load_state(&mut self, state: &MemoryState) -> Result<()> {
        memocc_core::check_state(&self.config, state)?;
        let mut slots = self.read_slots()?;
        if !slots.allocate_all() {
            return Err(memocc_core::pool_too_small(&self.config, "a state to load").into());
        }
        let pooled = memocc_core::pooled_state(&self.config, &slots, state);
        let (n, c) = (self.config.pool_voxels(), self.config.channels() as usize);
        let q = &self.ctx.queue;
        q.write_buffer(&self.memory, 0, bytemuck::cast_slice(&pooled.memory));
        q.write_buffer(&self.confidence, 0, bytemuck::cast_slice(&pooled.confidence));
        q.write_buffer(&self.confidence, 4 * n as u64, bytemuck::cast_slice(&pooled.aux));
        if !pooled.ring.is_empty() {
            q.write_buffer(&self.ring, 0, bytemuck::cast_slice(&pooled.ring));
        }
        let support = derive_support(&pooled.memory, n, c, self.config.sparse_support());
        q.write_buffer(&self.supports, 0, bytemuck::cast_slice(&support));
        self.write_slots(&slots);
        self.forget_hidden_units();
        self.state_replaced = true;
        Ok(())
    }

    /// The per-frame buffers of the last frame, laid out as `CpuMapper::intermediates`
    /// (for parity tests and debugging).
    pub fn read_intermediates(&self) -> Result<Intermediates> {
        let n = self.config.pool_voxels();
        let c = self.config.channels() as usize;
        let h = self.config.weights.padded_hidden();
        let gated = self.config.fusion.uses_gates();
        let ray = self.config.lift == LiftMode::Ray;
        let (bricks, slots) = self.read_lists()?;
        Ok(Intermediates {
            slots,
            surface: if self.geometry.is_some() { read(&self.ctx, "surface marks", &self.surface, n)? } else { Vec::new() },
            hits: read(&self.ctx, "hits", &self.hits, if ray { 0 } else { (c + 1) * n })?,
            obs: read(&self.ctx, "observation", &self.obs, (c + 2) * n)?,
            xsupport: read::<u32>(&self.ctx, "channel supports", &self.supports, 2 * support_words(c) * n)?.split_off(support_words(c) * n),
            hidden: self.hidden.read(&self.ctx, "gate hidden units", if gated { 2 * h / 4 * n } else { 0 })?,
            gates: read(&self.ctx, "gates", &self.gates, if gated { 2 * n } else { 0 })?,
            readout: self.readout.read(&self.ctx, "readout", c * n)?,
            bricks,
        })
    }

    /// The last frame's brick lists, each sorted (the GPU appends in any order), and the
    /// slot table.
    fn read_lists(&self) -> Result<(ActiveBricks, SlotTable)> {
        use active_bricks::lists::*;
        let (grid, capacity) = (self.config.grid, self.config.pool_bricks());
        let bricks = active_bricks::brick_count(&grid);
        let words: Vec<u32> = read(&self.ctx, "brick lists", &self.lists, words(bricks, capacity as usize))?;
        let list = |from: usize, count: u32| {
            let mut list = words[from..from + count as usize].to_vec();
            list.sort_unstable();
            list
        };
        let header = HEADER as usize;
        let lists = ActiveBricks { active: list(header, words[ACTIVE_COUNT as usize]), dilated: list(header + bricks, words[DILATED_COUNT as usize]) };
        Ok((lists, slots_from_lists(grid, capacity, &words)))
    }
}

/// A pending readback of the labels and of the lists buffer (for its slot table).
pub(super) type LabelRead = (PendingRead, PendingRead);

/// The slot table in the words of a lists buffer.
fn slots_from_lists(grid: GridSpec, capacity: u32, lists: &[u32]) -> SlotTable {
    use active_bricks::lists::*;
    let from = slot_table(active_bricks::brick_count(&grid));
    SlotTable::from_words(grid, capacity, &lists[from..], lists[SLOT_COUNT as usize], lists[REFUSED as usize])
}

