//! GPU-resident buffers: storage checked against the device's binding limit.

use wgpu::util::DeviceExt;

use crate::{Context, Error, Result};

pub(crate) const STORAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_SRC).union(wgpu::BufferUsages::COPY_DST);

/// A zeroed storage buffer of `len` 4-byte elements, refused when the device cannot
/// bind it (lavapipe: 128 MiB per binding).
pub(crate) fn storage(ctx: &Context, label: &'static str, len: usize) -> Result<wgpu::Buffer> {
    checked_buffer(ctx, label, len, STORAGE)
}

/// [`storage`] that indirect dispatches can also read their workgroup counts from.
pub(crate) fn indirect_storage(ctx: &Context, label: &'static str, len: usize) -> Result<wgpu::Buffer> {
    checked_buffer(ctx, label, len, STORAGE.union(wgpu::BufferUsages::INDIRECT))
}

/// The largest storage buffer this device binds, bytes.
pub(crate) fn largest_binding(ctx: &Context) -> u64 {
    let limits = ctx.device.limits();
    (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size)
}

fn checked_buffer(ctx: &Context, label: &'static str, len: usize, usage: wgpu::BufferUsages) -> Result<wgpu::Buffer> {
    let size = (len.max(1) * 4) as u64;
    let limit = largest_binding(ctx);
    if size > limit {
        return Err(Error::TooLarge { what: label, needed: size, limit });
    }
    Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false }))
}

pub(crate) fn storage_init(ctx: &Context, label: &'static str, data: &[u8]) -> wgpu::Buffer {
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: data, usage: STORAGE })
}

/// A uniform buffer holding `value`, rewritable with `queue.write_buffer`.
pub(crate) fn uniform<T: bytemuck::Pod>(ctx: &Context, label: &'static str, value: &T) -> wgpu::Buffer {
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::bytes_of(value),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    })
}
