//! Marching cubes of a [`GpuTsdf`] on the device (shaders/marching_cubes.wgsl; twin
//! `memocc_core::cpu::marching_cubes`), counted before it is written:
//! 1. classify + count in one submission (one workgroup per brick, then one thread per
//!    brick scanning its 512 voxels), leaving per-voxel offsets inside each brick and
//!    per-brick totals;
//! 2. the host reads the brick totals (8 bytes per brick) and scans them: a few
//!    thousand words, far cheaper than a device-wide scan pass on lavapipe;
//! 3. emit into buffers sized from the totals (never truncated; an output beyond a
//!    storage binding is refused with `Error::TooLarge`), then one readback.

use memocc_core::bricks::BRICK_VOXELS;
use memocc_core::cpu::marching_cubes_tables::tables;
use memocc_core::tsdf::Mesh;

use crate::buffers::{storage, storage_init};
use crate::passes::{shaders, PassId};
use crate::readback::read;
use crate::tsdf::GpuTsdf;
use crate::Result;

/// edge_mask[256], triangle_count[256], triangles[256][16] as the shader reads them.
fn packed_tables() -> Vec<u32> {
    let t = tables();
    let mut out: Vec<u32> = t.edge_mask.iter().map(|&m| m as u32).collect();
    out.extend(t.triangle_count.iter().map(|&c| c as u32));
    out.extend(t.triangles.iter().flat_map(|row| row.iter().map(|&e| e as i32 as u32)));
    out
}

pub(crate) fn mesh(volume: &GpuTsdf) -> Result<Mesh> {
    let bricks = volume.bricks() as usize;
    if bricks == 0 {
        return Ok(Mesh::default());
    }
    let ctx = &volume.ctx;
    let voxels = bricks * BRICK_VOXELS;
    let params = crate::buffers::uniform(ctx, "marching cubes params", &volume.mesh_params());
    let mc_tables = storage_init(ctx, "marching cubes tables", bytemuck::cast_slice(&packed_tables()));
    let mc_state = storage_init(ctx, "marching cubes bricks", bytemuck::cast_slice(&[bricks as u32, 0, 0, 0]));
    let cases = storage(ctx, "marching cubes cases", voxels)?;
    let edges = storage(ctx, "marching cubes edge flags", voxels)?;
    let brick_totals = storage(ctx, "marching cubes brick totals", 2 * bricks)?;
    let (tp, table, coords) = (&params, &volume.table, &volume.coords);
    let (tsdf, weight) = (&volume.layers.tsdf, &volume.layers.weight);

    let classify = ctx.pipeline(PassId::MarchingCubesClassify);
    let count = ctx.pipeline(PassId::MarchingCubesCount);
    let g_classify = classify.bind(
        &ctx.device,
        &shaders::marching_cubes::classify::Bindings { tp, table, coords, tsdf, weight, mc_tables: &mc_tables, cases: &cases, edges: &edges, mc_state: &mc_state }.in_order(),
    );
    let g_count = count.bind(
        &ctx.device,
        &shaders::marching_cubes::count::Bindings { mc_tables: &mc_tables, cases: &cases, edge_flags: &edges, brick_totals: &brick_totals, mc_state: &mc_state }
            .in_order(),
    );
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("marching cubes count") });
    classify.dispatch(&mut encoder, &g_classify, voxels, None);
    count.dispatch(&mut encoder, &g_count, bricks, None);
    ctx.queue.submit([encoder.finish()]);
    let totals: Vec<u32> = read(ctx, "marching cubes brick totals", &brick_totals, 2 * bricks)?;

    // Exclusive scan of the brick totals: vertex and triangle offset per brick.
    let mut offsets = vec![0u32; 2 * bricks];
    let (mut vertices, mut triangles) = (0u64, 0u64);
    for b in 0..bricks {
        offsets[2 * b] = vertices as u32;
        offsets[2 * b + 1] = triangles as u32;
        vertices += totals[2 * b] as u64;
        triangles += totals[2 * b + 1] as u64;
    }
    if vertices == 0 {
        return Ok(Mesh::default());
    }
    let (nv, nt) = (vertices as usize, triangles as usize);
    let brick_offsets = storage_init(ctx, "marching cubes brick offsets", bytemuck::cast_slice(&offsets));
    let positions = storage(ctx, "mesh positions", 3 * nv)?;
    let normals = storage(ctx, "mesh normals", 3 * nv)?;
    let colors = storage(ctx, "mesh colours", nv)?;
    let tris = storage(ctx, "mesh triangles", 3 * nt.max(1))?;
    let c = &volume.layers.color;
    let emit = ctx.pipeline(PassId::MarchingCubesEmit);
    let g_emit = emit.bind(
        &ctx.device,
        &shaders::marching_cubes::emit::Bindings {
            tp,
            table,
            coords,
            tsdf,
            weight,
            mc_tables: &mc_tables,
            cases: &cases,
            edge_flags: &edges,
            brick_offsets: &brick_offsets,
            color0: &c[0],
            color1: &c[1],
            color2: &c[2],
            color3: &c[3],
            positions: &positions,
            normals: &normals,
            colors: &colors,
            triangles: &tris,
            mc_state: &mc_state,
        }
        .in_order(),
    );
    let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("marching cubes emit") });
    emit.dispatch(&mut encoder, &g_emit, voxels, None);
    ctx.queue.submit([encoder.finish()]);
    let packed: Vec<u32> = read(ctx, "mesh colours", &colors, nv)?;
    Ok(Mesh {
        positions: read(ctx, "mesh positions", &positions, nv)?,
        normals: read(ctx, "mesh normals", &normals, nv)?,
        colors: packed.iter().map(|&c| [c as u8, (c >> 8) as u8, (c >> 16) as u8]).collect(),
        triangles: read(ctx, "mesh triangles", &tris, nt)?,
    })
}
