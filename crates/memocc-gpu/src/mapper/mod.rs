//! The GPU mapper: memory, confidence and labels live on the device between frames; a
//! frame is one upload and one submission of the passes of `memocc_core::schedule`.
//! Nothing comes back unless a `read_*` method or [`GpuMapper::request_labels`] asks.

use std::collections::VecDeque;
use std::time::Instant;

use memocc_core::bank::{BankSession, Recall, SceneMemory};
use memocc_core::cpu::active_bricks;
use memocc_core::cpu::fuse::{full_support, support_words};
use memocc_core::brick_slots::SlotTable;
use memocc_core::params::{self, label_words, PassParams, UNOBSERVED};
use memocc_core::{schedule, Frame, Geometry, MapperConfig, Stage, StageTimes, Timing};

use crate::bank_passes::GpuBank;
use crate::buffers::{self, storage, FrameImage, VoxelImage};
use crate::passes::{shaders, PassId, Specialisation, Threads, Workgroups};
use crate::readback::read;
use crate::timer::PassTimer;
use crate::tsdf::SurfaceFrame;
use crate::{Context, GpuTsdf, Result};

mod snapshot;
mod state_access;
pub use state_access::{Element, GridLayout};
use state_access::LabelRead;

/// The per-pixel buffers, sized for the current image, and the bind group of every
/// scheduled stage (made again when the image size changes).
struct FrameInputs {
    pixels: usize,
    /// Floats in `values` (probabilities or features per pixel; 1 when there are none).
    values_len: usize,
    /// Depth (r32float, sanitised) and label ids (r32uint) as textures.
    depth: FrameImage,
    labels: FrameImage,
    values: wgpu::Buffer,
    /// The farthest depth of each 16 x 16-pixel tile (`cpu::active_bricks::depth_tiles`).
    tiles: wgpu::Buffer,
    groups: Vec<(Stage, PassId, wgpu::BindGroup)>,
    /// The Bricks stage's dispatches (`GpuMapper::bind_bricks`).
    bricks: Vec<(PassId, wgpu::BindGroup, BrickWork)>,
}

/// What one dispatch of the Bricks stage runs over.
#[derive(Clone, Copy)]
enum BrickWork {
    /// The previous frame's active bricks (the lists before this frame rewrites them).
    PreviousList,
    /// The same, `active_bricks::COLUMN_VOXELS` voxels an invocation.
    PreviousListColumns,
    Threads(usize),
}

pub struct GpuMapper {
    ctx: Context,
    config: MapperConfig,
    params: wgpu::Buffer,
    hits: wgpu::Buffer,
    obs: wgpu::Buffer,
    hidden: VoxelImage,
    /// A word per voxel: its hidden units are those of an unseen voxel with its present
    /// state (gates.wgsl's `hidden`); zeroed wherever the host replaces the state.
    hidden_fresh: wgpu::Buffer,
    gates: wgpu::Buffer,
    memory: wgpu::Buffer,
    confidence: wgpu::Buffer,
    /// The channels each voxel's memory may hold (`MemoryState::support`), then lift's
    /// channels of this frame's x, in one buffer (`support_at`, `xsupport_at` in
    /// prelude.wgsl): fuse and decode stay within the 8 storage buffers per stage of
    /// WebGPU's default limits, as `confidence` holds the log-odds after its N values.
    supports: wgpu::Buffer,
    ring: wgpu::Buffer,
    readout: VoxelImage,
    /// Packed four to a word ([`Element::LabelU8Packed`]).
    labels: wgpu::Buffer,
    /// A word per voxel: its label is its readout's, not yet decoded from its memory
    /// (decode.wgsl's `main` and `settle`).
    from_readout: wgpu::Buffer,
    weights: FrameImage,
    /// The head as decode.wgsl reads it (`Head::texels`; 1 x 1 without a head).
    head: FrameImage,
    /// The geometry layer (`Geometry::Tsdf`) and the marks of its zero crossings per
    /// voxel (one u32 each; a placeholder word for the hits geometry).
    geometry: Option<GpuTsdf>,
    surface: wgpu::Buffer,
    /// The frame's brick lists and their dispatch arguments (`cpu::active_bricks::lists`
    /// layout; indirect usage), and a mark per brick of the grid.
    lists: wgpu::Buffer,
    marks: wgpu::Buffer,
    /// The state was replaced (`load_state`): the next frame decodes every voxel.
    state_replaced: bool,
    inputs: Option<FrameInputs>,
    /// The settings this frame's passes are built for (the mode, the frame's semantics).
    specialisation: Specialisation,
    frames: u32,
    in_flight: VecDeque<wgpu::SubmissionIndex>,
    label_reads: VecDeque<LabelRead>,
    bank: Option<Box<GpuBank>>,
}

/// Frames queued on the GPU before `integrate` waits for the oldest: enough to keep
/// the GPU busy while the host prepares the next frame, few enough that a fast
/// producer cannot pile up uploads without bound.
pub const MAX_FRAMES_IN_FLIGHT: usize = 2;

impl GpuMapper {
    /// A mapper for `config`; without `pool_bricks`, the pool holds what the device's
    /// largest storage binding and its largest per-voxel image allow
    /// (`MapperConfig::with_pool_for`: the readout, an image of C 4-byte texels a voxel,
    /// is smaller than the observation buffer, and the hidden units' image takes the
    /// bytes their buffer did).
    pub fn new(ctx: &Context, config: MapperConfig) -> Result<GpuMapper> {
        let config = config.with_pool_for(buffers::largest_binding(ctx).min(buffers::largest_voxel_image(ctx)) as usize);
        config.validate()?;
        let ctx = ctx.clone();
        let n = config.pool_voxels();
        let c = config.channels() as usize;
        let h = config.weights.padded_hidden();
        let window = config.fusion.window_len() as usize;
        let params = buffers::uniform(&ctx, "params", &PassParams::default());
        // gates.wgsl reads the weights as vec4 texels, WEIGHT_ROW a row.
        let row = shaders::constants::WEIGHT_ROW as usize;
        let mut packed = config.weights.packed();
        let texels = packed.len().div_ceil(4).max(1);
        let (width, height) = (texels.min(row), texels.div_ceil(row));
        packed.resize(4 * width * height, 0.0);
        let weights = FrameImage::new(&ctx, "weights", wgpu::TextureFormat::Rgba32Float, (width as u32, height as u32));
        weights.write(&ctx.queue, bytemuck::cast_slice(&packed));
        let head = match &config.weights.head {
            Some(h) => {
                let widest = ctx.device.limits().max_texture_dimension_2d;
                if h.texel_size().0 > widest {
                    return Err(memocc_core::Error::Config(format!("a head over {c} channels: decode reads it as an image C + 1 texels wide, and this device's images are at most {widest} wide")).into());
                }
                let image = FrameImage::new(&ctx, "decode head", wgpu::TextureFormat::Rgba32Float, h.texel_size());
                image.write(&ctx.queue, bytemuck::cast_slice(&h.texels()));
                image
            }
            None => FrameImage::new(&ctx, "decode head", wgpu::TextureFormat::Rgba32Float, (1, 1)),
        };
        let hits = storage(&ctx, "hits", (c + 1) * n)?;
        let obs = storage(&ctx, "observation", (c + 2) * n)?;
        let hidden = VoxelImage::new(&ctx, "gate hidden units", wgpu::TextureFormat::Rgba32Float, if config.fusion.uses_gates() { 2 * h / 4 * n } else { 1 })?;
        let hidden_fresh = storage(&ctx, "gate hidden units fresh", if config.fusion.uses_gates() { n } else { 1 })?;
        let gates = storage(&ctx, "gates", 2 * n)?;
        let memory = storage(&ctx, "memory", c * n)?;
        let confidence = storage(&ctx, "confidence and log-odds", 2 * n)?;
        let supports = storage(&ctx, "channel supports", 2 * support_words(c) * n)?;
        ctx.queue.write_buffer(&supports, 0, bytemuck::cast_slice(&full_support(n, c, !config.sparse_support())));
        let ring = storage(&ctx, "window ring", window * (c + 1) * n)?;
        let readout = VoxelImage::new(&ctx, "readout", wgpu::TextureFormat::R32Float, c * n)?;
        let labels = storage(&ctx, "labels", label_words(n))?;
        let from_readout = storage(&ctx, "labels from readout", n)?;
        // Unobserved until the first frame says otherwise.
        ctx.queue.write_buffer(&labels, 0, &vec![UNOBSERVED; 4 * label_words(n)]);
        let geometry = match config.geometry {
            Geometry::Tsdf { voxel, trunc } => Some(GpuTsdf::new(&ctx, config.tsdf_config(voxel, trunc))?),
            Geometry::Hits => None,
        };
        let surface = storage(&ctx, "surface marks", if geometry.is_some() { n } else { 1 })?;
        let bricks = active_bricks::brick_count(&config.grid);
        let slots = config.pool_bricks() as usize;
        let lists = buffers::indirect_storage(&ctx, "brick lists", active_bricks::lists::words(bricks, slots))?;
        let empty = SlotTable::new(config.grid, slots as u32);
        ctx.queue.write_buffer(&lists, 4 * active_bricks::lists::slot_table(bricks) as u64, bytemuck::cast_slice(&empty.words()));
        // Marks: seen, then dilated, per brick.
        let marks = storage(&ctx, "brick marks", 2 * bricks)?;
        Ok(GpuMapper {
            ctx,
            config,
            params,
            hits,
            obs,
            hidden,
            hidden_fresh,
            gates,
            memory,
            confidence,
            supports,
            ring,
            readout,
            labels,
            from_readout,
            weights,
            head,
            geometry,
            surface,
            lists,
            marks,
            state_replaced: false,
            inputs: None,
            specialisation: Specialisation::default(),
            frames: 0,
            in_flight: Default::default(),
            label_reads: Default::default(),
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
        self.ctx.check()?;
        self.config.check_frame(frame)?;
        if self.in_flight.len() >= MAX_FRAMES_IN_FLIGHT {
            let oldest = self.in_flight.pop_front().expect("non-empty");
            self.ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(oldest), timeout: Some(crate::POLL_TIMEOUT) })?;
        }
        self.upload(frame)?;
        let mut encoder = self.encoder();
        for stage in schedule(&self.config, self.bank.is_some()) {
            match stage {
                Stage::Bank => self.record_bank(&mut encoder)?,
                Stage::Tsdf => self.fuse_geometry(frame, false).map(|_| ())?,
                _ => self.record(stage, &mut encoder, None),
            }
        }
        self.in_flight.push_back(self.ctx.queue.submit([encoder.finish()]));
        self.ctx.check()?;
        self.frames += 1;
        Ok(())
    }

    /// `integrate`, with each stage timed: by GPU timestamps in one submission where
    /// the device has them, else by submitting and waiting for each stage on its own.
    /// For benchmarks; the result says which (`StageTimes::timing`).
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
        let mut stages = schedule(&self.config, false);
        if stages.first() == Some(&Stage::Tsdf) {
            // The geometry layer submits its own passes (it waits for its state words).
            times.record(Stage::Tsdf, self.fuse_geometry(frame, true)?);
            stages.remove(0);
        }
        if let Some(mut timer) = PassTimer::new(&self.ctx, stages.len() as u32) {
            times.timing = Timing::GpuTimestamps;
            let mut encoder = self.encoder();
            for &stage in &stages {
                self.record(stage, &mut encoder, Some(&mut timer));
            }
            timer.resolve(&mut encoder);
            self.ctx.queue.submit([encoder.finish()]);
            for (label, elapsed) in timer.durations(&self.ctx)? {
                let stage = stages.iter().copied().find(|s| s.name() == label).expect("timed passes are stages");
                times.record(stage, elapsed);
            }
        } else {
            times.timing = Timing::SubmitAndWait;
            for stage in stages {
                let start = Instant::now();
                let mut encoder = self.encoder();
                self.record(stage, &mut encoder, None);
                self.ctx.queue.submit([encoder.finish()]);
                self.ctx.wait()?;
                times.record(stage, start.elapsed());
            }
        }
        self.frames += 1;
        Ok(times)
    }

    /// The Tsdf stage: the geometry layer fuses the frame in its own submission, which it
    /// waits for (it reads back whether its table or pool must grow); returns the GPU
    /// time of its passes when `profiled`.
    fn fuse_geometry(&mut self, frame: &Frame, profiled: bool) -> Result<std::time::Duration> {
        let geometry = self.geometry.as_mut().expect("scheduled with a TSDF");
        let sfw = self.config.scene_from_world;
        if profiled {
            let (_, t) = geometry.integrate_profiled(frame, &sfw)?;
            return Ok(t.allocate + t.integrate);
        }
        geometry.integrate(frame, &sfw)?;
        Ok(std::time::Duration::ZERO)
    }

    /// The geometry layer (`Geometry::Tsdf`), e.g. for its mesh.
    pub fn geometry(&self) -> Option<&GpuTsdf> {
        self.geometry.as_ref()
    }

    /// The bank stage: pool this frame's key into its row; at the scene's first frame,
    /// also retrieve (which needs the key on the host, so the frame so far is submitted
    /// and the key read back) and, on a hit, warm-start the memory and reset the
    /// confidence before the gates read them.
    fn record_bank(&mut self, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        let bank = self.bank.as_mut().expect("scheduled with a bank");
        bank.record_key_pool(&self.ctx, &self.obs, encoder)?;
        if !bank.session.awaits_first_frame() {
            return Ok(());
        }
        let fresh = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc frame") });
        self.ctx.queue.submit([std::mem::replace(encoder, fresh).finish()]);
        let pooled: Vec<f32> = read(&self.ctx, "bank key rows", &bank.rows, bank.pooled_len())?;
        if let Some(token) = bank.session.frame(&pooled)? {
            bank.record_warm_start(&self.ctx, &token, encoder);
            encoder.clear_buffer(&self.confidence, 0, Some(4 * self.config.pool_voxels() as u64));
            encoder.clear_buffer(&self.hidden_fresh, 0, None);
            // The warm start fills every channel.
            let (n, c) = (self.config.pool_voxels(), self.config.channels() as usize);
            self.ctx.queue.write_buffer(&self.supports, 0, bytemuck::cast_slice(&full_support(n, c, true)));
        }
        Ok(())
    }

    /// Use a long-term memory bank for this scene (docs/ARCHITECTURE.md, "Long-term
    /// memory"; what happens is in `memocc_core::bank::session`). Before the first frame.
    pub fn attach_bank(&mut self, session: BankSession) -> Result<()> {
        memocc_core::check_bank(&self.config, self.frames, &session)?;
        // The bank pools and upsamples the whole grid: every brick takes a slot.
        let mut slots = self.read_slots()?;
        if !slots.allocate_all() {
            return Err(memocc_core::pool_too_small(&self.config, "a memory bank").into());
        }
        self.write_slots(&slots);
        self.bank = Some(Box::new(GpuBank::new(&self.ctx, session, &self.obs, &self.memory)?));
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

    /// After the host replaced memory or confidence: every voxel's hidden units are
    /// computed again at the next frame (gates.wgsl's `hidden`).
    fn forget_hidden_units(&self) {
        let mut encoder = self.encoder();
        encoder.clear_buffer(&self.hidden_fresh, 0, None);
        self.ctx.queue.submit([encoder.finish()]);
    }

    fn encoder(&self) -> wgpu::CommandEncoder {
        self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc frame") })
    }

    /// Write the frame's uniform, depth and labels; (re)allocate the per-pixel buffers
    /// when the image size changes. Callers check the frame first.
    fn upload(&mut self, frame: &Frame) -> Result<()> {
        let params = PassParams::new(&self.config, frame, self.frames).with_mapper_state(std::mem::take(&mut self.state_replaced), self.bank.is_some());
        self.specialisation = Specialisation::of(&params);
        let pixels = frame.pixel_count();
        let values_len = frame.pixel_values().len();
        let [tw, th] = active_bricks::tile_dims(&params);
        let tile_bytes = 4 * (tw * th).max(1) as u64;
        let size = (frame.width, frame.height);
        if self.inputs.as_ref().is_none_or(|i| i.depth.size() != size || i.values_len != values_len || i.tiles.size() != tile_bytes) {
            let depth = FrameImage::new(&self.ctx, "depth", wgpu::TextureFormat::R32Float, size);
            let labels = FrameImage::new(&self.ctx, "pixel labels", wgpu::TextureFormat::R32Uint, size);
            let values = storage(&self.ctx, "pixel probabilities or features", values_len)?;
            let tiles = storage(&self.ctx, "depth tiles", (tw * th) as usize)?;
            let mut inputs = FrameInputs { pixels, values_len, depth, labels, values, tiles, groups: Vec::new(), bricks: Vec::new() };
            for stage in schedule(&self.config, false).into_iter().filter(|s| !matches!(s, Stage::Tsdf | Stage::Surface | Stage::Bricks)) {
                let (pass, group) = self.bind(stage, &inputs);
                inputs.groups.push((stage, pass, group));
            }
            inputs.bricks = self.bind_bricks(&inputs);
            self.inputs = Some(inputs);
        }
        let inputs = self.inputs.as_ref().expect("allocated above");
        let q = &self.ctx.queue;
        q.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        inputs.depth.write(q, bytemuck::cast_slice(&frame.sanitized_depth(self.config.depth_max)));
        inputs.labels.write(q, bytemuck::cast_slice(&frame.label_ids()));
        q.write_buffer(&inputs.values, 0, bytemuck::cast_slice(frame.pixel_values()));
        Ok(())
    }

    /// The pass of a stage and its bind group over this mapper's buffers and images: the
    /// one place that says which resource each binding of each pass gets.
    fn bind(&self, stage: Stage, i: &FrameInputs) -> (PassId, wgpu::BindGroup) {
        use shaders::*;
        let buffer = wgpu::Buffer::as_entire_binding;
        let (params, obs, hits, memory, confidence) = (buffer(&self.params), buffer(&self.obs), buffer(&self.hits), buffer(&self.memory), buffer(&self.confidence));
        let (values, lists, supports) = (buffer(&i.values), buffer(&self.lists), buffer(&self.supports));
        let (depth_image, label_image) = (i.depth.binding(), i.labels.binding());
        let (pass, resources): (PassId, Vec<wgpu::BindingResource<'_>>) = match stage {
            Stage::Splat => {
                let surface = buffer(&self.surface);
                (PassId::Splat, splat::main::Bindings { params, depth_image, label_image, values, hits, lists, surface }.in_order().into())
            }
            Stage::Lift => {
                let surface = buffer(&self.surface);
                (PassId::Lift, lift::main::Bindings { params, depth_image, label_image, values, hits, obs, surface, lists, supports }.in_order().into())
            }
            Stage::ProjectVote => (PassId::ProjectVote, project_vote::main::Bindings { params, depth_image, label_image, values, obs, lists }.in_order().into()),
            Stage::GatesHidden => {
                let (weights, hidden_out, hidden_fresh) = (self.weights.binding(), self.hidden.binding(), buffer(&self.hidden_fresh));
                let bindings = gates::hidden::Bindings { params, weights, obs, memory, confidence, hidden_out, lists, supports, hidden_fresh };
                (PassId::GatesHidden, bindings.in_order().into())
            }
            Stage::GatesConv => {
                let (weights, hidden_units, gates) = (self.weights.binding(), self.hidden.binding(), buffer(&self.gates));
                (PassId::GatesConv, gates::conv::Bindings { params, weights, obs, hidden_units, gates, lists }.in_order().into())
            }
            Stage::Fuse => {
                let (gates, ring, readout) = (buffer(&self.gates), buffer(&self.ring), self.readout.binding());
                (PassId::Fuse, fuse::main::Bindings { params, obs, gates, memory, confidence, ring, readout, lists, supports }.in_order().into())
            }
            Stage::Decode => {
                let (head, readout, labels, from_readout) = (self.head.binding(), self.readout.binding(), buffer(&self.labels), buffer(&self.from_readout));
                let bindings = decode::main::Bindings { params, head, readout, confidence, labels, memory, obs, lists, supports, from_readout };
                (PassId::Decode, bindings.in_order().into())
            }
            Stage::Bank | Stage::Tsdf | Stage::Surface | Stage::Bricks => unreachable!("bound by bank_passes, GpuTsdf and record_bricks"),
        };
        (pass, self.ctx.specialised_pipeline(pass, self.specialisation).bind_resources(&self.ctx.device, resources))
    }

    /// Record one stage's pass (the bank stage is `record_bank`, the geometry layer's
    /// frame `fuse_geometry`).
    fn record(&self, stage: Stage, encoder: &mut wgpu::CommandEncoder, timer: Option<&mut PassTimer>) {
        let timestamps = timer.map(|t| t.next(stage.name()));
        match stage {
            Stage::Surface => {
                let geometry = self.geometry.as_ref().expect("scheduled with a TSDF");
                let inputs = self.inputs.as_ref().expect("upload() runs before record()");
                let frame = SurfaceFrame { depth: &inputs.depth, labels: &inputs.labels, values: &inputs.values, hits: &self.hits };
                return geometry.record_surface(encoder, &self.params, &self.lists, &self.surface, frame, self.specialisation, timestamps);
            }
            Stage::Bricks => return self.record_bricks(encoder, timestamps),
            _ => {}
        }
        let inputs = self.inputs.as_ref().expect("upload() runs before record()");
        let (_, pass, group) = inputs.groups.iter().find(|g| g.0 == stage).expect("every scheduled stage is bound");
        let pipeline = self.ctx.specialised_pipeline(*pass, self.specialisation);
        let bytes = |word: u32| 4 * word as u64;
        match pipeline.def.threads {
            Threads::Pixels => pipeline.dispatch(encoder, group, inputs.pixels, timestamps),
            Threads::PixelRuns => pipeline.dispatch(encoder, group, inputs.pixels.div_ceil(shaders::constants::SPLAT_PIXELS as usize), timestamps),
            Threads::Voxels => pipeline.dispatch(encoder, group, self.config.pool_voxels(), timestamps),
            Threads::ActiveVoxels => pipeline.dispatch_indirect(encoder, group, &self.lists, bytes(active_bricks::lists::ACTIVE_ARGS), timestamps),
            Threads::DilatedVoxelColumns => pipeline.dispatch_indirect(encoder, group, &self.lists, bytes(active_bricks::lists::DILATED_ARGS), timestamps),
            Threads::ActiveVoxelColumns => pipeline.dispatch_indirect(encoder, group, &self.lists, bytes(active_bricks::lists::ACTIVE_COLUMN_ARGS), timestamps),
            _ => unreachable!("per-frame passes run over pixels, voxels or brick lists"),
        }
    }

    /// The Bricks stage's dispatches in recording order, each with its bind group and
    /// workgroups (made with the frame inputs): this frame's depth tiles and marks, then
    /// settle the labels of the previous frame's bricks this frame does not mark and
    /// reset what its bricks left, then this frame's lists, slots and counts
    /// (`decode.wgsl::settle`, `active_bricks.wgsl`).
    fn bind_bricks(&self, inputs: &FrameInputs) -> Vec<(PassId, wgpu::BindGroup, BrickWork)> {
        use shaders::active_bricks::*;
        let (ctx, params, lists, marks, obs) = (&self.ctx, &self.params, &self.lists, &self.marks, &self.obs);
        let (readout, confidence, labels, memory) = (&self.readout, &self.confidence, &self.labels, &self.memory);
        let tiles = &inputs.tiles;
        let bricks = active_bricks::brick_count(&self.config.grid);
        let buffer = wgpu::Buffer::as_entire_binding;
        let settle = shaders::decode::settle::Bindings {
            params: buffer(params),
            head: self.head.binding(),
            readout: readout.binding(),
            confidence: buffer(confidence),
            labels: buffer(labels),
            memory: buffer(memory),
            obs: buffer(obs),
            lists: buffer(lists),
            supports: buffer(&self.supports),
            marks: buffer(marks),
        };
        let wg = params::WORKGROUP_SIZE as usize;
        let pipeline = |id: PassId| ctx.specialised_pipeline(id, self.specialisation);
        let bind = |id: PassId, buffers: Vec<&wgpu::Buffer>| pipeline(id).bind(&ctx.device, &buffers);
        let tiles_group = pipeline(PassId::ActiveBricksTiles).bind_resources(
            &ctx.device,
            tiles_of_depth::Bindings { params: params.as_entire_binding(), depth_image: inputs.depth.binding(), tiles: tiles.as_entire_binding() }.in_order().into(),
        );
        vec![
            (PassId::ActiveBricksTiles, tiles_group, BrickWork::Threads(tiles.size() as usize / 4)),
            (PassId::ActiveBricksMark, bind(PassId::ActiveBricksMark, mark::Bindings { params, lists, marks, tiles }.in_order().to_vec()), BrickWork::Threads(bricks)),
            (PassId::DecodeSettle, pipeline(PassId::DecodeSettle).bind_resources(&ctx.device, settle.in_order().into()), BrickWork::PreviousListColumns),
            (PassId::ActiveBricksReset, bind(PassId::ActiveBricksReset, reset::Bindings { params, hits: &self.hits, obs, previous: lists }.in_order().to_vec()), BrickWork::PreviousList),
            (PassId::ActiveBricksList, bind(PassId::ActiveBricksList, list::Bindings { params, lists, marks }.in_order().to_vec()), BrickWork::Threads(bricks)),
            (PassId::ActiveBricksAllocate, bind(PassId::ActiveBricksAllocate, allocate::Bindings { params, lists, marks }.in_order().to_vec()), BrickWork::Threads(wg)),
            (PassId::ActiveBricksFinish, bind(PassId::ActiveBricksFinish, finish::Bindings { lists }.in_order().to_vec()), BrickWork::Threads(1)),
        ]
    }

    /// The Bricks stage, in one compute pass (each dispatch sees the one before).
    fn record_bricks(&self, encoder: &mut wgpu::CommandEncoder, timestamps: Option<wgpu::ComputePassTimestampWrites>) {
        let inputs = self.inputs.as_ref().expect("upload() runs before record()");
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("active_bricks"), timestamp_writes: timestamps });
        for (id, group, work) in &inputs.bricks {
            let workgroups = match *work {
                BrickWork::PreviousList => Workgroups::Indirect(&self.lists, 4 * active_bricks::lists::ACTIVE_ARGS as u64),
                BrickWork::PreviousListColumns => Workgroups::Indirect(&self.lists, 4 * active_bricks::lists::ACTIVE_COLUMN_ARGS as u64),
                BrickWork::Threads(threads) => Workgroups::Threads(threads),
            };
            self.ctx.specialised_pipeline(*id, self.specialisation).record(&mut pass, group, workgroups);
        }
    }
}

impl std::fmt::Debug for GpuMapper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuMapper").field("device", &self.ctx.describe()).field("fusion", &self.config.fusion).field("frames", &self.frames).finish()
    }
}
