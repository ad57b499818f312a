//! A colour + depth target of memocc's own, read back as a picture: `render.png`,
//! `memocc render`, and the tests that compare the GPU passes with their reference.

use memocc_core::cpu::render_voxels::Picture;
use memocc_core::render::{RenderStyle, ViewCamera, BACKGROUND};

use super::{MapRenderer, RenderTarget, Scene, DEPTH_FORMAT};
use crate::readback::read;
use crate::{Context, Result};

/// Offscreen pictures are plain RGBA bytes (not sRGB-encoded on write), as PNG stores them.
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

pub struct Offscreen {
    size: (u32, u32),
    color: wgpu::Texture,
    depth: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
}

impl Offscreen {
    pub fn new(ctx: &Context, (width, height): (u32, u32)) -> Offscreen {
        let texture = |label, format| {
            ctx.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: width.max(1), height: height.max(1), depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        };
        let color = texture("offscreen colour", OFFSCREEN_FORMAT);
        let depth = texture("offscreen depth", DEPTH_FORMAT);
        let (color_view, depth_view) = (color.create_view(&Default::default()), depth.create_view(&Default::default()));
        Offscreen { size: (width.max(1), height.max(1)), color, depth, color_view, depth_view }
    }

    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// This target, cleared to memocc's background first.
    pub fn target(&self) -> RenderTarget<'_> {
        let [r, g, b, a] = BACKGROUND.map(|c| c as f64 / 255.0);
        RenderTarget { color: &self.color_view, depth: &self.depth_view, clear: Some(wgpu::Color { r, g, b, a }) }
    }

    /// Draw `scene` and read the picture back (waits).
    pub fn draw(&self, renderer: &mut MapRenderer, camera: &ViewCamera, style: &RenderStyle, scene: &Scene) -> Result<Picture> {
        let ctx = renderer.ctx.clone();
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("offscreen picture") });
        renderer.draw(&mut encoder, &self.target(), camera, style, scene)?;
        ctx.queue.submit([encoder.finish()]);
        self.read(&ctx)
    }

    /// The colour and depth as they are now (waits).
    pub fn read(&self, ctx: &Context) -> Result<Picture> {
        let (w, h) = self.size;
        let rgba: Vec<u8> = read_texture(ctx, &self.color, wgpu::TextureAspect::All)?;
        let depth: Vec<u8> = read_texture(ctx, &self.depth, wgpu::TextureAspect::DepthOnly)?;
        let pixels = (w * h) as usize;
        Ok(Picture {
            size: self.size,
            rgba: bytemuck::cast_slice::<u8, [u8; 4]>(&rgba)[..pixels].to_vec(),
            depth: bytemuck::cast_slice::<u8, f32>(&depth)[..pixels].to_vec(),
        })
    }
}

/// A 4-byte-per-texel texture's rows, tightly packed (copies pad rows to 256 bytes).
fn read_texture(ctx: &Context, texture: &wgpu::Texture, aspect: wgpu::TextureAspect) -> Result<Vec<u8>> {
    let (w, h) = (texture.width(), texture.height());
    let pitch = (4 * w).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("offscreen rows"),
        size: (pitch * h) as u64,
        usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("offscreen copy") });
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect },
        wgpu::TexelCopyBufferInfo { buffer: &buffer, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(pitch), rows_per_image: Some(h) } },
        wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
    ctx.queue.submit([encoder.finish()]);
    let padded: Vec<u8> = read(ctx, "offscreen picture", &buffer, (pitch * h) as usize)?;
    Ok(padded.chunks(pitch as usize).flat_map(|row| row[..4 * w as usize].to_vec()).collect())
}
