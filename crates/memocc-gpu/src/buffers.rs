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

/// A buffer of a pass's parameters holding `value`, rewritable with `queue.write_buffer`.
/// Usable as a uniform and as read-only storage (the passes bind `Params` as storage on
/// software adapters: passes.rs, `PARAMS_DECLARATION`).
pub(crate) fn uniform<T: bytemuck::Pod>(ctx: &Context, label: &'static str, value: &T) -> wgpu::Buffer {
    ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::bytes_of(value),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
    })
}

/// A 2-D texture and its view, of one frame's image: shaders read per-pixel inputs as
/// texels (`textureLoad`), which lavapipe fetches with one gather where a storage load
/// is a loop over the lanes (the mapper's depth and labels as textures: 100 kitchen
/// frames at 5 cm took 4 % less CPU time). The passes bind them as read-only storage
/// textures, not sampled ones: a sampled `textureLoad` takes a mip level per lane, whose
/// size, stride and offset lavapipe looks up lane by lane (`memocc bench`, EmbodiedScan
/// grid: tsdf_surface 3.4 -> 1.4 ms, decode 8.6 -> 7.0, whole step 44.6 -> 38.5).
pub(crate) struct FrameImage {
    pub(crate) texture: wgpu::Texture,
    pub(crate) view: wgpu::TextureView,
}

impl FrameImage {
    pub(crate) fn new(ctx: &Context, label: &'static str, format: wgpu::TextureFormat, (width, height): (u32, u32)) -> FrameImage {
        let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: width.max(1), height: height.max(1), depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        FrameImage { texture, view }
    }

    pub(crate) fn size(&self) -> (u32, u32) {
        (self.texture.width(), self.texture.height())
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::TextureView(&self.view)
    }

    /// Copy `pitch`-byte rows at `offset` of `upload` into the whole image.
    pub(crate) fn copy_from(&self, encoder: &mut wgpu::CommandEncoder, upload: &wgpu::Buffer, offset: u64, pitch: u32) {
        let (width, height) = self.size();
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo { buffer: upload, layout: wgpu::TexelCopyBufferLayout { offset, bytes_per_row: Some(pitch), rows_per_image: Some(height) } },
            self.texture.as_image_copy(),
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
    }

    /// Write the whole image, row-major, through the queue.
    pub(crate) fn write(&self, queue: &wgpu::Queue, texels: &[u8]) {
        let (width, height) = self.size();
        let texel_bytes = self.texture.format().block_copy_size(None).expect("a colour format");
        queue.write_texture(
            self.texture.as_image_copy(),
            texels,
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(texel_bytes * width), rows_per_image: Some(height) },
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
    }
}
