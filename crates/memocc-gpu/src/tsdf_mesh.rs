//! Marching cubes of a [`GpuTsdf`] on the device (shaders/marching_cubes.wgsl; twin
//! `memocc_core::cpu::marching_cubes`), counted before it is written and never
//! truncated:
//! 1. one submission runs every pass (neighbour slots, column bits, classify, counts, the scans on
//!    the device, compact item lists, vertices and triangles dispatched indirectly from
//!    the totals) into outputs sized from an estimate per brick;
//! 2. the host reads the totals (a few words); where they exceed the estimate (or a
//!    storage binding: `Error::TooLarge`), the outputs are made to fit and the passes
//!    from the scan on rerun;
//! 3. one readback of the four outputs into one staging buffer.
//!
//! Round trips and dispatches are few because lavapipe, where this runs today, pays a
//! fixed cost for each, and the per-voxel work is shaped to its cost model (see the
//! shader's header).

use memocc_core::bricks::BRICK_VOXELS;
use memocc_core::cpu::marching_cubes_tables::tables;
use memocc_core::tsdf::Mesh;

use crate::buffers::{storage, storage_init, STORAGE};
use crate::passes::{shaders, PassId};
use crate::readback::read;
use crate::tsdf::GpuTsdf;
use crate::{Context, Result};

/// Output estimate per brick: a brick of the 7-Scenes meshes holds about 30 vertices
/// and 50 triangles at 2 to 5 cm, so a rerun is rare and the outputs stay small.
const VERTICES_PER_BRICK: usize = 64;
const TRIANGLES_PER_BRICK: usize = 128;

/// edge_mask[256], triangle_count[256], triangles[256][16] as the shader reads them.
fn packed_tables() -> Vec<u32> {
    let t = tables();
    let mut out: Vec<u32> = t.edge_mask.iter().map(|&m| m as u32).collect();
    out.extend(t.triangle_count.iter().map(|&c| c as u32));
    out.extend(t.triangles.iter().flat_map(|row| row.iter().map(|&e| e as i32 as u32)));
    out
}

/// Elements of 4 bytes one storage binding holds.
fn binding_words(ctx: &Context) -> usize {
    let limits = ctx.device.limits();
    (limits.max_storage_buffer_binding_size.min(limits.max_buffer_size) / 4) as usize
}

/// The item lists and outputs, for `vertices` and `triangles` items.
struct Outputs {
    vertices: usize,
    triangles: usize,
    vertex_items: wgpu::Buffer,
    triangle_items: wgpu::Buffer,
    positions: wgpu::Buffer,
    normals: wgpu::Buffer,
    colors: wgpu::Buffer,
    triangle_ids: wgpu::Buffer,
}

impl Outputs {
    fn new(ctx: &Context, vertices: usize, triangles: usize) -> Result<Outputs> {
        Ok(Outputs {
            vertices,
            triangles,
            vertex_items: storage(ctx, "marching cubes vertex items", vertices)?,
            triangle_items: storage(ctx, "marching cubes triangle items", triangles)?,
            positions: storage(ctx, "mesh positions", 3 * vertices)?,
            normals: storage(ctx, "mesh normals", 3 * vertices)?,
            colors: storage(ctx, "mesh colours", vertices)?,
            triangle_ids: storage(ctx, "mesh triangles", 3 * triangles)?,
        })
    }
}

/// A mesh in device buffers, as marching_cubes.wgsl writes it: `positions` and `normals`
/// three f32 per vertex, `colors` RGB bytes in a u32 per vertex, `triangles` three u32
/// vertex indices per triangle. `memocc_gpu::render` draws it in place.
pub struct DeviceMesh {
    pub vertices: u32,
    pub triangles: u32,
    pub positions: wgpu::Buffer,
    pub normals: wgpu::Buffer,
    pub colors: wgpu::Buffer,
    pub triangle_ids: wgpu::Buffer,
}

pub(crate) fn mesh(volume: &GpuTsdf) -> Result<Mesh> {
    let Some(m) = extract(volume)? else { return Ok(Mesh::default()) };
    let (nv, nt) = (m.vertices as usize, m.triangles as usize);
    let [positions, normals, colors, triangles] =
        read_all(&volume.ctx, [(&m.positions, 3 * nv), (&m.normals, 3 * nv), (&m.colors, nv), (&m.triangle_ids, 3 * nt)])?;
    Ok(Mesh {
        positions: bytemuck::pod_collect_to_vec(&positions),
        normals: bytemuck::pod_collect_to_vec(&normals),
        colors: bytemuck::cast_slice::<u8, u32>(&colors).iter().map(|&c| [c as u8, (c >> 8) as u8, (c >> 16) as u8]).collect(),
        triangles: bytemuck::pod_collect_to_vec(&triangles),
    })
}

/// Marching cubes into device buffers; None for an empty mesh. Only the two totals are
/// read back (to size the outputs).
pub(crate) fn extract(volume: &GpuTsdf) -> Result<Option<DeviceMesh>> {
    let bricks = volume.bricks() as usize;
    if bricks == 0 {
        return Ok(None);
    }
    let ctx = &volume.ctx;
    let voxels = bricks * BRICK_VOXELS;
    let words = binding_words(ctx);
    let mut out = Outputs::new(ctx, (VERTICES_PER_BRICK * bricks).min(words / 3), (TRIANGLES_PER_BRICK * bricks).min(words / 3))?;

    let params = crate::buffers::uniform(ctx, "marching cubes params", &volume.mesh_params());
    let mc_tables = storage_init(ctx, "marching cubes tables", bytemuck::cast_slice(&packed_tables()));
    let state = [bricks as u32, out.vertices as u32, out.triangles as u32, 0];
    let mc_state = storage_init(ctx, "marching cubes state", bytemuck::cast_slice(&state));
    let neighbour = storage(ctx, "marching cubes neighbour slots", 27 * bricks)?;
    let bits = storage(ctx, "marching cubes column bits", 64 * bricks)?;
    let cases = storage(ctx, "marching cubes cases", voxels / 4)?;
    let edges = storage(ctx, "marching cubes edge flags", voxels / 8)?;
    let column_counts = storage(ctx, "marching cubes column counts", 2 * 64 * bricks)?;
    let brick_totals = storage(ctx, "marching cubes brick totals", 2 * bricks)?;
    let brick_offsets = storage(ctx, "marching cubes brick offsets", 2 * bricks)?;
    let vertex_offsets = storage(ctx, "marching cubes vertex offsets", voxels)?;
    let totals = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("marching cubes totals"),
        size: 48,
        usage: STORAGE | wgpu::BufferUsages::INDIRECT,
        mapped_at_creation: false,
    });
    let (tp, table, coords) = (&params, &volume.table, &volume.coords);
    use shaders::marching_cubes as mc;

    let p = |id| ctx.pipeline(id);
    let neighbours = p(PassId::MarchingCubesNeighbours);
    let column_bits = p(PassId::MarchingCubesColumnBits);
    let classify = p(PassId::MarchingCubesClassify);
    let count = p(PassId::MarchingCubesCount);
    let brick_scan = p(PassId::MarchingCubesBrickScan);
    let dev = &ctx.device;
    let g_neighbours = neighbours.bind(dev, &mc::neighbours::Bindings { tp, table, coords, mc_state: &mc_state, neighbour_out: &neighbour }.in_order());
    let buffer = wgpu::Buffer::as_entire_binding;
    let g_column_bits = column_bits.bind_resources(
        dev,
        mc::column_bits::Bindings {
            tsdf_layer: volume.layers.tsdf.binding(),
            weight_layer: volume.layers.weight.binding(),
            bits_out: buffer(&bits),
            mc_state: buffer(&mc_state),
            neighbour: buffer(&neighbour),
        }
        .in_order()
        .into(),
    );
    let g_classify = classify.bind(dev, &mc::classify::Bindings { bits: &bits, cases_out: &cases, mc_state: &mc_state, neighbour: &neighbour }.in_order());
    let g_count = count.bind(
        dev,
        &mc::count::Bindings { mc_tables: &mc_tables, cases: &cases, cases2: &cases, edges_out: &edges, mc_state: &mc_state, neighbour: &neighbour, column_counts: &column_counts }.in_order(),
    );
    let g_brick_scan = brick_scan.bind(dev, &mc::brick_scan::Bindings { mc_state: &mc_state, column_counts: &column_counts, brick_totals: &brick_totals }.in_order());

    let mut encoder = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("marching cubes") });
    neighbours.dispatch(&mut encoder, &g_neighbours, 27 * bricks, None);
    column_bits.dispatch(&mut encoder, &g_column_bits, 64 * bricks, None);
    classify.dispatch(&mut encoder, &g_classify, 64 * bricks, None);
    count.dispatch(&mut encoder, &g_count, 64 * bricks, None);
    brick_scan.dispatch(&mut encoder, &g_brick_scan, bricks, None);

    let shared = Shared { ctx, volume, params: &params, mc_tables: &mc_tables, mc_state: &mc_state, neighbour: &neighbour, cases: &cases, edges: &edges };
    let tail = Tail { column_counts: &column_counts, brick_totals: &brick_totals, brick_offsets: &brick_offsets, vertex_offsets: &vertex_offsets, totals: &totals };
    shared.record_tail(&mut encoder, &tail, &out);
    ctx.queue.submit([encoder.finish()]);
    let counts: Vec<u32> = read(ctx, "marching cubes totals", &totals, 2)?;
    let (nv, nt) = (counts[0] as usize, counts[1] as usize);
    if nv == 0 {
        return Ok(None);
    }
    if nv > out.vertices || nt > out.triangles {
        // Beyond the estimate: outputs that fit (refused past a binding), then the
        // passes from the scan on again; the classification stands.
        out = Outputs::new(ctx, nv, nt)?;
        ctx.queue.write_buffer(&mc_state, 0, bytemuck::cast_slice(&[bricks as u32, nv as u32, nt as u32, 0]));
        let mut encoder = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("marching cubes rerun") });
        shared.record_tail(&mut encoder, &tail, &out);
        ctx.queue.submit([encoder.finish()]);
    }
    Ok(Some(DeviceMesh { vertices: nv as u32, triangles: nt as u32, positions: out.positions, normals: out.normals, colors: out.colors, triangle_ids: out.triangle_ids }))
}

/// Buffers every pass after classify reads.
struct Shared<'a> {
    ctx: &'a Context,
    volume: &'a GpuTsdf,
    params: &'a wgpu::Buffer,
    mc_tables: &'a wgpu::Buffer,
    mc_state: &'a wgpu::Buffer,
    neighbour: &'a wgpu::Buffer,
    cases: &'a wgpu::Buffer,
    edges: &'a wgpu::Buffer,
}

/// Buffers of the scan and the passes after it.
struct Tail<'a> {
    column_counts: &'a wgpu::Buffer,
    brick_totals: &'a wgpu::Buffer,
    brick_offsets: &'a wgpu::Buffer,
    vertex_offsets: &'a wgpu::Buffer,
    totals: &'a wgpu::Buffer,
}

impl Shared<'_> {
    /// scan, list, vertices, triangles into `out`: rerunnable once the brick totals exist.
    fn record_tail(&self, encoder: &mut wgpu::CommandEncoder, t: &Tail, out: &Outputs) {
        use shaders::marching_cubes as mc;
        let (ctx, v) = (self.ctx, self.volume);
        let dev = &ctx.device;
        let bricks = v.bricks() as usize;
        let scan = ctx.pipeline(PassId::MarchingCubesScan);
        let list = ctx.pipeline(PassId::MarchingCubesList);
        let vertices = ctx.pipeline(PassId::MarchingCubesVertices);
        let triangles = ctx.pipeline(PassId::MarchingCubesTriangles);
        let g_scan = scan.bind(dev, &mc::scan::Bindings { mc_state: self.mc_state, brick_counts: t.brick_totals, brick_offsets: t.brick_offsets, totals: t.totals }.in_order());
        let g_list = list.bind(
            dev,
            &mc::list::Bindings {
                mc_tables: self.mc_tables,
                cases2: self.cases,
                edge_flags: self.edges,
                mc_state: self.mc_state,
                column_offsets: t.column_counts,
                offsets: t.brick_offsets,
                vertex_offsets_out: t.vertex_offsets,
                vertex_items_out: &out.vertex_items,
                triangle_items_out: &out.triangle_items,
            }
            .in_order(),
        );
        let buffer = wgpu::Buffer::as_entire_binding;
        let g_vertices = vertices.bind_resources(
            dev,
            mc::emit_vertices::Bindings {
                tp: buffer(self.params),
                coords: buffer(&v.coords),
                tsdf_layer: v.layers.tsdf.binding(),
                weight_layer: v.layers.weight.binding(),
                mc_state: buffer(self.mc_state),
                neighbour: buffer(self.neighbour),
                vertex_items: buffer(&out.vertex_items),
                output_totals: buffer(t.totals),
                color_layer: v.layers.color.binding(),
                positions: buffer(&out.positions),
                normals: buffer(&out.normals),
                colors: buffer(&out.colors),
            }
            .in_order()
            .into(),
        );
        let g_triangles = triangles.bind(
            dev,
            &mc::emit_triangles::Bindings {
                mc_tables: self.mc_tables,
                cases: self.cases,
                edge_flags: self.edges,
                mc_state: self.mc_state,
                neighbour: self.neighbour,
                vertex_offsets: t.vertex_offsets,
                triangle_items: &out.triangle_items,
                output_totals: t.totals,
                triangles: &out.triangle_ids,
            }
            .in_order(),
        );
        scan.dispatch(encoder, &g_scan, 1, None);
        list.dispatch(encoder, &g_list, 64 * bricks, None);
        vertices.dispatch_indirect(encoder, &g_vertices, t.totals, 16, None);
        triangles.dispatch_indirect(encoder, &g_triangles, t.totals, 32, None);
    }
}

/// The first `len` words of each buffer, through one staging buffer and one wait.
fn read_all<const N: usize>(ctx: &Context, parts: [(&wgpu::Buffer, usize); N]) -> Result<[Vec<u8>; N]> {
    let total: u64 = parts.iter().map(|&(_, n)| 4 * n as u64).sum();
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("mesh staging"),
        size: total.max(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("mesh readback") });
    let mut at = 0;
    for &(buffer, n) in &parts {
        if n > 0 {
            encoder.copy_buffer_to_buffer(buffer, 0, &staging, at, 4 * n as u64);
        }
        at += 4 * n as u64;
    }
    let submission = ctx.queue.submit([encoder.finish()]);
    let bytes = crate::readback::wait_mapped(ctx, "mesh", &staging, submission)?;
    let mut at = 0;
    Ok(parts.map(|(_, n)| {
        let part = bytes[at..at + 4 * n].to_vec();
        at += 4 * n;
        part
    }))
}
