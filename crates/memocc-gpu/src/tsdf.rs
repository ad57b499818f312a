//! The geometry layer on the GPU: [`GpuTsdf`] does what `memocc_core::tsdf::TsdfVolume`
//! does with the CPU twins, pass for pass (allocate, grow and retry, integrate, marching
//! cubes in tsdf_mesh.rs), with the index and layers resident on the device.
//!
//! Buffers (the words of `memocc_core::bricks`):
//! - `table` (2 u32 per entry: key, slot), `stamps` (u32 per entry), `active` (u32 per
//!   entry: a frame lists each entry at most once, so it can never overflow), `coords`
//!   (vec4<i32> per slot); the layers `tsdf`, `weight` and `color` (one 4-byte texel per
//!   voxel, slot-major, in 2-D textures: tsdf_layers.rs). The pool holds at most
//!   [`MAX_BRICKS`] (65,536 bricks, 33.5 M voxels, 128 MiB a layer). A scene that needs
//!   more is refused with an error naming that capacity, never truncated.
//! - `state` ([`state`] words): slot counter (kept across frames), flags, active count,
//!   the first brick refused for the key range. `indirect`: the integration's workgroup
//!   counts, written on the device by `tsdf_allocate.finish`.
//!
//! Per frame, one submission: copies of the frame's depth (raw; the shaders test
//! validity) and packed colour from one of two staging buffers (frame_upload.rs; the
//! next frame's is written while this one runs, `integrate_before`), allocation (per
//! pixel), finish (zero workgroups when any flag is up, so a frame that must be rerun
//! or refused leaves the TSDF untouched),
//! integration (indirect, one workgroup per active brick), then a 32-byte readback of
//! `state`, which `FrameStats` and the growth decision need. On a flag the host grows
//! and reruns the frame, as `TsdfVolume::integrate` does:
//! - pool full: the layers and coords are reallocated and copied on the device, and
//!   `tsdf_allocate.rebuild_coords` rewrites the coordinates of every slot from the table;
//! - table full (and between frames when the load passes 1/2): the table is read back,
//!   rehashed on the host by `BrickIndex::grow_table` (the twin's own code, so both rehash
//!   identically) and uploaded. Growth is rare (the table doubles), the readback a few MiB.

use std::collections::BTreeMap;

use memocc_core::bricks::{unpack_key, BrickIndex, TsdfLayers, BRICK_VOXELS, EMPTY_KEY, FLAG_OUT_OF_RANGE, FLAG_POOL_FULL, FLAG_TABLE_FULL};
use memocc_core::tsdf::{FrameStats, Mesh, TsdfConfig, TsdfParams};
use memocc_core::snapshot::{Array, Snapshot};
use memocc_core::{Frame, Pose};

use crate::buffers::{storage, storage_init, uniform, FrameImage, STORAGE};
use crate::frame_upload::{FrameUpload, Layout};
use crate::passes::{shaders, PassId, Specialisation};
use crate::readback::{read, wait_mapped};
use crate::timer::PassTimer;
use crate::tsdf_layers::Layers;
use crate::{Context, Error, Result};

/// The most bricks a [`GpuTsdf`] holds: a layer of these is 8,192 rows of 8 bricks, the
/// largest 2-D texture every WebGPU device makes (and 128 MiB, the storage-binding
/// limit of lavapipe that the semantic layers and the mesh buffers still meet).
pub const MAX_BRICKS: u32 = 65536;

/// Words of the state buffer (`STATE_*` in shaders/prelude.wgsl).
pub mod state {
    pub const COUNT: u32 = 0;
    pub const FLAGS: u32 = 1;
    pub const ACTIVE: u32 = 2;
    /// 1 once a refused brick is recorded in the next three words.
    pub const REFUSED: u32 = 3;
    pub const WORDS: usize = 8;
}

pub use memocc_core::tsdf::TsdfTiming;
pub use crate::tsdf_mesh::DeviceMesh;

/// The frame `record_surface` reads at the crossings, and the splat counters it adds to.
pub(crate) struct SurfaceFrame<'a> {
    pub depth: &'a FrameImage,
    pub labels: &'a FrameImage,
    pub values: &'a wgpu::Buffer,
    pub hits: &'a wgpu::Buffer,
}

/// A TSDF + colour volume on sparse bricks, on the GPU.
pub struct GpuTsdf {
    pub(crate) ctx: Context,
    pub(crate) config: TsdfConfig,
    /// Host mirror of what `TsdfParams::new` reads from an index (origin, capacities).
    pub(crate) shape: BrickIndex,
    /// Slots handed out, as of the last readback.
    pub(crate) count: u32,
    passes: u32,
    params: wgpu::Buffer,
    /// The frame's raw depth (r32float) and packed colour (r32uint); recreated when the
    /// frame size changes. Textures, not storage buffers: lavapipe loads a texel for 8
    /// lanes with one gather, a storage word with a loop over the lanes.
    depth_image: FrameImage,
    color_image: FrameImage,
    /// tsdf_allocate's filter of the bricks the pass already inserted (r32uint, 65,536
    /// texels), made anew before its tags repeat.
    recent_bricks: FrameImage,
    pub(crate) table: wgpu::Buffer,
    stamps: wgpu::Buffer,
    active: wgpu::Buffer,
    pub(crate) coords: wgpu::Buffer,
    pub(crate) state: wgpu::Buffer,
    indirect: wgpu::Buffer,
    /// Mappable copy of `state`, filled by the frame's own submission (no second one).
    state_staging: wgpu::Buffer,
    pub(crate) layers: Layers,
    /// Allocation and finish; the integration's two entry points (general, registered).
    groups: Option<[wgpu::BindGroup; 2]>,
    integrate_groups: [Option<wgpu::BindGroup>; 2],
    timer: Option<PassTimer>,
    upload: FrameUpload,
}

fn indirect_buffer(ctx: &Context) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("tsdf integrate indirect"),
        size: 16,
        usage: STORAGE | wgpu::BufferUsages::INDIRECT,
        mapped_at_creation: false,
    })
}

fn recent_bricks(ctx: &Context) -> FrameImage {
    FrameImage::new(ctx, "tsdf recent bricks", wgpu::TextureFormat::R32Uint, (shaders::constants::LAYER_WIDTH, shaders::constants::RECENT_ROWS))
}

/// Map the state's staging copy once `submission` is done and take its words.
fn read_state(ctx: &Context, staging: &wgpu::Buffer, submission: wgpu::SubmissionIndex) -> Result<Vec<u32>> {
    Ok(bytemuck::pod_collect_to_vec(&wait_mapped(ctx, "tsdf state", staging, submission)?))
}

impl GpuTsdf {
    pub fn new(ctx: &Context, config: TsdfConfig) -> Result<GpuTsdf> {
        config.validate()?;
        ctx.check_storage_textures(&[PassId::TsdfIntegrate, PassId::MarchingCubesVertices])?;
        let mut shape = BrickIndex::new(config.origin_brick, config.table_capacity, config.pool_capacity.min(MAX_BRICKS))?;
        shape.coords = Vec::new();
        shape.stamps = Vec::new();
        let capacity = shape.capacity() as usize;
        let pool = shape.pool_capacity;
        let table = storage_init(ctx, "tsdf hash table", bytemuck::cast_slice(&shape.table));
        shape.table = vec![EMPTY_KEY; 2 * capacity];
        let layers = Layers::new(ctx, pool)?;
        let volume = GpuTsdf {
            ctx: ctx.clone(),
            params: uniform(ctx, "tsdf params", &TsdfParams::default()),
            depth_image: FrameImage::new(ctx, "tsdf depth image", wgpu::TextureFormat::R32Float, (1, 1)),
            color_image: FrameImage::new(ctx, "tsdf colour image", wgpu::TextureFormat::R32Uint, (1, 1)),
            recent_bricks: recent_bricks(ctx),
            table,
            stamps: storage(ctx, "tsdf stamps", capacity)?,
            active: storage(ctx, "tsdf active list", capacity)?,
            coords: storage(ctx, "tsdf brick coords", pool as usize * 4)?,
            state: storage(ctx, "tsdf state", state::WORDS)?,
            indirect: indirect_buffer(ctx),
            state_staging: ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("tsdf state staging"),
                size: (state::WORDS * 4) as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            layers,
            groups: None,
            integrate_groups: [None, None],
            timer: None,
            upload: FrameUpload::default(),
            config,
            shape,
            count: 0,
            passes: 0,
        };
        Ok(volume)
    }

    pub fn config(&self) -> &TsdfConfig {
        &self.config
    }

    /// Bricks allocated.
    pub fn bricks(&self) -> u32 {
        self.count.min(self.shape.pool_capacity)
    }

    /// Bytes of GPU memory the index and layers take, per allocated voxel.
    pub fn bytes_per_voxel(&self) -> f64 {
        let entries = self.shape.capacity() as usize;
        let pool = self.shape.pool_capacity as usize;
        let index = entries * 4 * 4 + pool * 16; // table (2 words), stamps, active; coords
        let layers = pool * BRICK_VOXELS * TsdfLayers::BYTES_PER_VOXEL;
        (index + layers) as f64 / (self.bricks() as f64 * 512.0).max(1.0)
    }

    /// Allocate and integrate one frame (see the module comment). Refusals as
    /// `TsdfVolume::integrate`: an invalid frame, or a brick beyond the key range (the
    /// bricks allocated before the refusal stay allocated and unobserved).
    pub fn integrate(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<FrameStats> {
        self.integrate_inner(frame, None, scene_from_world, false).map(|(s, _)| s)
    }

    /// [`Self::integrate`] that also writes `next`, the frame of the next call, into a
    /// staging buffer while the GPU works on `frame`, so that the next call only submits
    /// (a stream of frames, one ahead: the host's upload overlaps the GPU). A next call
    /// with another frame than `next` uploads that frame itself; a `next` that would be
    /// refused is refused by its own call.
    pub fn integrate_before(&mut self, frame: &Frame, next: &Frame, scene_from_world: &Pose) -> Result<FrameStats> {
        self.integrate_inner(frame, Some(next), scene_from_world, false).map(|(s, _)| s)
    }

    /// [`Self::integrate`] with the GPU time of allocation and integration (timestamps;
    /// zero where the adapter has none). Waits for the timestamps, so it is slower.
    pub fn integrate_profiled(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<(FrameStats, TsdfTiming)> {
        if self.timer.is_none() {
            self.timer = PassTimer::new(&self.ctx, 32);
        }
        self.integrate_inner(frame, None, scene_from_world, true)
    }

    /// The frame's textures at its images' sizes (made again when they change).
    fn fit_images(&mut self, layout: &Layout) {
        if self.depth_image.size() != layout.depth_size {
            self.depth_image = FrameImage::new(&self.ctx, "tsdf depth image", wgpu::TextureFormat::R32Float, layout.depth_size);
            self.groups = None;
        }
        if layout.color_pitch > 0 && self.color_image.size() != layout.color_size {
            self.color_image = FrameImage::new(&self.ctx, "tsdf colour image", wgpu::TextureFormat::R32Uint, layout.color_size);
            self.groups = None;
        }
    }

    fn bind_frame(&mut self) {
        if self.groups.is_some() {
            return;
        }
        let ctx = &self.ctx;
        let (tp, table, stamps, coords, state, active) = (&self.params, &self.table, &self.stamps, &self.coords, &self.state, &self.active);
        let buffer = wgpu::Buffer::as_entire_binding;
        let depth_image = self.depth_image.binding();
        let allocate = ctx.pipeline(PassId::TsdfAllocate).bind_resources(
            &ctx.device,
            shaders::tsdf_allocate::main::Bindings {
                tp: buffer(tp),
                depth_image: depth_image.clone(),
                table: buffer(table),
                stamps: buffer(stamps),
                coords: buffer(coords),
                state: buffer(state),
                active_list: buffer(active),
                recent_bricks: self.recent_bricks.binding(),
            }
            .in_order()
            .into(),
        );
        let finish = ctx.pipeline(PassId::TsdfAllocateFinish).bind(&ctx.device, &shaders::tsdf_allocate::finish::Bindings { state, indirect: &self.indirect }.in_order());
        self.groups = Some([allocate, finish]);
        self.integrate_groups = [None, None];
    }

    /// The integration's pass for a frame whose colour is registered to depth or not,
    /// and its bind group (made on first use, so a run builds only the pipelines its
    /// frames need).
    fn integrate_pass(&mut self, registered: bool) -> PassId {
        let pass = if registered { PassId::TsdfIntegrateRegistered } else { PassId::TsdfIntegrate };
        if self.integrate_groups[registered as usize].is_none() {
            let buffer = wgpu::Buffer::as_entire_binding;
            let bindings = shaders::tsdf_integrate::main::Bindings {
                tp: buffer(&self.params),
                depth_image: self.depth_image.binding(),
                color_image: self.color_image.binding(),
                table: buffer(&self.table),
                coords: buffer(&self.coords),
                state: buffer(&self.state),
                active_list: buffer(&self.active),
                tsdf: self.layers.tsdf.binding(),
                weight: self.layers.weight.binding(),
                color: self.layers.color.binding(),
            };
            let group = self.ctx.pipeline(pass).bind_resources(&self.ctx.device, bindings.in_order().into());
            self.integrate_groups[registered as usize] = Some(group);
        }
        pass
    }

    fn params(&self, frame: &Frame, scene_from_world: &Pose) -> TsdfParams {
        TsdfParams::new(&self.config, &self.shape, frame, scene_from_world, self.passes)
    }

    fn integrate_inner(&mut self, frame: &Frame, next: Option<&Frame>, scene_from_world: &Pose, profiled: bool) -> Result<(FrameStats, TsdfTiming)> {
        self.ctx.check()?;
        let (staging, layout) = self.upload.frame(&self.ctx, frame)?;
        self.fit_images(&layout);
        let mut stats = FrameStats::default();
        let mut timing = TsdfTiming::default();
        let before = self.count;
        if self.count as u64 * 2 > self.shape.capacity() as u64 {
            let target = (self.count as u64 * 2 + 1).next_power_of_two().min(u32::MAX as u64 / 2) as u32;
            self.grow_table(target)?;
        }
        let stride = self.config.alloc_stride.max(1);
        let samples = (frame.width.div_ceil(stride) * frame.height.div_ceil(stride)) as usize;
        let allocate_threads = samples.div_ceil(shaders::constants::ALLOCATE_PIXELS as usize);
        let mut first = true;
        loop {
            self.passes += 1;
            let params = self.params(frame, scene_from_world);
            if params.table[2] % 65535 == 0 {
                // The filter's tags would repeat: a fresh (zero) image holds none.
                self.recent_bricks = recent_bricks(&self.ctx);
                self.groups = None;
            }
            let q = &self.ctx.queue;
            q.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
            q.write_buffer(&self.state, 4, bytemuck::cast_slice(&[0u32; state::WORDS - 1]));
            self.bind_frame();
            let registered = params.sampling[3] != 0;
            let pass = self.integrate_pass(registered);
            let [allocate, finish] = self.groups.as_ref().expect("bound above");
            let integrate = self.integrate_groups[registered as usize].as_ref().expect("bound above");
            let mut encoder = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("tsdf frame") });
            let mut timer = if profiled { self.timer.take() } else { None };
            if let Some(t) = timer.as_mut() {
                t.labels.clear();
            }
            let ctx = &self.ctx;
            if first {
                let upload = self.upload.buffer(staging);
                self.depth_image.copy_from(&mut encoder, upload, 0, layout.depth_pitch);
                if layout.color_pitch > 0 {
                    self.color_image.copy_from(&mut encoder, upload, layout.color_offset(), layout.color_pitch);
                }
            }
            ctx.pipeline(PassId::TsdfAllocate).dispatch(&mut encoder, allocate, allocate_threads, timer.as_mut().map(|t| t.next("tsdf_allocate")));
            ctx.pipeline(PassId::TsdfAllocateFinish).dispatch(&mut encoder, finish, 1, None);
            ctx.pipeline(pass).dispatch_indirect(&mut encoder, integrate, &self.indirect, 0, timer.as_mut().map(|t| t.next("tsdf_integrate")));
            if let Some(t) = timer.as_ref() {
                t.resolve(&mut encoder);
            }
            encoder.copy_buffer_to_buffer(&self.state, 0, &self.state_staging, 0, (state::WORDS * 4) as u64);
            let submission = ctx.queue.submit([encoder.finish()]);
            if first {
                self.upload.submitted();
                if let Some(next) = next {
                    self.upload.stage(&self.ctx, next);
                }
                first = false;
            }
            let words = read_state(&self.ctx, &self.state_staging, submission)?;
            if let Some(t) = timer {
                let d = t.durations(ctx);
                self.timer = Some(t);
                let d = d?;
                timing.allocate += d[0].1;
                timing.integrate += d[1].1;
            }
            self.count = words[state::COUNT as usize];
            let flags = words[state::FLAGS as usize];
            if flags & FLAG_OUT_OF_RANGE != 0 {
                let b = [4, 5, 6].map(|i| words[i] as i32);
                return Err(self.shape.out_of_range(b, self.config.voxel).into());
            }
            if flags & FLAG_POOL_FULL != 0 {
                self.grow_pool(self.count, &params)?;
                stats.pool_growths += 1;
            }
            if flags & FLAG_TABLE_FULL != 0 {
                self.grow_table(self.shape.capacity() * 2)?;
                stats.table_growths += 1;
            }
            if flags != 0 {
                // The integration was skipped on the device: rerun the frame.
                continue;
            }
            stats.active_bricks = words[state::ACTIVE as usize] as usize;
            stats.new_bricks = self.count - before;
            return Ok((stats, timing));
        }
    }

    /// Record `tsdf_surface` over the last frame's active bricks: marks in `surface` (one
    /// u32 per semantic voxel id of `pass_params`' pool, cleared here first; `lists`
    /// holds the pool's slot table) where the zero level set crosses a semantic voxel.
    /// Dispatched from the integration's indirect counts, so it follows the last
    /// `integrate` with no readback.
    /// The crossings the frame sees add its evidence to `frame.hits` (the twin's
    /// `CrossingFrame`). The pass is built for the mapper's `specialisation`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record_surface(&self, encoder: &mut wgpu::CommandEncoder, pass_params: &wgpu::Buffer, lists: &wgpu::Buffer, surface: &wgpu::Buffer, frame: SurfaceFrame<'_>, specialisation: Specialisation, timestamps: Option<wgpu::ComputePassTimestampWrites>) {
        let ctx = &self.ctx;
        let pipeline = ctx.specialised_pipeline(PassId::TsdfSurface, specialisation);
        let buffer = wgpu::Buffer::as_entire_binding;
        let bindings = shaders::tsdf_surface::main::Bindings {
            params: buffer(pass_params),
            tp: buffer(&self.params),
            table: buffer(&self.table),
            coords: buffer(&self.coords),
            state: buffer(&self.state),
            active_list: buffer(&self.active),
            tsdf_layer: self.layers.tsdf.binding(),
            weight_layer: self.layers.weight.binding(),
            surface: buffer(surface),
            lists: buffer(lists),
            depth_image: frame.depth.binding(),
            label_image: frame.labels.binding(),
            values: buffer(frame.values),
            hits: buffer(frame.hits),
        };
        let group = pipeline.bind_resources(&ctx.device, bindings.in_order().into());
        encoder.clear_buffer(surface, 0, None);
        pipeline.dispatch_indirect(encoder, &group, &self.indirect, 0, timestamps);
    }

    /// Rehash into at least `min_capacity` entries with the twin's `grow_table`.
    fn grow_table(&mut self, min_capacity: u32) -> Result<()> {
        let mut index = self.shape.clone();
        index.table = read(&self.ctx, "tsdf hash table", &self.table, 2 * self.shape.capacity() as usize)?;
        index.count = self.count;
        index.grow_table(min_capacity)?;
        let capacity = index.capacity() as usize;
        self.table = storage_init(&self.ctx, "tsdf hash table", bytemuck::cast_slice(&index.table));
        self.stamps = storage(&self.ctx, "tsdf stamps", capacity)?;
        self.active = storage(&self.ctx, "tsdf active list", capacity)?;
        self.shape.table = vec![EMPTY_KEY; 2 * capacity];
        self.groups = None;
        Ok(())
    }

    /// Reallocate layers and coords for at least `min_bricks` (doubling, at most
    /// [`MAX_BRICKS`]), copy them on the device and rebuild coords from the table.
    fn grow_pool(&mut self, min_bricks: u32, params: &TsdfParams) -> Result<()> {
        if min_bricks > MAX_BRICKS {
            return Err(Error::BrickCapacity { needed: min_bricks, limit: MAX_BRICKS, voxel: self.config.voxel });
        }
        let mut pool = self.shape.pool_capacity.max(1);
        while pool < min_bricks {
            pool = pool.saturating_mul(2);
        }
        let pool = pool.min(MAX_BRICKS);
        let ctx = self.ctx.clone();
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("tsdf pool growth") });
        let mut grow = |buffer: &mut wgpu::Buffer, label: &'static str, words: usize| -> Result<()> {
            let bigger = storage(&ctx, label, words)?;
            encoder.copy_buffer_to_buffer(buffer, 0, &bigger, 0, buffer.size().min(bigger.size()));
            *buffer = bigger;
            Ok(())
        };
        grow(&mut self.coords, "tsdf brick coords", pool as usize * 4)?;
        self.shape.pool_capacity = pool;
        let params = TsdfParams { table: [self.shape.capacity(), pool, params.table[2], params.table[3]], ..*params };
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
        self.layers = self.layers.grown(&ctx, &mut encoder, pool)?;
        let rebuild = ctx.pipeline(PassId::TsdfRebuildCoords);
        let group = rebuild.bind(&ctx.device, &shaders::tsdf_allocate::rebuild_coords::Bindings { tp: &self.params, table: &self.table, coords: &self.coords }.in_order());
        rebuild.dispatch(&mut encoder, &group, self.shape.capacity() as usize, None);
        ctx.queue.submit([encoder.finish()]);
        self.groups = None;
        Ok(())
    }

    /// The index as the host holds it (table, coords, counter), for parity and export.
    pub fn read_index(&self) -> Result<BrickIndex> {
        let mut index = self.shape.clone();
        index.table = read(&self.ctx, "tsdf hash table", &self.table, 2 * self.shape.capacity() as usize)?;
        index.stamps = vec![0; self.shape.capacity() as usize];
        index.coords = read(&self.ctx, "tsdf brick coords", &self.coords, self.shape.pool_capacity as usize)?;
        index.count = self.count;
        Ok(index)
    }

    /// Brick coordinates to slots.
    pub fn brick_map(&self) -> Result<BTreeMap<[i32; 3], u32>> {
        let table: Vec<u32> = read(&self.ctx, "tsdf hash table", &self.table, 2 * self.shape.capacity() as usize)?;
        Ok(table.chunks_exact(2).filter(|p| p[0] != EMPTY_KEY).map(|p| (unpack_key(p[0], self.shape.origin), p[1])).collect())
    }

    /// The layers of the allocated bricks, slot-major as on the device (and as
    /// `TsdfVolume::layers`, over this volume's slots).
    pub fn read_layers(&self) -> Result<TsdfLayers> {
        self.layers.read(&self.ctx, self.bricks() as usize * BRICK_VOXELS)
    }

    /// Every buffer the next frame reads into `s`, under `gpu.tsdf.` (the layers of the
    /// allocated bricks only: the rest of the pool is zero).
    pub fn snapshot(&self, s: &mut Snapshot) -> Result<()> {
        let (ctx, entries, pool) = (&self.ctx, self.shape.capacity() as usize, self.shape.pool_capacity as usize);
        let voxels = self.bricks() as usize * BRICK_VOXELS;
        let words = |what, buffer, len| read::<u32>(ctx, what, buffer, len).map(Array::U32);
        s.put("gpu.tsdf.table", words("tsdf hash table", &self.table, 2 * entries)?);
        s.put("gpu.tsdf.stamps", words("tsdf stamps", &self.stamps, entries)?);
        s.put("gpu.tsdf.active", words("tsdf active list", &self.active, entries)?);
        s.put("gpu.tsdf.coords", words("tsdf brick coords", &self.coords, 4 * pool)?);
        s.put("gpu.tsdf.state", words("tsdf state", &self.state, state::WORDS)?);
        s.put("gpu.tsdf.indirect", words("tsdf integrate indirect", &self.indirect, 4)?);
        let layers = self.layers.read(ctx, voxels)?;
        s.put("gpu.tsdf.layers.tsdf", Array::F32(layers.tsdf));
        s.put("gpu.tsdf.layers.weight", Array::F32(layers.weight));
        s.put("gpu.tsdf.layers.color", Array::U32(layers.color));
        s.set("gpu.tsdf.count", self.count);
        s.set("gpu.tsdf.pool_capacity", self.shape.pool_capacity);
        s.set("gpu.tsdf.passes", self.passes);
        Ok(())
    }

    /// A volume of `config` holding a [`Self::snapshot`], or the reason it cannot.
    pub fn from_snapshot(ctx: &Context, config: TsdfConfig, s: &mut Snapshot) -> Result<GpuTsdf> {
        let (count, pool): (u32, u32) = (s.get("gpu.tsdf.count")?, s.get("gpu.tsdf.pool_capacity")?);
        let table = s.take_u32("gpu.tsdf.table", None)?;
        let entries = table.len() / 2;
        if !entries.is_power_of_two() || table.len() % 2 != 0 || count > pool || pool > MAX_BRICKS {
            return Err(memocc_core::Error::Checkpoint { origin: s.origin.clone(), problem: format!("TSDF table of {} words, {count} of {pool} slots: not a brick index", table.len()) }.into());
        }
        let voxels = count as usize * BRICK_VOXELS;
        let mut volume = GpuTsdf::new(ctx, config)?;
        let init = |label, words: &[u32]| storage_init(ctx, label, bytemuck::cast_slice(words));
        volume.table = init("tsdf hash table", &table);
        volume.stamps = init("tsdf stamps", &s.take_u32("gpu.tsdf.stamps", Some(entries))?);
        volume.active = init("tsdf active list", &s.take_u32("gpu.tsdf.active", Some(entries))?);
        let grown = |label, data: &[u8], words: usize| -> Result<wgpu::Buffer> {
            let buffer = storage(ctx, label, words)?;
            ctx.queue.write_buffer(&buffer, 0, data);
            Ok(buffer)
        };
        volume.coords = grown("tsdf brick coords", bytemuck::cast_slice(&s.take_u32("gpu.tsdf.coords", Some(4 * pool as usize))?), 4 * pool as usize)?;
        let layers = TsdfLayers {
            tsdf: s.take_f32("gpu.tsdf.layers.tsdf", Some(voxels))?,
            weight: s.take_f32("gpu.tsdf.layers.weight", Some(voxels))?,
            color: s.take_u32("gpu.tsdf.layers.color", Some(voxels))?,
        };
        volume.layers = Layers::upload(ctx, pool, &layers)?;
        ctx.queue.write_buffer(&volume.state, 0, bytemuck::cast_slice(&s.take_u32("gpu.tsdf.state", Some(state::WORDS))?));
        ctx.queue.write_buffer(&volume.indirect, 0, bytemuck::cast_slice(&s.take_u32("gpu.tsdf.indirect", Some(4))?));
        volume.shape.table = vec![EMPTY_KEY; 2 * entries];
        volume.shape.pool_capacity = pool;
        volume.count = count;
        volume.passes = s.get("gpu.tsdf.passes")?;
        Ok(volume)
    }

    /// Marching cubes over every allocated brick (tsdf_mesh.rs).
    pub fn mesh(&self) -> Result<Mesh> {
        crate::tsdf_mesh::mesh(self)
    }

    /// The same mesh left on the device for drawing (`render::MeshSource`); None when
    /// it is empty. Reads back only its two counts.
    pub fn device_mesh(&self) -> Result<Option<DeviceMesh>> {
        crate::tsdf_mesh::extract(self)
    }

    pub(crate) fn mesh_params(&self) -> TsdfParams {
        TsdfParams::for_mesh(&self.config, &self.shape)
    }
}
