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

use std::sync::Arc;

use memocc_core::bank::{BankSession, SceneMemory};
use memocc_core::cpu::pool::ResampleParams;
use memocc_core::snapshot::{Array, Snapshot};

use crate::buffers::{self, storage, uniform};
use crate::passes::{shaders, PassId, Pipeline};
use crate::readback::read;
use crate::{Context, Result};

/// Frames the key-row buffer holds before it first grows (it doubles).
const FIRST_FRAME_ROWS: usize = 64;

fn pool_group(ctx: &Context, pool: &Pipeline, rp: &wgpu::Buffer, src: &wgpu::Buffer, dst: &wgpu::Buffer) -> wgpu::BindGroup {
    pool.bind(&ctx.device, &shaders::pool::main::Bindings { rp, src, dst }.in_order())
}

fn upsample_group(ctx: &Context, upsample: &Pipeline, rp: &wgpu::Buffer, token: &wgpu::Buffer, blend_src: &wgpu::Buffer, dst: &wgpu::Buffer) -> wgpu::BindGroup {
    upsample.bind(&ctx.device, &shaders::upsample::main::Bindings { rp, token, blend_src, dst }.in_order())
}

/// The pool pass on its own: `memocc_core::cpu::pool::pool` on the GPU (for parity
/// tests and for callers with grids on the host). Returns `planes[2] + C x M` floats.
pub fn pool(ctx: &Context, p: &ResampleParams, src: &[f32]) -> Result<Vec<f32>> {
    let pass = ctx.pipeline(PassId::Pool);
    let len = p.planes[2] as usize + p.pooled_len();
    let rp = uniform(ctx, "pool params", p);
    let src = buffers::storage_init(ctx, "pool input", bytemuck::cast_slice(src));
    let dst = storage(ctx, "pool output", len)?;
    let group = pool_group(ctx, &pass, &rp, &src, &dst);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("pool") });
    pass.dispatch(&mut encoder, &group, p.pooled_len(), None);
    ctx.queue.submit([encoder.finish()]);
    read(ctx, "pool output", &dst, len)
}

/// The upsample pass on its own: `memocc_core::cpu::upsample::upsample` on the GPU.
pub fn upsample(ctx: &Context, p: &ResampleParams, token: &[f32], blend: Option<&[f32]>) -> Result<Vec<f32>> {
    let pass = ctx.pipeline(PassId::Upsample);
    let len = p.channels() * p.voxels();
    let rp = uniform(ctx, "upsample params", p);
    let token = buffers::storage_init(ctx, "token", bytemuck::cast_slice(token));
    let blend = buffers::storage_init(ctx, "blend source", bytemuck::cast_slice(blend.unwrap_or(&[0.0])));
    let dst = storage(ctx, "upsample output", len)?;
    let group = upsample_group(ctx, &pass, &rp, &token, &blend, &dst);
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("upsample") });
    pass.dispatch(&mut encoder, &group, len, None);
    ctx.queue.submit([encoder.finish()]);
    read(ctx, "upsample output", &dst, len)
}

/// A mapper's bank state on the device for one scene.
pub(crate) struct GpuBank {
    pub session: BankSession,
    pool: Arc<Pipeline>,
    upsample: Arc<Pipeline>,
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
    /// `obs` and `memory` are the mapper's buffers the passes read and write.
    pub fn new(ctx: &Context, session: BankSession, obs: &wgpu::Buffer, memory: &wgpu::Buffer) -> Result<GpuBank> {
        let (pool, upsample) = (ctx.pipeline(PassId::Pool), ctx.pipeline(PassId::Upsample));
        let layout = session.layout().clone();
        let tau = session.options().tau_ret;
        let key_params = uniform(ctx, "bank key pool params", &layout.key_pool_params(0));
        let token_params = uniform(ctx, "bank token pool params", &layout.token_pool_params());
        let upsample_params = uniform(ctx, "bank upsample params", &layout.upsample_params(Some(tau)));
        let rows = storage(ctx, "bank key rows", FIRST_FRAME_ROWS * layout.pooled_len())?;
        let token_in = storage(ctx, "bank token (retrieved)", layout.token_len())?;
        let token_out = storage(ctx, "bank token (F_E of the memory)", layout.token_len())?;
        let key_group = pool_group(ctx, &pool, &key_params, obs, &rows);
        let token_pool_group = pool_group(ctx, &pool, &token_params, memory, &token_out);
        let upsample_group = upsample_group(ctx, &upsample, &upsample_params, &token_in, obs, memory);
        Ok(GpuBank { session, pool, upsample, key_params, token_pool_group, upsample_group, key_group, rows, row_capacity: FIRST_FRAME_ROWS, frames: 0, token_in, token_out })
    }

    pub fn pooled_len(&self) -> usize {
        self.session.layout().pooled_len()
    }

    /// Pool this frame's observation into the next row, growing the rows (a copy on the
    /// device) when the scene outlasts them.
    pub fn record_key_pool(&mut self, ctx: &Context, obs: &wgpu::Buffer, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        let len = self.pooled_len();
        if self.frames == self.row_capacity {
            let grown = storage(ctx, "bank key rows", 2 * self.row_capacity * len)?;
            encoder.copy_buffer_to_buffer(&self.rows, 0, &grown, 0, (self.row_capacity * len * 4) as u64);
            self.rows = grown;
            self.row_capacity *= 2;
            self.key_group = pool_group(ctx, &self.pool, &self.key_params, obs, &self.rows);
        }
        let p = self.session.layout().key_pool_params(self.frames);
        ctx.queue.write_buffer(&self.key_params, 0, bytemuck::bytes_of(&p));
        self.pool.dispatch(encoder, &self.key_group, len, None);
        self.frames += 1;
        Ok(())
    }

    /// Upload the retrieved token and overwrite the memory with
    /// `(1 - tau_ret) x_0 + tau_ret F_D(m)`.
    pub fn record_warm_start(&self, ctx: &Context, token: &[f32], encoder: &mut wgpu::CommandEncoder) {
        ctx.queue.write_buffer(&self.token_in, 0, bytemuck::cast_slice(token));
        let up = self.session.layout().upsample_params(None);
        self.upsample.dispatch(encoder, &self.upsample_group, up.channels() * up.voxels(), None);
    }

    /// `F_E(h)` into `token_out`.
    pub fn record_token_pool(&self, encoder: &mut wgpu::CommandEncoder) {
        self.pool.dispatch(encoder, &self.token_pool_group, self.session.layout().token_len(), None);
    }

    /// The session and the key rows of the frames so far into `s`.
    pub fn snapshot(&self, ctx: &Context, s: &mut Snapshot) -> Result<()> {
        self.session.snapshot(s);
        s.put("gpu.bank.rows", Array::F32(read(ctx, "bank key rows", &self.rows, self.frames * self.pooled_len())?));
        s.set("gpu.bank.frames", self.frames);
        Ok(())
    }

    /// Put back a [`Self::snapshot`]; refused, with nothing changed, when it does not fit.
    pub fn restore(&mut self, ctx: &Context, obs: &wgpu::Buffer, s: &mut Snapshot) -> Result<()> {
        let frames: usize = s.get("gpu.bank.frames")?;
        let rows = s.take_f32("gpu.bank.rows", Some(frames * self.pooled_len()))?;
        // Room for the rows so far; record_key_pool doubles it when full, as before.
        let capacity = frames.next_power_of_two().max(FIRST_FRAME_ROWS);
        let buffer = storage(ctx, "bank key rows", capacity * self.pooled_len())?;
        self.session.restore(s)?;
        ctx.queue.write_buffer(&buffer, 0, bytemuck::cast_slice(&rows));
        (self.rows, self.row_capacity) = (buffer, capacity);
        self.frames = frames;
        self.key_group = pool_group(ctx, &self.pool, &self.key_params, obs, &self.rows);
        Ok(())
    }

    /// End of the scene: read the token and the key rows of frames 1.. (the first
    /// frame's went to the session when it retrieved), hand them to the session.
    pub fn finish(mut self, ctx: &Context) -> Result<Option<SceneMemory>> {
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("bank write-back") });
        self.record_token_pool(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let token = read(ctx, "bank token", &self.token_out, self.session.layout().token_len())?;
        let len = self.pooled_len();
        if self.frames > 1 {
            let rows: Vec<f32> = read(ctx, "bank key rows", &self.rows, self.frames * len)?;
            for row in rows.chunks_exact(len).skip(1) {
                self.session.frame(row)?;
            }
        }
        Ok(self.session.finish(token))
    }
}
