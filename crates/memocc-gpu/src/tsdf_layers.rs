//! The TSDF's per-voxel layers on the device: [`VoxelImage`]s (r32float TSDF and
//! weight, r32uint colour) of eight bricks a row, so voxel `slot * 512 + local` is texel
//! `(v % LAYER_WIDTH, v / LAYER_WIDTH)` (prelude.wgsl's `layer_texel`) and a layer read
//! row by row is the twin's slot-major array. The integration writes them as read-write
//! storage textures, marching cubes and `tsdf_surface` read them as read-only ones.
//! Rows past the allocated bricks are zero: weight 0, never observed.

use memocc_core::bricks::{TsdfLayers, BRICK_VOXELS};

use crate::buffers::VoxelImage;
use crate::{Context, Result};

/// The three layers of a pool.
pub(crate) struct Layers {
    pub tsdf: VoxelImage,
    pub weight: VoxelImage,
    pub color: VoxelImage,
}

impl Layers {
    pub(crate) fn new(ctx: &Context, bricks: u32) -> Result<Layers> {
        Ok(Layers {
            tsdf: VoxelImage::new(ctx, "tsdf layer", wgpu::TextureFormat::R32Float, voxels(bricks))?,
            weight: VoxelImage::new(ctx, "tsdf weight layer", wgpu::TextureFormat::R32Float, voxels(bricks))?,
            color: VoxelImage::new(ctx, "tsdf colour layer", wgpu::TextureFormat::R32Uint, voxels(bricks))?,
        })
    }

    fn all(&self) -> [&VoxelImage; 3] {
        [&self.tsdf, &self.weight, &self.color]
    }

    /// Layers for `bricks` bricks holding these ones' rows (recorded into `encoder`).
    pub(crate) fn grown(&self, ctx: &Context, encoder: &mut wgpu::CommandEncoder, bricks: u32) -> Result<Layers> {
        let bigger = Layers::new(ctx, bricks)?;
        for (old, new) in self.all().into_iter().zip(bigger.all()) {
            old.copy_into(encoder, new);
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

fn voxels(bricks: u32) -> usize {
    bricks as usize * BRICK_VOXELS
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_layer_row_holds_whole_bricks() {
        use crate::passes::shaders::constants::LAYER_WIDTH;
        assert_eq!(LAYER_WIDTH as usize % super::BRICK_VOXELS, 0);
        assert_eq!(1u32 << 12, LAYER_WIDTH, "prelude.wgsl's layer_texel shifts by 12");
        assert_eq!(LAYER_WIDTH, crate::buffers::IMAGE_ROW, "a layer is a VoxelImage");
    }
}
