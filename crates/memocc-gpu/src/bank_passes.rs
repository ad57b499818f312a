//! The long-term memory bank on the GPU: the pool pass (a frame's key, the token
//! `F_E(h)`) and the upsample pass (`F_D`, blended into the warm start), with the
//! buffers a mapper keeps for them. What the results mean and the retrieval itself
//! live in `memocc_core::bank` (host side: a 256 x 32C projection per frame and one
//! scan per scene are no work for a GPU); this file only moves the grids.
//!
//! Per frame the key pool writes its C x 32 floats into row t of a scene-long buffer on
//! the device, so frames after the first need no readback; the rows come back once,
//! at the end of the scene. Only the first frame waits for its key, because retrieval
//! has to happen before that frame's gates run.

use memocc_core::bank::{BankSession, SceneMemory};
use memocc_core::cpu::pool::ResampleParams;

use crate::buffers::{self, storage};
use crate::pipelines::{shader_source, Access, Pass};
use crate::{Context, Result};

/// Frames the key-row buffer holds before it first grows (it doubles).
const FIRST_FRAME_ROWS: usize = 64;

pub(crate) struct BankPipelines {
    pool: Pass,
    upsample: Pass,
}

impl BankPipelines {
    pub fn new(device: &wgpu::Device) -> BankPipelines {
        use Access::{Read as R, ReadWrite as W, Uniform as U};
        let module = |label: &'static str, source: &'static str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(source.into()) })
        };
        let pool = module("pool", shader_source!("pool"));
        let upsample = module("upsample", shader_source!("upsample"));
        BankPipelines {
            // resample params, src, dst
            pool: Pass::new(device, &pool, "pool", "main", &[U, R, W]),
            // resample params, token, blend source (observation), dst
            upsample: Pass::new(device, &upsample, "upsample", "main", &[U, R, R, W]),
        }
    }
}

fn uniform(ctx: &Context, label: &'static str, p: &ResampleParams) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::bytes_of(p),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    })
}

/// A zeroed `Params` for binding 0 of a standalone bank pass (the bank passes read
/// their own uniform; binding 0 is there because every pass layout starts with it).
fn dummy_params(ctx: &Context) -> wgpu::Buffer {
    let zero = memocc_core::params::PassParams::default();
    use wgpu::util::DeviceExt;
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("params (unused by the bank passes)"),
        contents: bytemuck::bytes_of(&zero),
        usage: wgpu::BufferUsages::UNIFORM,
    })
}

/// The pool pass on its own: `memocc_core::cpu::pool::pool` on the GPU (for parity
/// tests and for callers with grids on the host). Returns `planes[2] + C x M` floats.
pub fn pool(ctx: &Context, p: &ResampleParams, src: &[f32]) -> Result<Vec<f32>> {
    let pipes = BankPipelines::new(&ctx.device);
    let len = p.planes[2] as usize + p.pooled_len();
    let (params, rp) = (dummy_params(ctx), uniform(ctx, "pool params", p));
    let src = buffers::storage_init(ctx, "pool input", bytemuck::cast_slice(src));
    let dst = storage(ctx, "pool output", len)?;
    let group = pipes.pool.bind(&ctx.device, &params, &[&rp, &src, &dst]);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("pool") });
    pipes.pool.dispatch(&mut encoder, &group, p.pooled_len());
    ctx.queue.submit([encoder.finish()]);
    buffers::read(ctx, "pool output", &dst, len)
}

/// The upsample pass on its own: `memocc_core::cpu::upsample::upsample` on the GPU.
pub fn upsample(ctx: &Context, p: &ResampleParams, token: &[f32], blend: Option<&[f32]>) -> Result<Vec<f32>> {
    let pipes = BankPipelines::new(&ctx.device);
    let len = p.channels() * p.voxels();
    let (params, rp) = (dummy_params(ctx), uniform(ctx, "upsample params", p));
    let token = buffers::storage_init(ctx, "token", bytemuck::cast_slice(token));
    let blend = buffers::storage_init(ctx, "blend source", bytemuck::cast_slice(blend.unwrap_or(&[0.0])));
    let dst = storage(ctx, "upsample output", len)?;
    let group = pipes.upsample.bind(&ctx.device, &params, &[&rp, &token, &blend, &dst]);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("upsample") });
    pipes.upsample.dispatch(&mut encoder, &group, len);
    ctx.queue.submit([encoder.finish()]);
    buffers::read(ctx, "upsample output", &dst, len)
}

/// A mapper's bank state on the device for one scene.
pub(crate) struct GpuBank {
    pub session: BankSession,
    pipes: BankPipelines,
    key_params: wgpu::Buffer,
    token_pool_group: wgpu::BindGroup,
    upsample_group: wgpu::BindGroup,
    key_group: wgpu::BindGroup,
    /// Row t: the pooled observation of the scene's frame t (C x key cells).
    pub rows: wgpu::Buffer,
    row_capacity: usize,
    /// Rows written so far (= fused frames).
    pub frames: usize,
    token_in: wgpu::Buffer,
    pub token_out: wgpu::Buffer,
}

impl GpuBank {
    /// `params`, `obs` and `memory` are the mapper's buffers the passes read and write.
    pub fn new(ctx: &Context, session: BankSession, params: &wgpu::Buffer, obs: &wgpu::Buffer, memory: &wgpu::Buffer) -> Result<GpuBank> {
        let pipes = BankPipelines::new(&ctx.device);
        let layout = session.layout().clone();
        let tau = session.options().tau_ret;
        let key_params = uniform(ctx, "bank key pool params", &layout.key_pool_params(0));
        let token_params = uniform(ctx, "bank token pool params", &layout.token_pool_params());
        let upsample_params = uniform(ctx, "bank upsample params", &layout.upsample_params(Some(tau)));
        let rows = storage(ctx, "bank key rows", FIRST_FRAME_ROWS * layout.pooled_len())?;
        let token_in = storage(ctx, "bank token (retrieved)", layout.token_len())?;
        let token_out = storage(ctx, "bank token (F_E of the memory)", layout.token_len())?;
        let d = &ctx.device;
        let key_group = pipes.pool.bind(d, params, &[&key_params, obs, &rows]);
        let token_pool_group = pipes.pool.bind(d, params, &[&token_params, memory, &token_out]);
        let upsample_group = pipes.upsample.bind(d, params, &[&upsample_params, &token_in, obs, memory]);
        Ok(GpuBank { session, pipes, key_params, token_pool_group, upsample_group, key_group, rows, row_capacity: FIRST_FRAME_ROWS, frames: 0, token_in, token_out })
    }

    pub fn pooled_len(&self) -> usize {
        self.session.layout().pooled_len()
    }

    /// Pool this frame's observation into the next row, growing the rows (a copy on the
    /// device) when the scene outlasts them.
    pub fn record_key_pool(&mut self, ctx: &Context, params: &wgpu::Buffer, obs: &wgpu::Buffer, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        let len = self.pooled_len();
        if self.frames == self.row_capacity {
            let grown = storage(ctx, "bank key rows", 2 * self.row_capacity * len)?;
            encoder.copy_buffer_to_buffer(&self.rows, 0, &grown, 0, (self.row_capacity * len * 4) as u64);
            self.rows = grown;
            self.row_capacity *= 2;
            self.key_group = self.pipes.pool.bind(&ctx.device, params, &[&self.key_params, obs, &self.rows]);
        }
        let p = self.session.layout().key_pool_params(self.frames);
        ctx.queue.write_buffer(&self.key_params, 0, bytemuck::bytes_of(&p));
        self.pipes.pool.dispatch(encoder, &self.key_group, len);
        self.frames += 1;
        Ok(())
    }

    /// Upload the retrieved token and overwrite the memory with
    /// `(1 - tau_ret) x_0 + tau_ret F_D(m)`.
    pub fn record_warm_start(&self, ctx: &Context, token: &[f32], encoder: &mut wgpu::CommandEncoder) {
        ctx.queue.write_buffer(&self.token_in, 0, bytemuck::cast_slice(token));
        let layout = self.session.layout();
        self.pipes.upsample.dispatch(encoder, &self.upsample_group, layout.channels as usize * layout.grid.voxel_count());
    }

    /// `F_E(h)` into `token_out`.
    pub fn record_token_pool(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pipes.pool.dispatch(encoder, &self.token_pool_group, self.session.layout().token_len());
    }

    /// End of the scene: read the token and the key rows of frames 1.. (the first
    /// frame's went to the session when it retrieved), hand them to the session.
    pub fn finish(mut self, ctx: &Context) -> Result<Option<SceneMemory>> {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("bank write-back") });
        self.record_token_pool(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let token = buffers::read(ctx, "bank token", &self.token_out, self.session.layout().token_len())?;
        let len = self.pooled_len();
        if self.frames > 1 {
            let rows: Vec<f32> = buffers::read(ctx, "bank key rows", &self.rows, self.frames * len)?;
            for row in rows.chunks_exact(len).skip(1) {
                self.session.frame(row)?;
            }
        }
        Ok(self.session.finish(token))
    }
}
