//! Readback through a pool of staging buffers, mapped asynchronously (as re_renderer's
//! readback belt): a copy is recorded and submitted, `map_async` is asked at once, and
//! the bytes are taken when the map has happened, so a per-frame readback does not stall
//! the frames queued behind it. Staging buffers go back to the context's pool and are
//! reused by later readbacks of the same or smaller size.

use std::sync::{mpsc, Arc, Mutex};

use crate::{Context, Error, Result};

/// Idle staging buffers of one device.
#[derive(Debug, Default)]
pub(crate) struct StagingPool {
    free: Mutex<Vec<wgpu::Buffer>>,
}

/// Buffers a pool keeps idle; beyond this they are dropped.
const POOL_LIMIT: usize = 8;

impl StagingPool {
    fn take(&self, device: &wgpu::Device, size: u64) -> wgpu::Buffer {
        let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
        // The smallest idle buffer that fits.
        let best = free.iter().enumerate().filter(|(_, b)| b.size() >= size).min_by_key(|(_, b)| b.size()).map(|(i, _)| i);
        match best {
            Some(i) => free.swap_remove(i),
            None => device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("memocc staging"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        }
    }

    fn give_back(&self, buffer: wgpu::Buffer) {
        let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
        if free.len() < POOL_LIMIT {
            free.push(buffer);
        }
    }
}

/// A readback on its way: poll [`Self::is_ready`] or block in [`Self::wait`].
pub struct PendingRead {
    what: &'static str,
    staging: Option<wgpu::Buffer>,
    size: u64,
    submission: wgpu::SubmissionIndex,
    mapped: mpsc::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>,
    result: Option<std::result::Result<(), wgpu::BufferAsyncError>>,
    pool: Arc<StagingPool>,
}

impl PendingRead {
    /// Copy `size` bytes of `source` from byte 0 back to the host, without waiting.
    pub fn start(ctx: &Context, what: &'static str, source: &wgpu::Buffer, size: u64) -> PendingRead {
        let staging = ctx.staging.take(&ctx.device, size.max(4));
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc readback") });
        if size > 0 {
            encoder.copy_buffer_to_buffer(source, 0, &staging, 0, size);
        }
        let submission = ctx.queue.submit([encoder.finish()]);
        let (sender, mapped) = mpsc::channel();
        staging.slice(..size.max(4)).map_async(wgpu::MapMode::Read, move |r| {
            let _ = sender.send(r);
        });
        PendingRead { what, staging: Some(staging), size, submission, mapped, result: None, pool: ctx.staging.clone() }
    }

    /// Whether the bytes are on the host (polls the device, never blocks).
    pub fn is_ready(&mut self, ctx: &Context) -> Result<bool> {
        if self.result.is_none() {
            ctx.device.poll(wgpu::PollType::Poll)?;
            self.result = self.mapped.try_recv().ok();
        }
        Ok(self.result.is_some())
    }

    /// The bytes, waiting for the GPU (with the context's timeout) if need be.
    pub fn wait(mut self, ctx: &Context) -> Result<Vec<u8>> {
        if self.result.is_none() {
            ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(self.submission.clone()), timeout: Some(crate::POLL_TIMEOUT) })?;
            let received = self.mapped.recv_timeout(crate::POLL_TIMEOUT);
            self.result = Some(received.map_err(|e| Error::Readback { what: self.what, detail: e.to_string() })?);
        }
        let what = self.what;
        self.result.take().expect("set above").map_err(|e| Error::Readback { what, detail: e.to_string() })?;
        let staging = self.staging.take().expect("taken once");
        let bytes = {
            let view = staging.slice(..self.size.max(4)).get_mapped_range().map_err(|e| Error::Readback { what, detail: e.to_string() })?;
            view[..self.size as usize].to_vec()
        };
        staging.unmap();
        self.pool.give_back(staging);
        Ok(bytes)
    }
}

impl Drop for PendingRead {
    fn drop(&mut self) {
        // A read dropped before it was taken: its buffer may still be mapping; let wgpu
        // free it rather than handing a busy buffer to the next read.
        self.staging.take();
    }
}

/// Map all of `staging` (MAP_READ) once `submission` is done and take its bytes: for a
/// caller that filled its own staging buffer in a submission it needs back at once.
pub(crate) fn wait_mapped(ctx: &Context, what: &'static str, staging: &wgpu::Buffer, submission: wgpu::SubmissionIndex) -> Result<Vec<u8>> {
    let (sender, mapped) = mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = sender.send(r);
    });
    ctx.device.poll(wgpu::PollType::Wait { submission_index: Some(submission), timeout: Some(crate::POLL_TIMEOUT) })?;
    let failed = |detail: String| Error::Readback { what, detail };
    mapped.recv_timeout(crate::POLL_TIMEOUT).map_err(|e| failed(e.to_string()))?.map_err(|e| failed(e.to_string()))?;
    let bytes = staging.slice(..).get_mapped_range().map_err(|e| failed(e.to_string()))?.to_vec();
    staging.unmap();
    Ok(bytes)
}

/// Copy `len` elements of `buffer` back to the host and wait for them.
pub(crate) fn read<T: bytemuck::Pod>(ctx: &Context, what: &'static str, buffer: &wgpu::Buffer, len: usize) -> Result<Vec<T>> {
    let size = (len * std::mem::size_of::<T>()) as u64;
    if size == 0 {
        return Ok(Vec::new());
    }
    let bytes = PendingRead::start(ctx, what, buffer, size).wait(ctx);
    ctx.check()?;
    Ok(bytemuck::pod_collect_to_vec(&bytes?))
}
