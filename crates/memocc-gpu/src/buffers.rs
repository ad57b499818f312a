//! GPU-resident grids and the one readback path.

use wgpu::util::DeviceExt;

use crate::{Context, Error, Result};

pub(crate) const STORAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_SRC).union(wgpu::BufferUsages::COPY_DST);

/// A zeroed storage buffer of `len` 4-byte elements, refused when the device cannot
/// bind it (lavapipe: 128 MiB per binding).
pub(crate) fn storage(ctx: &Context, label: &'static str, len: usize) -> Result<wgpu::Buffer> {
    let size = (len.max(1) * 4) as u64;
    let limits = ctx.device.limits();
    let limit = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
    if size > limit {
        return Err(Error::TooLarge { what: label, needed: size, limit });
    }
    Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage: STORAGE, mapped_at_creation: false }))
}

pub(crate) fn storage_init(ctx: &Context, label: &'static str, data: &[u8]) -> wgpu::Buffer {
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: data, usage: STORAGE })
}

/// Copy a buffer back to the host (waits for the GPU, with the context's timeout).
pub(crate) fn read<T: bytemuck::Pod>(ctx: &Context, what: &'static str, buffer: &wgpu::Buffer, len: usize) -> Result<Vec<T>> {
    let size = (len * std::mem::size_of::<T>()) as u64;
    if size == 0 {
        return Ok(Vec::new());
    }
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("memocc readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("memocc readback") });
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    ctx.queue.submit([encoder.finish()]);
    let (sender, receiver) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = sender.send(r);
    });
    ctx.wait()?;
    receiver
        .recv()
        .map_err(|e| Error::Readback { what, detail: e.to_string() })?
        .map_err(|e| Error::Readback { what, detail: e.to_string() })?;
    let view = staging.slice(..).get_mapped_range().map_err(|e| Error::Readback { what, detail: e.to_string() })?;
    let out = bytemuck::cast_slice(&view).to_vec();
    drop(view);
    staging.unmap();
    Ok(out)
}
