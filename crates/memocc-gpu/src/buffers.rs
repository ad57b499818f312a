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

/// A 2-D storage texture of one mip level that copies can write, and its view (`extra`:
/// further usages).
fn texture_2d(ctx: &Context, label: &'static str, format: wgpu::TextureFormat, (width, height): (u32, u32), extra: wgpu::TextureUsages) -> (wgpu::Texture, wgpu::TextureView) {
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_DST | extra,
        view_formats: &[],
    });
    let view = texture.create_view(&Default::default());
    (texture, view)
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
        let (texture, view) = texture_2d(ctx, label, format, (width.max(1), height.max(1)), wgpu::TextureUsages::COPY_DST);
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

/// Texels a row of a [`VoxelImage`] (prelude.wgsl's LAYER_WIDTH).
pub(crate) const IMAGE_ROW: u32 = 4096;

/// Bytes of the largest [`VoxelImage`] of 4-byte texels this device makes.
pub(crate) fn largest_voxel_image(ctx: &Context) -> u64 {
    ctx.device.limits().max_texture_dimension_2d as u64 * IMAGE_ROW as u64 * 4
}

/// A per-voxel array kept as a 2-D texture, texel `i` at `(i % IMAGE_ROW, i / IMAGE_ROW)`
/// (prelude.wgsl's `layer_texel`), so read row by row it is the array: for data that
/// passes read at per-lane places, which lavapipe gathers from a storage texture and
/// loads lane by lane from a storage buffer. Rows past the data are zero (wgpu clears a
/// texture before its first use).
pub(crate) struct VoxelImage {
    pub(crate) texture: wgpu::Texture,
    pub(crate) view: wgpu::TextureView,
}

impl VoxelImage {
    /// A zero image of at least `texels` texels, refused past the device's texture height.
    pub(crate) fn new(ctx: &Context, label: &'static str, format: wgpu::TextureFormat, texels: usize) -> Result<VoxelImage> {
        let rows = Self::rows_for(texels);
        let limit = ctx.device.limits().max_texture_dimension_2d;
        let texel = format.block_copy_size(None).expect("a colour format") as u64;
        if rows > limit {
            let bytes = |rows: u32| rows as u64 * IMAGE_ROW as u64 * texel;
            return Err(Error::TooLarge { what: label, needed: bytes(rows), limit: bytes(limit) });
        }
        let (texture, view) = texture_2d(ctx, label, format, (IMAGE_ROW, rows), wgpu::TextureUsages::COPY_SRC);
        Ok(VoxelImage { texture, view })
    }

    fn rows_for(texels: usize) -> u32 {
        (texels as u32).div_ceil(IMAGE_ROW).max(1)
    }

    fn texel_bytes(&self) -> u32 {
        self.texture.format().block_copy_size(None).expect("a colour format")
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::TextureView(&self.view)
    }

    fn extent(rows: u32) -> wgpu::Extent3d {
        wgpu::Extent3d { width: IMAGE_ROW, height: rows, depth_or_array_layers: 1 }
    }

    /// Record a copy of this image's rows into the first rows of `bigger`.
    pub(crate) fn copy_into(&self, encoder: &mut wgpu::CommandEncoder, bigger: &VoxelImage) {
        let rows = self.texture.height().min(bigger.texture.height());
        encoder.copy_texture_to_texture(self.texture.as_image_copy(), bigger.texture.as_image_copy(), Self::extent(rows));
    }

    /// The first `texels` texels, row by row, as `T`s.
    pub(crate) fn read<T: bytemuck::Pod>(&self, ctx: &Context, what: &'static str, texels: usize) -> Result<Vec<T>> {
        if texels == 0 {
            return Ok(Vec::new());
        }
        let rows = Self::rows_for(texels);
        let row_bytes = IMAGE_ROW * self.texel_bytes();
        let staging = storage(ctx, what, (rows * row_bytes / 4) as usize)?;
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
        encoder.copy_texture_to_buffer(
            self.texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo { buffer: &staging, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row_bytes), rows_per_image: None } },
            Self::extent(rows),
        );
        ctx.queue.submit([encoder.finish()]);
        crate::readback::read(ctx, what, &staging, texels * self.texel_bytes() as usize / std::mem::size_of::<T>())
    }

    /// Write `data` (whole texels) from texel 0, the last row padded with zeros.
    pub(crate) fn write(&self, ctx: &Context, data: &[u8]) {
        if data.is_empty() {
            return;
        }
        let row_bytes = IMAGE_ROW * self.texel_bytes();
        let rows = (data.len() as u32).div_ceil(row_bytes);
        let mut padded = data.to_vec();
        padded.resize((rows * row_bytes) as usize, 0);
        ctx.queue.write_texture(self.texture.as_image_copy(), &padded, wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row_bytes), rows_per_image: None }, Self::extent(rows));
    }
}
