//! The geometry layer on the GPU: [`GpuTsdf`] does what `memocc_core::tsdf::TsdfVolume`
//! does with the CPU twins, pass for pass (allocate, grow and retry, integrate, marching
//! cubes in tsdf_mesh.rs), with the index and layers resident on the device.
//!
//! Buffers (the words of `memocc_core::bricks`):
//! - `table` (2 u32 per entry: key, slot), `stamps` (u32 per entry), `active` (u32 per
//!   entry: a frame lists each entry at most once, so it can never overflow), `coords`
//!   (vec4<i32> per slot), `tsdf`/`weight` (f32 per voxel, slot-major), colour (vec4<f32>
//!   per voxel) in pages of [`PAGE_BRICKS`] bricks: a page is exactly 128 MiB, lavapipe's
//!   storage-binding limit, and four pages are bound at once, so the pool holds at most
//!   [`MAX_BRICKS`] (65,536 bricks, 33.5 M voxels; the tsdf and weight layers then fill
//!   one 128 MiB binding each). A scene that needs more is refused with an error naming
//!   that capacity, never truncated.
//! - `state` ([`state`] words): slot counter (kept across frames), flags, active count,
//!   the first brick refused for the key range. `indirect`: the integration's workgroup
//!   counts, written on the device by `tsdf_allocate.finish`.
//!
//! Per frame, one submission: copies of the frame's depth (raw; the shaders test
//! validity) and packed colour from a persistent staging buffer, allocation (per pixel), finish (zero workgroups when any
//! flag is up, so a frame that must be rerun or refused leaves the TSDF untouched),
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
use memocc_core::{Frame, Pose};

use crate::buffers::{storage, storage_init, uniform, STORAGE};
use crate::passes::{shaders, PassId};
use crate::readback::read;
use crate::timer::PassTimer;
use crate::{Context, Error, Result};

/// Bricks per colour page (a vec4<f32> layer of these is 128 MiB).
pub const PAGE_BRICKS: u32 = 16384;
/// Colour pages bound at once (`color0..color3` in the shaders).
pub const COLOR_PAGES: u32 = 4;
/// The most bricks a [`GpuTsdf`] holds.
pub const MAX_BRICKS: u32 = PAGE_BRICKS * COLOR_PAGES;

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

pub(crate) struct Layers {
    pub tsdf: wgpu::Buffer,
    pub weight: wgpu::Buffer,
    /// Always COLOR_PAGES buffers; pages past the pool are 16-byte placeholders.
    pub color: Vec<wgpu::Buffer>,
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
    depth: wgpu::Buffer,
    rgb: wgpu::Buffer,
    pub(crate) table: wgpu::Buffer,
    stamps: wgpu::Buffer,
    active: wgpu::Buffer,
    pub(crate) coords: wgpu::Buffer,
    pub(crate) state: wgpu::Buffer,
    indirect: wgpu::Buffer,
    /// Mappable copy of `state`, filled by the frame's own submission (no second one).
    state_staging: wgpu::Buffer,
    pub(crate) layers: Layers,
    groups: Option<[wgpu::BindGroup; 3]>,
    timer: Option<PassTimer>,
    /// Zero depth for a frame without one (validation refuses those today), and the
    /// frame's packed colour, reused every frame (no per-frame allocation).
    depth_host: Vec<f32>,
    rgb_host: Vec<u32>,
    /// The frame's depth then packed colour, written by the host into this persistently
    /// reused staging buffer and copied to `depth` and `rgb` by the frame's submission;
    /// remapped right after it (the map completes in the frame's own wait). write_buffer
    /// instead took ~0.7 ms/frame on lavapipe, mostly fresh staging memory each frame.
    upload: Option<wgpu::Buffer>,
    upload_mapped: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// Bytes of depth and colour in `upload` for the current frame.
    upload_bytes: (u64, u64),
}

fn indirect_buffer(ctx: &Context) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("tsdf integrate indirect"),
        size: 16,
        usage: STORAGE | wgpu::BufferUsages::INDIRECT,
        mapped_at_creation: false,
    })
}

/// Map the state's staging copy once `submission` is done and take its words.
fn read_state(ctx: &Context, staging: &wgpu::Buffer, submission: wgpu::SubmissionIndex) -> Result<Vec<u32>> {
    let (sender, mapped) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = sender.send(r);
    });
    ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(submission), timeout: Some(crate::POLL_TIMEOUT) })?;
    let failed = |detail: String| Error::Readback { what: "tsdf state", detail };
    mapped.recv_timeout(crate::POLL_TIMEOUT).map_err(|e| failed(e.to_string()))?.map_err(|e| failed(e.to_string()))?;
    let words = bytemuck::pod_collect_to_vec(&staging.slice(..).get_mapped_range().map_err(|e| failed(e.to_string()))?);
    staging.unmap();
    Ok(words)
}

fn page_bricks(pool: u32, page: u32) -> u32 {
    pool.saturating_sub(page * PAGE_BRICKS).min(PAGE_BRICKS)
}

impl GpuTsdf {
    pub fn new(ctx: &Context, config: TsdfConfig) -> Result<GpuTsdf> {
        config.validate()?;
        let mut shape = BrickIndex::new(config.origin_brick, config.table_capacity, config.pool_capacity.min(MAX_BRICKS))?;
        shape.coords = Vec::new();
        shape.stamps = Vec::new();
        let capacity = shape.capacity() as usize;
        let pool = shape.pool_capacity;
        let table = storage_init(ctx, "tsdf hash table", bytemuck::cast_slice(&shape.table));
        shape.table = vec![EMPTY_KEY; 2 * capacity];
        let layers = Layers {
            tsdf: storage(ctx, "tsdf layer", pool as usize * BRICK_VOXELS)?,
            weight: storage(ctx, "tsdf weight layer", pool as usize * BRICK_VOXELS)?,
            color: (0..COLOR_PAGES).map(|p| storage(ctx, "tsdf colour page", (page_bricks(pool, p) as usize * BRICK_VOXELS * 4).max(4))).collect::<Result<_>>()?,
        };
        let volume = GpuTsdf {
            ctx: ctx.clone(),
            params: uniform(ctx, "tsdf params", &TsdfParams::default()),
            depth: storage(ctx, "tsdf depth", 1)?,
            rgb: storage(ctx, "tsdf colour image", 1)?,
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
            timer: None,
            depth_host: Vec::new(),
            rgb_host: Vec::new(),
            upload: None,
            upload_mapped: Default::default(),
            upload_bytes: (0, 0),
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
        self.integrate_inner(frame, scene_from_world, false).map(|(s, _)| s)
    }

    /// [`Self::integrate`] with the GPU time of allocation and integration (timestamps;
    /// zero where the adapter has none). Waits for the timestamps, so it is slower.
    pub fn integrate_profiled(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<(FrameStats, TsdfTiming)> {
        if self.timer.is_none() {
            self.timer = PassTimer::new(&self.ctx, 32);
        }
        self.integrate_inner(frame, scene_from_world, true)
    }

    fn upload_frame(&mut self, frame: &Frame) -> Result<()> {
        frame.validate(memocc_core::LiftMode::Depth)?;
        // Depth as it is: the shaders test its validity (`0 < d <= depth_max`, which NaN
        // fails) themselves. Colour packed to one u32 per pixel (one storage read per
        // voxel in the shader) into a reused vector.
        let depth: &[f32] = match &frame.depth {
            Some(d) => d,
            None => {
                self.depth_host.clear();
                self.depth_host.resize(frame.pixel_count(), 0.0);
                &self.depth_host
            }
        };
        let rgb: &[u8] = match &frame.color {
            Some(c) => {
                if c.rgb.len() != c.width as usize * c.height as usize * 3 {
                    return Err(memocc_core::Error::InvalidFrame(format!("colour has {} bytes for {}x{} RGB", c.rgb.len(), c.width, c.height)).into());
                }
                &c.rgb
            }
            None => &[],
        };
        let pixels = (rgb.len() / 3).max(1);
        if self.depth.size() < (depth.len() * 4) as u64 {
            self.depth = storage(&self.ctx, "tsdf depth", depth.len())?;
            self.groups = None;
        }
        if self.rgb.size() < (pixels * 4) as u64 {
            self.rgb = storage(&self.ctx, "tsdf colour image", pixels)?;
            self.groups = None;
        }
        let (dbytes, cbytes) = ((depth.len() * 4) as u64, if rgb.is_empty() { 0 } else { (pixels * 4) as u64 });
        let need = (dbytes + cbytes).max(4);
        use std::sync::atomic::Ordering;
        if self.upload.as_ref().is_none_or(|u| u.size() < need) {
            self.upload = Some(self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("tsdf frame upload"),
                size: need,
                usage: wgpu::BufferUsages::MAP_WRITE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: true,
            }));
            self.upload_mapped.store(true, Ordering::Release);
        }
        if cbytes > 0 {
            // Packed on the host (the mapping is write-only), then one copy into it.
            self.rgb_host.resize(pixels, 0);
            memocc_core::cpu::tsdf_integrate::pack_rgb_into(rgb, bytemuck::cast_slice_mut(&mut self.rgb_host));
        }
        let upload = self.upload.as_ref().expect("made above");
        if !self.upload_mapped.load(Ordering::Acquire) {
            self.ctx.device.poll(wgpu::PollType::Wait { submission_index: None, timeout: Some(crate::POLL_TIMEOUT) })?;
            if !self.upload_mapped.load(Ordering::Acquire) {
                return Err(Error::Readback { what: "tsdf frame upload", detail: "staging buffer did not map".into() });
            }
        }
        {
            let mut view = upload.slice(..need).get_mapped_range_mut().map_err(|e| Error::Readback { what: "tsdf frame upload", detail: e.to_string() })?;
            view.slice(..dbytes as usize).copy_from_slice(bytemuck::cast_slice(depth));
            if cbytes > 0 {
                view.slice(dbytes as usize..(dbytes + cbytes) as usize).copy_from_slice(bytemuck::cast_slice(&self.rgb_host));
            }
        }
        upload.unmap();
        self.upload_mapped.store(false, Ordering::Release);
        self.upload_bytes = (dbytes, cbytes);
        Ok(())
    }

    /// After the frame's submission: map the upload buffer again for the next frame.
    fn remap_upload(&self) {
        if let Some(u) = &self.upload {
            let flag = self.upload_mapped.clone();
            u.slice(..).map_async(wgpu::MapMode::Write, move |r| {
                if r.is_ok() {
                    flag.store(true, std::sync::atomic::Ordering::Release);
                }
            });
        }
    }

    fn bind_frame(&mut self) {
        if self.groups.is_some() {
            return;
        }
        let ctx = &self.ctx;
        let (tp, depth, table, stamps, coords, state, active) = (&self.params, &self.depth, &self.table, &self.stamps, &self.coords, &self.state, &self.active);
        let allocate = ctx.pipeline(PassId::TsdfAllocate).bind(&ctx.device, &shaders::tsdf_allocate::main::Bindings { tp, depth, table, stamps, coords, state, active_list: active }.in_order());
        let finish = ctx.pipeline(PassId::TsdfAllocateFinish).bind(&ctx.device, &shaders::tsdf_allocate::finish::Bindings { state, indirect: &self.indirect }.in_order());
        let c = &self.layers.color;
        let integrate = ctx.pipeline(PassId::TsdfIntegrate).bind(
            &ctx.device,
            &shaders::tsdf_integrate::main::Bindings {
                tp,
                depth,
                rgb: &self.rgb,
                table,
                coords,
                state,
                active_list: active,
                tsdf: &self.layers.tsdf,
                weight: &self.layers.weight,
                color0: &c[0],
                color1: &c[1],
                color2: &c[2],
                color3: &c[3],
            }
            .in_order(),
        );
        self.groups = Some([allocate, finish, integrate]);
    }

    fn params(&self, frame: &Frame, scene_from_world: &Pose) -> TsdfParams {
        TsdfParams::new(&self.config, &self.shape, frame, scene_from_world, self.passes)
    }

    fn integrate_inner(&mut self, frame: &Frame, scene_from_world: &Pose, profiled: bool) -> Result<(FrameStats, TsdfTiming)> {
        self.upload_frame(frame)?;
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
            let q = &self.ctx.queue;
            q.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
            q.write_buffer(&self.state, 4, bytemuck::cast_slice(&[0u32; state::WORDS - 1]));
            self.bind_frame();
            let [allocate, finish, integrate] = self.groups.as_ref().expect("bound above");
            let mut encoder = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("tsdf frame") });
            let mut timer = if profiled { self.timer.take() } else { None };
            if let Some(t) = timer.as_mut() {
                t.labels.clear();
            }
            let ctx = &self.ctx;
            if first {
                let (dbytes, cbytes) = self.upload_bytes;
                let upload = self.upload.as_ref().expect("uploaded");
                encoder.copy_buffer_to_buffer(upload, 0, &self.depth, 0, dbytes);
                if cbytes > 0 {
                    encoder.copy_buffer_to_buffer(upload, dbytes, &self.rgb, 0, cbytes);
                }
            }
            ctx.pipeline(PassId::TsdfAllocate).dispatch(&mut encoder, allocate, allocate_threads, timer.as_mut().map(|t| t.next("tsdf_allocate")));
            ctx.pipeline(PassId::TsdfAllocateFinish).dispatch(&mut encoder, finish, 1, None);
            ctx.pipeline(PassId::TsdfIntegrate).dispatch_indirect(&mut encoder, integrate, &self.indirect, 0, timer.as_mut().map(|t| t.next("tsdf_integrate")));
            if let Some(t) = timer.as_ref() {
                t.resolve(&mut encoder);
            }
            encoder.copy_buffer_to_buffer(&self.state, 0, &self.state_staging, 0, (state::WORDS * 4) as u64);
            let submission = ctx.queue.submit([encoder.finish()]);
            if first {
                self.remap_upload();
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
        let old = self.shape.pool_capacity;
        let mut pool = old.max(1);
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
        let voxels = pool as usize * BRICK_VOXELS;
        grow(&mut self.layers.tsdf, "tsdf layer", voxels)?;
        grow(&mut self.layers.weight, "tsdf weight layer", voxels)?;
        for p in 0..COLOR_PAGES {
            if page_bricks(pool, p) != page_bricks(old, p) {
                grow(&mut self.layers.color[p as usize], "tsdf colour page", page_bricks(pool, p) as usize * BRICK_VOXELS * 4)?;
            }
        }
        grow(&mut self.coords, "tsdf brick coords", pool as usize * 4)?;
        self.shape.pool_capacity = pool;
        let params = TsdfParams { table: [self.shape.capacity(), pool, params.table[2], params.table[3]], ..*params };
        ctx.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&params));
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
        let voxels = self.bricks() as usize * BRICK_VOXELS;
        let mut color = Vec::with_capacity(voxels);
        for p in 0..COLOR_PAGES {
            let n = page_bricks(self.bricks(), p) as usize * BRICK_VOXELS;
            if n > 0 {
                color.extend(read::<[f32; 4]>(&self.ctx, "tsdf colour page", &self.layers.color[p as usize], n)?);
            }
        }
        Ok(TsdfLayers { tsdf: read(&self.ctx, "tsdf layer", &self.layers.tsdf, voxels)?, weight: read(&self.ctx, "tsdf weight layer", &self.layers.weight, voxels)?, color })
    }

    /// Marching cubes over every allocated brick (tsdf_mesh.rs).
    pub fn mesh(&self) -> Result<Mesh> {
        crate::tsdf_mesh::mesh(self)
    }

    pub(crate) fn mesh_params(&self) -> TsdfParams {
        TsdfParams::for_mesh(&self.config, &self.shape)
    }
}
