//! The GPU mapper: memory, confidence and labels live on the device between frames; a
//! frame is one upload and one submission of splat, lift, gates, fuse and decode.
//! Nothing comes back unless a `read_*` method asks.

use std::time::Instant;

use memocc_core::bank::{BankSession, Recall, SceneMemory};
use memocc_core::cpu::fuse::MemoryState;
use memocc_core::params::PassParams;
use memocc_core::{Frame, GridSpec, Intermediates, LiftMode, MapperConfig, StageTimes};

use crate::bank_passes::GpuBank;
use crate::buffers::{self, storage};
use crate::pipelines::Pipelines;
use crate::{Context, Result};

/// What a GPU grid buffer holds, so a renderer can read it in its own shaders.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridLayout {
    pub grid: GridSpec,
    /// Planes of N voxels, channel-major; voxel i = (ix * ny + iy) * nz + iz.
    pub channels: u32,
    pub element: Element,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Element {
    /// u32 per voxel: 0 free, 1..=K class, K+1 occupied unknown class, 255 unobserved.
    LabelU32,
    F32,
}

struct FrameInputs {
    pixels: usize,
    /// Floats in `values` (probabilities or features per pixel; 1 when there are none).
    values_len: usize,
    depth: wgpu::Buffer,
    labels: wgpu::Buffer,
    values: wgpu::Buffer,
    splat: wgpu::BindGroup,
    lift: wgpu::BindGroup,
}

pub struct Mapper {
    ctx: Context,
    config: MapperConfig,
    pipelines: Pipelines,
    params: wgpu::Buffer,
    hits: wgpu::Buffer,
    obs: wgpu::Buffer,
    hidden: wgpu::Buffer,
    gates: wgpu::Buffer,
    memory: wgpu::Buffer,
    confidence: wgpu::Buffer,
    aux: wgpu::Buffer,
    ring: wgpu::Buffer,
    readout: wgpu::Buffer,
    labels: wgpu::Buffer,
    gates_hidden_group: wgpu::BindGroup,
    gates_conv_group: wgpu::BindGroup,
    fuse_group: wgpu::BindGroup,
    decode_group: wgpu::BindGroup,
    inputs: Option<FrameInputs>,
    frames: u32,
    in_flight: std::collections::VecDeque<wgpu::SubmissionIndex>,
    bank: Option<Box<GpuBank>>,
}

/// Frames queued on the GPU before `integrate` waits for the oldest: enough to keep
/// the GPU busy while the host prepares the next frame, few enough that a fast
/// producer cannot pile up uploads without bound.
pub const MAX_FRAMES_IN_FLIGHT: usize = 2;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Stage {
    Splat,
    Lift,
    Gates,
    Fuse,
    Decode,
}

impl Mapper {
    pub fn new(ctx: &Context, config: MapperConfig) -> Result<Mapper> {
        config.validate()?;
        let ctx = ctx.clone();
        let n = config.grid.voxel_count();
        let c = config.channels() as usize;
        let h = config.weights.hidden;
        let window = config.fusion.window_len() as usize;
        let pipelines = Pipelines::new(&ctx.device);
        let params = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: std::mem::size_of::<PassParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let weights = buffers::storage_init(&ctx, "weights", bytemuck::cast_slice(&config.weights.packed()));
        let hits = storage(&ctx, "hits", (c + 1) * n)?;
        let obs = storage(&ctx, "observation", (c + 2) * n)?;
        let gated = config.fusion.uses_gates();
        let hidden = storage(&ctx, "gate hidden units", if gated { 2 * h * n } else { 1 })?;
        let gates = storage(&ctx, "gates", 2 * n)?;
        let memory = storage(&ctx, "memory", c * n)?;
        let confidence = storage(&ctx, "confidence", n)?;
        let aux = storage(&ctx, "log-odds", n)?;
        let ring = storage(&ctx, "window ring", window * (c + 1) * n)?;
        let readout = storage(&ctx, "readout", c * n)?;
        let labels = storage(&ctx, "labels", n)?;
        // Unobserved until the first frame says otherwise.
        ctx.queue.write_buffer(&labels, 0, bytemuck::cast_slice(&vec![memocc_core::params::UNOBSERVED as u32; n]));
        let d = &ctx.device;
        let gates_hidden_group = pipelines.gates_hidden.bind(d, &params, &[&weights, &obs, &memory, &confidence, &hidden, &gates]);
        let gates_conv_group = pipelines.gates_conv.bind(d, &params, &[&weights, &obs, &memory, &confidence, &hidden, &gates]);
        let fuse_group = pipelines.fuse.bind(d, &params, &[&obs, &gates, &memory, &confidence, &aux, &ring, &readout]);
        let decode_group = pipelines.decode.bind(d, &params, &[&weights, &readout, &confidence, &aux, &labels]);
        Ok(Mapper {
            ctx,
            config,
            pipelines,
            params,
            hits,
            obs,
            hidden,
            gates,
            memory,
            confidence,
            aux,
            ring,
            readout,
            labels,
            gates_hidden_group,
            gates_conv_group,
            fuse_group,
            decode_group,
            inputs: None,
            frames: 0,
            in_flight: Default::default(),
            bank: None,
        })
    }

    pub fn config(&self) -> &MapperConfig {
        &self.config
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    pub fn frames_integrated(&self) -> u32 {
        self.frames
    }

    /// Fuse one frame: upload it and submit every pass, without waiting for the GPU.
    /// A frame that must not be fused is refused with `InvalidFrame`, map untouched.
    pub fn integrate(&mut self, frame: &Frame) -> Result<()> {
        self.config.check_frame(frame)?;
        if self.in_flight.len() >= MAX_FRAMES_IN_FLIGHT {
            let oldest = self.in_flight.pop_front().expect("non-empty");
            self.ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(oldest), timeout: Some(crate::POLL_TIMEOUT) })?;
        }
        self.upload(frame)?;
        let mut encoder = self.encoder();
        for stage in [Stage::Splat, Stage::Lift] {
            self.record(stage, &mut encoder);
        }
        if self.bank.is_some() {
            self.record_bank(&mut encoder)?;
        }
        for stage in [Stage::Gates, Stage::Fuse, Stage::Decode] {
            self.record(stage, &mut encoder);
        }
        self.in_flight.push_back(self.ctx.queue.submit([encoder.finish()]));
        self.frames += 1;
        Ok(())
    }

    /// `integrate`, but each stage submitted and waited for on its own and timed: for
    /// benchmarks (the extra waits make the whole frame slower than `integrate`).
    pub fn integrate_profiled(&mut self, frame: &Frame) -> Result<StageTimes> {
        if self.bank.is_some() {
            return Err(memocc_core::Error::Config("integrate_profiled times the per-frame passes only; profile without a memory bank".into()).into());
        }
        let mut times = StageTimes::default();
        let start = Instant::now();
        self.config.check_frame(frame)?;
        self.upload(frame)?;
        self.ctx.queue.submit([]);
        self.ctx.wait()?;
        times.upload = start.elapsed();
        for (stage, slot) in [
            (Stage::Splat, &mut times.splat),
            (Stage::Lift, &mut times.lift),
            (Stage::Gates, &mut times.gates),
            (Stage::Fuse, &mut times.fuse),
            (Stage::Decode, &mut times.decode),
        ] {
            let start = Instant::now();
            let mut encoder = self.encoder();
            self.record(stage, &mut encoder);
            self.ctx.queue.submit([encoder.finish()]);
            self.ctx.wait()?;
            *slot = start.elapsed();
        }
        self.frames += 1;
        Ok(times)
    }

    /// Between lift and the gates: pool this frame's key into its row; at the scene's
    /// first frame, also retrieve (which needs the key on the host, so the frame so far
    /// is submitted and the key read back) and, on a hit, warm-start the memory and
    /// reset the confidence before the gates read them.
    fn record_bank(&mut self, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        let bank = self.bank.as_mut().expect("called with a bank");
        bank.record_key_pool(&self.ctx, &self.params, &self.obs, encoder)?;
        if !bank.session.awaits_first_frame() {
            return Ok(());
        }
        let fresh = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc frame") });
        self.ctx.queue.submit([std::mem::replace(encoder, fresh).finish()]);
        let pooled: Vec<f32> = buffers::read(&self.ctx, "bank key rows", &bank.rows, bank.pooled_len())?;
        if let Some(token) = bank.session.frame(&pooled)? {
            bank.record_warm_start(&self.ctx, &token, encoder);
            encoder.clear_buffer(&self.confidence, 0, None);
        }
        Ok(())
    }

    /// Use a long-term memory bank for this scene (DESIGN.md section 5; what happens is
    /// in `memocc_core::bank::session`). Must come before the first frame.
    pub fn attach_bank(&mut self, session: BankSession) -> Result<()> {
        memocc_core::check_bank(&self.config, self.frames, &session)?;
        self.bank = Some(Box::new(GpuBank::new(&self.ctx, session, &self.params, &self.obs, &self.memory)?));
        Ok(())
    }

    /// The first frame's retrieval, once it ran.
    pub fn bank_recall(&self) -> Option<&Recall> {
        self.bank.as_ref().and_then(|b| b.session.recall())
    }

    /// End of the scene: the bank entry it contributes (scene key and `F_E(h)`), for the
    /// caller to write back. None without a bank or when no frame saw anything; the bank
    /// is detached either way.
    pub fn finish_scene(&mut self) -> Result<Option<SceneMemory>> {
        match self.bank.take() {
            Some(bank) => bank.finish(&self.ctx),
            None => Ok(None),
        }
    }

    fn encoder(&self) -> wgpu::CommandEncoder {
        self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc frame") })
    }

    /// Write the frame's uniform, depth and labels; (re)allocate the per-pixel buffers
    /// when the image size changes.
    /// Callers check the frame first (`MapperConfig::check_frame`).
    fn upload(&mut self, frame: &Frame) -> Result<()> {
        let params = PassParams::new(&self.config, frame, self.frames);
        let pixels = frame.pixel_count();
        let values_len = frame.pixel_values().len();
        if self.inputs.as_ref().is_none_or(|i| i.pixels != pixels || i.values_len != values_len) {
            let depth = storage(&self.ctx, "depth", pixels)?;
            let labels = storage(&self.ctx, "pixel labels", pixels)?;
            let values = storage(&self.ctx, "pixel probabilities or features", values_len)?;
            let d = &self.ctx.device;
            let splat = self.pipelines.splat.bind(d, &self.params, &[&depth, &labels, &values, &self.hits]);
            let lift = self.pipelines.lift.bind(d, &self.params, &[&depth, &labels, &values, &self.hits, &self.obs]);
            self.inputs = Some(FrameInputs { pixels, values_len, depth, labels, values, splat, lift });
        }
        let inputs = self.inputs.as_ref().expect("allocated above");
        let q = &self.ctx.queue;
        q.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        q.write_buffer(&inputs.depth, 0, bytemuck::cast_slice(&frame.sanitized_depth(self.config.depth_max)));
        q.write_buffer(&inputs.labels, 0, bytemuck::cast_slice(&frame.label_ids()));
        q.write_buffer(&inputs.values, 0, bytemuck::cast_slice(frame.pixel_values()));
        Ok(())
    }

    fn record(&self, stage: Stage, encoder: &mut wgpu::CommandEncoder) {
        let n = self.config.grid.voxel_count();
        let inputs = self.inputs.as_ref().expect("upload() runs before record()");
        let ray = self.config.lift == LiftMode::Ray;
        let p = &self.pipelines;
        match stage {
            Stage::Splat if !ray => {
                encoder.clear_buffer(&self.hits, 0, None);
                p.splat.dispatch(encoder, &inputs.splat, inputs.pixels);
            }
            Stage::Splat => {}
            Stage::Lift => p.lift.dispatch(encoder, &inputs.lift, n),
            Stage::Gates if self.config.fusion.uses_gates() => {
                p.gates_hidden.dispatch(encoder, &self.gates_hidden_group, n);
                p.gates_conv.dispatch(encoder, &self.gates_conv_group, n);
            }
            Stage::Gates => {}
            Stage::Fuse => p.fuse.dispatch(encoder, &self.fuse_group, n),
            Stage::Decode => p.decode.dispatch(encoder, &self.decode_group, n),
        }
    }

    fn layout(&self, channels: u32, element: Element) -> GridLayout {
        GridLayout { grid: self.config.grid, channels, element }
    }

    /// The label grid on the GPU (u32 per voxel), for a renderer to draw without a readback.
    pub fn labels_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.labels, self.layout(1, Element::LabelU32))
    }

    /// Confidence c on the GPU (f32 per voxel).
    pub fn confidence_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.confidence, self.layout(1, Element::F32))
    }

    /// Memory h on the GPU (f32, C planes).
    pub fn memory_buffer(&self) -> (&wgpu::Buffer, GridLayout) {
        (&self.memory, self.layout(self.config.channels(), Element::F32))
    }

    /// Labels, one byte per voxel in grid order (see [`Element::LabelU32`]).
    pub fn read_labels(&self) -> Result<Vec<u8>> {
        let labels: Vec<u32> = buffers::read(&self.ctx, "labels", &self.labels, self.config.grid.voxel_count())?;
        Ok(labels.into_iter().map(|l| l as u8).collect())
    }

    pub fn read_confidence(&self) -> Result<Vec<f32>> {
        buffers::read(&self.ctx, "confidence", &self.confidence, self.config.grid.voxel_count())
    }

    /// Memory h, C x N channel-major.
    pub fn read_memory(&self) -> Result<Vec<f32>> {
        let n = self.config.grid.voxel_count() * self.config.channels() as usize;
        buffers::read(&self.ctx, "memory", &self.memory, n)
    }

    /// The whole persistent state, laid out as `memocc_core::CpuMapper::state`.
    pub fn read_state(&self) -> Result<MemoryState> {
        let n = self.config.grid.voxel_count();
        let c = self.config.channels() as usize;
        let window = self.config.fusion.window_len() as usize;
        Ok(MemoryState {
            memory: self.read_memory()?,
            confidence: self.read_confidence()?,
            aux: buffers::read(&self.ctx, "log-odds", &self.aux, n)?,
            ring: buffers::read(&self.ctx, "window ring", &self.ring, window * (c + 1) * n)?,
        })
    }

    /// Replace the persistent state (a warm start, or a test's chosen state); labels are
    /// decoded again at the next frame. Sizes must match `read_state`'s.
    pub fn load_state(&mut self, state: &MemoryState) -> Result<()> {
        let n = self.config.grid.voxel_count();
        let c = self.config.channels() as usize;
        let window = self.config.fusion.window_len() as usize;
        let sizes = [(state.memory.len(), c * n), (state.confidence.len(), n), (state.aux.len(), n), (state.ring.len(), window * (c + 1) * n)];
        if sizes.iter().any(|(got, want)| got != want) {
            return Err(memocc_core::Error::Config(format!("state sizes {sizes:?} (got, expected) do not fit the grid")).into());
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.memory, 0, bytemuck::cast_slice(&state.memory));
        q.write_buffer(&self.confidence, 0, bytemuck::cast_slice(&state.confidence));
        q.write_buffer(&self.aux, 0, bytemuck::cast_slice(&state.aux));
        if window > 0 {
            q.write_buffer(&self.ring, 0, bytemuck::cast_slice(&state.ring));
        }
        Ok(())
    }

    /// The per-frame buffers of the last frame, laid out as `CpuMapper::intermediates`
    /// (for parity tests and debugging).
    pub fn read_intermediates(&self) -> Result<Intermediates> {
        let n = self.config.grid.voxel_count();
        let c = self.config.channels() as usize;
        let h = self.config.weights.hidden;
        let gated = self.config.fusion.uses_gates();
        let ray = self.config.lift == LiftMode::Ray;
        Ok(Intermediates {
            hits: buffers::read(&self.ctx, "hits", &self.hits, if ray { 0 } else { (c + 1) * n })?,
            obs: buffers::read(&self.ctx, "observation", &self.obs, (c + 2) * n)?,
            hidden: buffers::read(&self.ctx, "gate hidden units", &self.hidden, if gated { 2 * h * n } else { 0 })?,
            gates: buffers::read(&self.ctx, "gates", &self.gates, if gated { 2 * n } else { 0 })?,
            readout: buffers::read(&self.ctx, "readout", &self.readout, c * n)?,
        })
    }
}

impl std::fmt::Debug for Mapper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mapper").field("device", &self.ctx.describe()).field("fusion", &self.config.fusion).field("frames", &self.frames).finish()
    }
}
