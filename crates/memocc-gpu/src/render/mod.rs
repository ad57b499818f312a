//! Drawing the map where it lives: a [`MapRenderer`] records, into the host's command
//! encoder and colour + depth target, the semantic voxels as shaded cubes
//! (shaders/render_visible.wgsl lists the voxels with a face showing, render_voxels.wgsl
//! draws them indirectly from that list), the TSDF mesh (render_mesh.wgsl, pulled from
//! marching cubes' own outputs) and the camera trajectory (render_lines.wgsl). It reads
//! the mapper's buffers in place ([`GpuMapper::voxel_source`]): no readback of the map.
//! Camera, palette and shading are `memocc_core::render`; the CPU reference of the
//! voxel pass is `memocc_core::cpu::render_voxels`.
//!
//! Works on any [`Context`]: memocc's own headless one ([`Offscreen`] gives pictures)
//! or the host's (`Context::from_device`). Uniforms are made per [`MapRenderer::draw`],
//! so several draws in one encoder each keep their own camera.

mod offscreen;

use memocc_core::brick_slots::SlotTable;
use memocc_core::bricks::BRICK_VOXELS;
use memocc_core::cpu::active_bricks::{self, lists};
use memocc_core::params::{label_words, PassParams, UNOBSERVED};
use memocc_core::tsdf::Mesh;
use memocc_core::GridSpec;
use wgpu::util::DeviceExt;

pub use memocc_core::render::{MeshColours, Palette, RenderStyle, ViewCamera};
pub use offscreen::{Offscreen, OFFSCREEN_FORMAT};

use crate::buffers::{storage, storage_init, STORAGE};
use std::borrow::Cow;

use crate::passes::{shader_source, shaders, PassId};
use crate::readback::read;
use crate::{Context, DeviceMesh, GpuMapper, Result};

/// The depth format every pipeline here draws with.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Vertices per voxel cube: six faces of two triangles.
const CUBE_VERTICES: u32 = 36;

/// Labels to draw as a GPU mapper holds them: `labels` packed four to a word by voxel
/// id, `lists` the buffer whose slot table (`active_bricks::lists`) maps grid bricks to
/// slots, over a pool of `slots` bricks.
#[derive(Clone, Copy)]
pub struct VoxelSource<'a> {
    pub labels: &'a wgpu::Buffer,
    pub lists: &'a wgpu::Buffer,
    pub grid: GridSpec,
    pub slots: u32,
}

impl GpuMapper {
    /// The mapper's labels and slot table, for [`MapRenderer::draw`] (no readback).
    pub fn voxel_source(&self) -> VoxelSource<'_> {
        let (labels, layout) = self.labels_buffer();
        let (lists, _) = self.slot_table_buffer();
        VoxelSource { labels, lists, grid: layout.grid, slots: (layout.voxels / BRICK_VOXELS) as u32 }
    }
}

/// A finished map's labels (dense, grid order) uploaded in the mapper's layout, every
/// brick given the slot of its index: what `memocc render` and `render.png` draw.
pub struct UploadedMap {
    labels: wgpu::Buffer,
    lists: wgpu::Buffer,
    grid: GridSpec,
    slots: u32,
}

impl UploadedMap {
    pub fn new(ctx: &Context, grid: GridSpec, dense_labels: &[u8]) -> Result<UploadedMap> {
        let bricks = active_bricks::brick_count(&grid);
        let mut table = SlotTable::new(grid, bricks as u32);
        table.allocate_all();
        let mut by_id = vec![UNOBSERVED; table.voxels()];
        for (id, c) in table.allocated_voxels() {
            by_id[id] = dense_labels[grid.voxel_index(c[0], c[1], c[2])];
        }
        by_id.resize(4 * label_words(by_id.len()), UNOBSERVED);
        let labels = storage(ctx, "uploaded labels", by_id.len() / 4)?;
        ctx.queue.write_buffer(&labels, 0, &by_id);
        let lists = storage(ctx, "uploaded slot table", lists::words(bricks, bricks))?;
        ctx.queue.write_buffer(&lists, 4 * lists::SLOT_COUNT as u64, bytemuck::bytes_of(&table.count));
        ctx.queue.write_buffer(&lists, 4 * lists::slot_table(bricks) as u64, bytemuck::cast_slice(&table.words()));
        Ok(UploadedMap { labels, lists, grid, slots: bricks as u32 })
    }

    pub fn source(&self) -> VoxelSource<'_> {
        VoxelSource { labels: &self.labels, lists: &self.lists, grid: self.grid, slots: self.slots }
    }
}

impl DeviceMesh {
    /// A host mesh (a `mesh.ply` read back) in the device layout marching cubes writes.
    pub fn upload(ctx: &Context, mesh: &Mesh) -> DeviceMesh {
        let colours: Vec<u32> = mesh.colors.iter().map(|c| u32::from_le_bytes([c[0], c[1], c[2], 0])).collect();
        let make = |label, bytes: &[u8]| storage_init(ctx, label, if bytes.is_empty() { &[0; 4] } else { bytes });
        DeviceMesh {
            vertices: mesh.positions.len() as u32,
            triangles: mesh.triangles.len() as u32,
            positions: make("mesh positions", bytemuck::cast_slice(&mesh.positions)),
            normals: make("mesh normals", bytemuck::cast_slice(&mesh.normals)),
            colors: make("mesh colours", bytemuck::cast_slice(&colours)),
            triangle_ids: make("mesh triangles", bytemuck::cast_slice(&mesh.triangles)),
        }
    }
}

/// A camera path on the device (scene-frame camera centres), drawn as a line strip.
pub struct Trajectory {
    points: wgpu::Buffer,
    count: u32,
}

impl Trajectory {
    pub fn new(ctx: &Context, centres: &[[f32; 3]]) -> Trajectory {
        let bytes: &[u8] = if centres.is_empty() { &[0; 12] } else { bytemuck::cast_slice(centres) };
        Trajectory { points: storage_init(ctx, "trajectory", bytes), count: centres.len() as u32 }
    }
}

/// What one draw shows; each part optional.
#[derive(Clone, Copy, Default)]
pub struct Scene<'a> {
    pub voxels: Option<VoxelSource<'a>>,
    pub mesh: Option<&'a DeviceMesh>,
    pub trajectory: Option<&'a Trajectory>,
}

/// Where a draw goes: the host's colour view (of the format the renderer was made
/// for) and a [`DEPTH_FORMAT`] view of the same size; `clear` clears both first
/// (depth to 1), None draws over what is there.
pub struct RenderTarget<'a> {
    pub color: &'a wgpu::TextureView,
    pub depth: &'a wgpu::TextureView,
    pub clear: Option<wgpu::Color>,
}

/// The pipelines of one colour format, and the buffers the voxel list reuses.
pub struct MapRenderer {
    ctx: Context,
    srgb: bool,
    voxels: wgpu::RenderPipeline,
    mesh: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    palette: wgpu::Buffer,
    /// (voxel id, face mask) per listed voxel, and its capacity in instances.
    instances: Option<(wgpu::Buffer, usize)>,
    draw_args: wgpu::Buffer,
    /// Bound where a draw has no voxels (the mesh's label lookup is then off).
    placeholder: wgpu::Buffer,
}

impl MapRenderer {
    /// Pipelines drawing into `format` targets (any colour format a render pass takes;
    /// sRGB ones get linear values, see `memocc_core::render`), with the class palette
    /// of K = `classes` until [`Self::set_palette`] says otherwise.
    pub fn new(ctx: &Context, format: wgpu::TextureFormat, classes: u32) -> Result<MapRenderer> {
        let device = &ctx.device;
        // Params as storage on software adapters, as the compute passes (passes.rs says why).
        let source = |s| shader_source(s, ctx.is_software());
        let voxels = pipeline(device, "render_voxels", source(shaders::render_voxels::SOURCE), format, wgpu::PrimitiveTopology::TriangleList, true);
        let mesh = pipeline(device, "render_mesh", source(shaders::render_mesh::SOURCE), format, wgpu::PrimitiveTopology::TriangleList, true);
        let lines = pipeline(device, "render_lines", source(shaders::render_lines::SOURCE), format, wgpu::PrimitiveTopology::LineStrip, false);
        let palette = storage_init(ctx, "palette", bytemuck::cast_slice(&Palette::classes(classes).words()));
        let draw_args = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("voxel draw arguments"),
            size: 16,
            usage: STORAGE | wgpu::BufferUsages::INDIRECT,
            mapped_at_creation: false,
        });
        let placeholder = storage_init(ctx, "render placeholder", &[0xFF; 16]);
        Ok(MapRenderer { ctx: ctx.clone(), srgb: format.is_srgb(), voxels, mesh, lines, palette, instances: None, draw_args, placeholder })
    }

    /// Colours per label from now on.
    pub fn set_palette(&self, palette: &Palette) {
        self.ctx.queue.write_buffer(&self.palette, 0, bytemuck::cast_slice(&palette.words()));
    }

    /// Record the draw of `scene` seen by `camera` into `target`: for voxels, first the
    /// compute pass that lists their visible faces, then one render pass for all parts.
    pub fn draw(&mut self, encoder: &mut wgpu::CommandEncoder, target: &RenderTarget, camera: &ViewCamera, style: &RenderStyle, scene: &Scene) -> Result<()> {
        let ctx = self.ctx.clone();
        let device = &ctx.device;
        let (render, grid_params) = self.uniforms(camera, style, scene.voxels.as_ref());
        let voxel_group = match scene.voxels {
            Some(v) => Some(self.list_visible(encoder, &grid_params, &render, &v)?),
            None => None,
        };
        let (labels, lists) = scene.voxels.map_or((&self.placeholder, &self.placeholder), |v| (v.labels, v.lists));
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("memocc map"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target.color,
                resolve_target: None,
                depth_slice: None,
                ops: wgpu::Operations { load: target.clear.map_or(wgpu::LoadOp::Load, wgpu::LoadOp::Clear), store: wgpu::StoreOp::Store },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: target.depth,
                depth_ops: Some(wgpu::Operations { load: target.clear.map_or(wgpu::LoadOp::Load, |_| wgpu::LoadOp::Clear(1.0)), store: wgpu::StoreOp::Store }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        if let Some(group) = &voxel_group {
            pass.set_pipeline(&self.voxels);
            pass.set_bind_group(0, group, &[]);
            pass.draw_indirect(&self.draw_args, 0);
        }
        if let Some(m) = scene.mesh.filter(|m| m.triangles > 0) {
            let group = bind(device, &self.mesh, &[
                (0, &grid_params),
                (1, &render),
                (2, labels),
                (3, lists),
                (6, &self.palette),
                (7, &m.triangle_ids),
                (8, &m.positions),
                (9, &m.normals),
                (10, &m.colors),
            ]);
            pass.set_pipeline(&self.mesh);
            pass.set_bind_group(0, &group, &[]);
            pass.draw(0..3 * m.triangles, 0..1);
        }
        if let Some(t) = scene.trajectory.filter(|t| t.count > 1) {
            let group = bind(device, &self.lines, &[(1, &render), (11, &t.points)]);
            pass.set_pipeline(&self.lines);
            pass.set_bind_group(0, &group, &[]);
            pass.draw(0..t.count, 0..1);
        }
        Ok(())
    }

    /// The pass uniforms of one draw: the style and camera, and the grid of the voxels.
    fn uniforms(&self, camera: &ViewCamera, style: &RenderStyle, voxels: Option<&VoxelSource>) -> (wgpu::Buffer, wgpu::Buffer) {
        let mut style = *style;
        if voxels.is_none() {
            style.mesh_colours = MeshColours::Fused;
        }
        let uniform = |label, bytes: &[u8]| {
            self.ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: bytes, usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::STORAGE })
        };
        (uniform("render params", bytemuck::bytes_of(&style.params(camera, self.srgb))), uniform("render grid", bytemuck::bytes_of(&grid_params(voxels))))
    }

    /// The list the cube pass draws for `source`, (voxel id, face mask) sorted, read
    /// back (waits): to check render_visible.wgsl against `cpu::render_visible`.
    pub fn visible_voxels(&mut self, source: &VoxelSource, style: &RenderStyle) -> Result<Vec<(u32, u32)>> {
        let ctx = self.ctx.clone();
        let camera = ViewCamera { view: glam::Mat4::IDENTITY, proj: glam::Mat4::IDENTITY };
        let (render, grid_params) = self.uniforms(&camera, style, Some(source));
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("visible voxels") });
        self.list_visible(&mut encoder, &grid_params, &render, source)?;
        ctx.queue.submit([encoder.finish()]);
        let args: Vec<u32> = read(&ctx, "voxel draw arguments", &self.draw_args, 4)?;
        let (instances, capacity) = self.instances.as_ref().expect("listed");
        let count = (args[1] as usize).min(*capacity);
        let words: Vec<u32> = read(&ctx, "visible voxels", instances, 2 * count.max(1))?;
        let mut list: Vec<(u32, u32)> = words.chunks(2).take(count).map(|w| (w[0], w[1])).collect();
        list.sort_unstable();
        Ok(list)
    }

    /// The visible-voxel list of `v` into `instances` and the draw arguments; returns
    /// the cube pass's bind group.
    fn list_visible(&mut self, encoder: &mut wgpu::CommandEncoder, grid_params: &wgpu::Buffer, render: &wgpu::Buffer, v: &VoxelSource) -> Result<wgpu::BindGroup> {
        let ctx = &self.ctx;
        let voxels = v.slots as usize * BRICK_VOXELS;
        // Every voxel could be listed; a list past one binding keeps what fits (the
        // cubes pass never reads beyond it), which only a grid far beyond memocc's
        // own limits reaches.
        let fits = (crate::buffers::largest_binding(ctx) / 8) as usize;
        let wanted = voxels.clamp(1, fits);
        if self.instances.as_ref().is_none_or(|(_, capacity)| *capacity < wanted) {
            self.instances = Some((storage(ctx, "visible voxels", 2 * wanted)?, wanted));
        }
        let (instances, _) = self.instances.as_ref().unwrap();
        let start = ctx.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("voxel draw arguments, reset"),
            contents: bytemuck::cast_slice(&[CUBE_VERTICES, 0, 0, 0]),
            usage: wgpu::BufferUsages::COPY_SRC,
        });
        encoder.copy_buffer_to_buffer(&start, 0, &self.draw_args, 0, 16);
        let visible = ctx.pipeline(PassId::RenderVisible);
        let group = visible.bind(
            &ctx.device,
            &shaders::render_visible::main::Bindings { params: grid_params, render, labels: v.labels, lists: v.lists, instances, draw_args: &self.draw_args }.in_order(),
        );
        visible.dispatch(encoder, &group, voxels, None);
        Ok(bind(&ctx.device, &self.voxels, &[(0, grid_params), (1, render), (2, v.labels), (3, v.lists), (4, instances), (6, &self.palette)]))
    }
}

/// The grid part of the pass uniform, so the prelude's slot-table helpers work as in
/// the mapper's passes; zero dims without voxels.
fn grid_params(voxels: Option<&VoxelSource>) -> PassParams {
    let Some(v) = voxels else { return PassParams::default() };
    let g = v.grid;
    PassParams {
        grid_min: [g.min[0], g.min[1], g.min[2], g.voxel],
        grid_dims: [g.dims[0], g.dims[1], g.dims[2], v.slots * BRICK_VOXELS as u32],
        inv_voxel: [1.0 / g.voxel, 0.0, 0.0, 0.0],
        ..PassParams::default()
    }
}

/// A render pipeline of `source`'s `vs_main` and `fs_main`, its layout derived from the
/// bindings they use.
fn pipeline(device: &wgpu::Device, label: &str, source: Cow<'static, str>, format: wgpu::TextureFormat, topology: wgpu::PrimitiveTopology, depth_write: bool) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(label), source: wgpu::ShaderSource::Wgsl(source) });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: None,
        vertex: wgpu::VertexState { module: &module, entry_point: Some("vs_main"), compilation_options: Default::default(), buffers: &[] },
        primitive: wgpu::PrimitiveState { topology, cull_mode: None, ..Default::default() },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(depth_write),
            depth_compare: Some(if depth_write { wgpu::CompareFunction::Less } else { wgpu::CompareFunction::LessEqual }),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn bind(device: &wgpu::Device, pipeline: &wgpu::RenderPipeline, buffers: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
    let entries: Vec<_> = buffers.iter().map(|&(binding, b)| wgpu::BindGroupEntry { binding, resource: b.as_entire_binding() }).collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &pipeline.get_bind_group_layout(0), entries: &entries })
}
