//! The TSDF's per-voxel layers on the device: 2-D textures (r32float TSDF and weight,
//! r32uint colour) of `LAYER_WIDTH` texels, eight bricks, a row, so voxel
//! `slot * 512 + local` is texel `(v % LAYER_WIDTH, v / LAYER_WIDTH)` (prelude.wgsl's
//! `layer_texel`) and a layer read row by row is the twin's slot-major array.
//!
//! Textures, not storage buffers: lavapipe loads a texel for 8 lanes with one gather,
//! where a storage load is a loop over the lanes that round-trips each lane through the
//! stack. The integration writes them as read-write storage textures, marching cubes and
//! `tsdf_surface` read them as sampled ones. Rows past the allocated bricks are zero
//! (wgpu clears a texture before its first use): weight 0, never observed.

use memocc_core::bricks::{TsdfLayers, BRICK_VOXELS};

use crate::passes::shaders::constants::LAYER_WIDTH;
use crate::readback::read;
use crate::{Context, Error, Result};

const BRICKS_PER_ROW: u32 = LAYER_WIDTH / BRICK_VOXELS as u32;

/// One layer: `rows` rows of `LAYER_WIDTH` texels.
pub(crate) struct LayerImage {
    pub(crate) texture: wgpu::Texture,
    pub(crate) view: wgpu::TextureView,
}

impl LayerImage {
    /// A zero layer for `bricks` bricks, refused past the device's texture height.
    fn new(ctx: &Context, label: &'static str, format: wgpu::TextureFormat, bricks: u32) -> Result<LayerImage> {
        let rows = bricks.div_ceil(BRICKS_PER_ROW).max(1);
        let limit = ctx.device.limits().max_texture_dimension_2d;
        if rows > limit {
            let bytes = |rows: u32| rows as u64 * LAYER_WIDTH as u64 * 4;
            return Err(Error::TooLarge { what: label, needed: bytes(rows), limit: bytes(limit) });
        }
        let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: LAYER_WIDTH, height: rows, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_SRC | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        Ok(LayerImage { texture, view })
    }

    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::TextureView(&self.view)
    }

    fn rows(&self) -> u32 {
        self.texture.height()
    }

    /// The whole rows that hold `voxels` voxels.
    fn extent(voxels: usize) -> wgpu::Extent3d {
        wgpu::Extent3d { width: LAYER_WIDTH, height: (voxels as u32).div_ceil(LAYER_WIDTH).max(1), depth_or_array_layers: 1 }
    }

    /// The first `voxels` texels, row by row.
    fn read<T: bytemuck::Pod>(&self, ctx: &Context, what: &'static str, voxels: usize) -> Result<Vec<T>> {
        if voxels == 0 {
            return Ok(Vec::new());
        }
        let extent = Self::extent(voxels);
        let staging = crate::buffers::storage(ctx, what, (extent.height * LAYER_WIDTH) as usize)?;
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) });
        encoder.copy_texture_to_buffer(
            self.texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo { buffer: &staging, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(LAYER_WIDTH * 4), rows_per_image: None } },
            extent,
        );
        ctx.queue.submit([encoder.finish()]);
        read(ctx, what, &staging, voxels)
    }

    /// Write `data` (4 bytes a voxel) from voxel 0, the last row padded with zeros.
    fn write(&self, ctx: &Context, data: &[u8]) {
        if data.is_empty() {
            return;
        }
        let extent = Self::extent(data.len() / 4);
        let mut padded = data.to_vec();
        padded.resize((extent.height * LAYER_WIDTH * 4) as usize, 0);
        ctx.queue.write_texture(
            self.texture.as_image_copy(),
            &padded,
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(LAYER_WIDTH * 4), rows_per_image: None },
            extent,
        );
    }
}

/// The three layers of a pool.
pub(crate) struct Layers {
    pub tsdf: LayerImage,
    pub weight: LayerImage,
    pub color: LayerImage,
}

impl Layers {
    pub(crate) fn new(ctx: &Context, bricks: u32) -> Result<Layers> {
        Ok(Layers {
            tsdf: LayerImage::new(ctx, "tsdf layer", wgpu::TextureFormat::R32Float, bricks)?,
            weight: LayerImage::new(ctx, "tsdf weight layer", wgpu::TextureFormat::R32Float, bricks)?,
            color: LayerImage::new(ctx, "tsdf colour layer", wgpu::TextureFormat::R32Uint, bricks)?,
        })
    }

    fn all(&self) -> [&LayerImage; 3] {
        [&self.tsdf, &self.weight, &self.color]
    }

    /// Layers for `bricks` bricks holding these ones' rows (recorded into `encoder`).
    pub(crate) fn grown(&self, ctx: &Context, encoder: &mut wgpu::CommandEncoder, bricks: u32) -> Result<Layers> {
        let bigger = Layers::new(ctx, bricks)?;
        for (old, new) in self.all().into_iter().zip(bigger.all()) {
            let height = old.rows().min(new.rows());
            encoder.copy_texture_to_texture(old.texture.as_image_copy(), new.texture.as_image_copy(), wgpu::Extent3d { width: LAYER_WIDTH, height, depth_or_array_layers: 1 });
        }
        Ok(bigger)
    }

    /// The first `voxels` voxels of each layer.
    pub(crate) fn read(&self, ctx: &Context, voxels: usize) -> Result<TsdfLayers> {
        Ok(TsdfLayers {
            tsdf: self.tsdf.read(ctx, "tsdf layer", voxels)?,
            weight: self.weight.read(ctx, "tsdf weight layer", voxels)?,
            color: self.color.read(ctx, "tsdf colour layer", voxels)?,
        })
    }

    /// Layers for `bricks` bricks holding `layers` from voxel 0.
    pub(crate) fn upload(ctx: &Context, bricks: u32, layers: &TsdfLayers) -> Result<Layers> {
        let out = Layers::new(ctx, bricks)?;
        out.tsdf.write(ctx, bytemuck::cast_slice(&layers.tsdf));
        out.weight.write(ctx, bytemuck::cast_slice(&layers.weight));
        out.color.write(ctx, bytemuck::cast_slice(&layers.color));
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_layer_row_holds_whole_bricks() {
        assert_eq!(super::LAYER_WIDTH as usize % super::BRICK_VOXELS, 0);
        assert_eq!(1u32 << 12, super::LAYER_WIDTH, "prelude.wgsl's layer_texel shifts by 12");
    }
}
