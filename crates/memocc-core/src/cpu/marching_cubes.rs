//! CPU twin of shaders/marching_cubes.wgsl: marching cubes over every allocated brick,
//! in the passes the GPU runs, so the output is counted before it is written and never
//! truncated.
//!
//! - The cube of voxel `v` has `v` as its corner 0 and the voxels at +x, +y, +z as the
//!   others (Bourke's corner order, [`super::marching_cubes_tables`]); corners in the
//!   next brick are found through the hash. A cube emits nothing when a corner's brick is
//!   missing or a corner has weight 0 (never observed): no surface is invented between
//!   observed and unobserved space. Inside = `tsdf < 0`.
//! - Every voxel owns the three edges leaving it along +x, +y, +z, so a vertex is made
//!   once and shared by the (up to four) cubes around its edge.
//! 1. [`marching_cubes_classify`] (per voxel): the cube's case (0 when it emits nothing),
//!    and for each cut edge of an emitting cube a bit in the owner voxel's edge flags
//!    (`atomicOr` on the GPU, as the owner may sit in a neighbour brick). Only edges of
//!    emitting cubes become vertices, so there are no orphan vertices.
//! 2. Counts: vertices per voxel = popcount(edge flags), triangles per voxel =
//!    `triangle_count[case]`; [`exclusive_scan`] of each gives the write offsets and totals
//!    (the host sizes the output buffers from the totals, then runs pass 3).
//! 3. [`marching_cubes_emit`] (per voxel): its vertices at its vertex offset, in axis
//!    order (the vertex of axis `a` is at `offset + popcount(flags & ((1 << a) - 1))`), and
//!    its cube's triangles at its triangle offset, edge numbers turned into vertex indices
//!    the same way through the owner voxel.
//!
//! Vertices lie on the linear zero crossing `t = f_a / (f_a - f_b)` from the owner `a`
//! along the axis; colour is interpolated the same way (from one end alone when the
//! other has no colour observation; black when neither has); normals interpolate the
//! TSDF gradients of both ends (central differences through the hash, one-sided where a
//! neighbour is missing or unobserved) and are normalised, so they point into free space.
//! A shader loads a brick's 27 neighbour slots into workgroup memory once, as
//! [`neighbour_slots`] does here per brick.

use super::marching_cubes_tables::{tables, CORNERS, EDGE_OWNER};
use crate::bricks::{find_slot, local_coords, pack_key, unpack_color, BrickIndex, TsdfLayers, BRICK_VOXELS, NO_SLOT};
use crate::tsdf::{Mesh, TsdfParams};

/// Slots of the 3 x 3 x 3 bricks around brick `b` (index `((dx+1)*3 + dy+1)*3 + dz+1`),
/// [`NO_SLOT`] where a brick is not allocated or lies beyond the key range.
pub fn neighbour_slots(p: &TsdfParams, table: &[u32], b: [i32; 4]) -> [u32; 27] {
    let origin = [p.origin[0], p.origin[1], p.origin[2]];
    let mut out = [NO_SLOT; 27];
    for (i, slot) in out.iter_mut().enumerate() {
        let d = [(i / 9) as i32 - 1, ((i / 3) % 3) as i32 - 1, (i % 3) as i32 - 1];
        if let Some(key) = pack_key([b[0] + d[0], b[1] + d[1], b[2] + d[2]], origin) {
            *slot = find_slot(table, key);
        }
    }
    out
}

/// The layer index of the voxel at `r` (voxel coordinates relative to the centre brick's
/// corner, each in -8..16), or None when its brick is missing.
#[inline]
fn voxel_at(nb: &[u32; 27], r: [i32; 3]) -> Option<usize> {
    let o = r.map(|c| (c >> 3) + 1);
    let slot = nb[((o[0] * 3 + o[1]) * 3 + o[2]) as usize];
    if slot == NO_SLOT {
        return None;
    }
    let l = r.map(|c| (c & 7) as usize);
    Some(slot as usize * BRICK_VOXELS + (l[0] * 8 + l[1]) * 8 + l[2])
}

#[inline]
fn offset(l: [u32; 3], d: [u32; 3]) -> [i32; 3] {
    [(l[0] + d[0]) as i32, (l[1] + d[1]) as i32, (l[2] + d[2]) as i32]
}

/// Pass 1 over the first `bricks` slots: per voxel the cube case (0 = emits nothing)
/// and the edge flags (bit a: a vertex on the edge along axis a).
pub fn marching_cubes_classify(
    p: &TsdfParams,
    table: &[u32],
    coords: &[[i32; 4]],
    bricks: usize,
    tsdf: &[f32],
    weight: &[f32],
) -> (Vec<u32>, Vec<u32>) {
    let t = tables();
    let mut cases = vec![0u32; bricks * BRICK_VOXELS];
    let mut edges = vec![0u32; bricks * BRICK_VOXELS];
    for (slot, &b) in coords.iter().enumerate().take(bricks) {
        let nb = neighbour_slots(p, table, b);
        'voxel: for local in 0..BRICK_VOXELS {
            let l = local_coords(local);
            let mut case = 0usize;
            for (i, &corner) in CORNERS.iter().enumerate() {
                let Some(v) = voxel_at(&nb, offset(l, corner)) else { continue 'voxel };
                if !(weight[v] > 0.0) {
                    continue 'voxel;
                }
                if tsdf[v] < 0.0 {
                    case |= 1 << i;
                }
            }
            let mask = t.edge_mask[case];
            if mask == 0 {
                continue;
            }
            cases[slot * BRICK_VOXELS + local] = case as u32;
            for (e, &(owner, axis)) in EDGE_OWNER.iter().enumerate() {
                if mask & (1 << e) != 0 {
                    let v = voxel_at(&nb, offset(l, CORNERS[owner])).expect("corner checked above");
                    edges[v] |= 1 << axis;
                }
            }
        }
    }
    (cases, edges)
}

/// Exclusive prefix sum: `offsets[i] = sum(counts[..i])`, and the total.
pub fn exclusive_scan(counts: impl IntoIterator<Item = u32>) -> (Vec<u32>, u32) {
    let mut total = 0u32;
    let offsets = counts
        .into_iter()
        .map(|c| {
            let o = total;
            total += c;
            o
        })
        .collect();
    (offsets, total)
}

/// TSDF at `r` when its voxel exists and was observed.
#[inline]
fn observed(nb: &[u32; 27], tsdf: &[f32], weight: &[f32], r: [i32; 3]) -> Option<f32> {
    voxel_at(nb, r).filter(|&v| weight[v] > 0.0).map(|v| tsdf[v])
}

/// TSDF gradient at `r` (per voxel step), central where both neighbours are observed.
fn gradient(nb: &[u32; 27], tsdf: &[f32], weight: &[f32], r: [i32; 3], f0: f32) -> [f32; 3] {
    std::array::from_fn(|a| {
        let (mut up, mut down) = (r, r);
        up[a] += 1;
        down[a] -= 1;
        match (observed(nb, tsdf, weight, up), observed(nb, tsdf, weight, down)) {
            (Some(u), Some(d)) => (u - d) * 0.5,
            (Some(u), None) => u - f0,
            (None, Some(d)) => f0 - d,
            (None, None) => 0.0,
        }
    })
}

/// Pass 3: every vertex and triangle at the offsets the scans gave.
#[allow(clippy::too_many_arguments)]
pub fn marching_cubes_emit(
    p: &TsdfParams,
    table: &[u32],
    coords: &[[i32; 4]],
    layers: &TsdfLayers,
    cases: &[u32],
    edges: &[u32],
    vertex_offsets: &[u32],
    triangle_offsets: &[u32],
    mesh: &mut Mesh,
) {
    let t = tables();
    let voxel = p.voxel[0];
    let (tsdf, weight, rgb_mean) = (&layers.tsdf, &layers.weight, &layers.color);
    for (slot, &b) in coords.iter().enumerate().take(cases.len() / BRICK_VOXELS) {
        let nb = neighbour_slots(p, table, b);
        let base = p.brick_corner(b);
        for local in 0..BRICK_VOXELS {
            let v = slot * BRICK_VOXELS + local;
            let l = local_coords(local);
            let r = offset(l, [0, 0, 0]);
            let mut next = vertex_offsets[v] as usize;
            for axis in 0..3 {
                if edges[v] & (1 << axis) == 0 {
                    continue;
                }
                let mut rb = r;
                rb[axis] += 1;
                let w = voxel_at(&nb, rb).expect("an edge's far end exists");
                let (fa, fb) = (tsdf[v], tsdf[w]);
                let s = fa / (fa - fb);
                let mut pos = [
                    base[0] + (l[0] as f32 + 0.5) * voxel,
                    base[1] + (l[1] as f32 + 0.5) * voxel,
                    base[2] + (l[2] as f32 + 0.5) * voxel,
                ];
                pos[axis] += s * voxel;
                let ga = gradient(&nb, tsdf, weight, r, fa);
                let gb = gradient(&nb, tsdf, weight, rb, fb);
                let g: [f32; 3] = std::array::from_fn(|k| ga[k] + s * (gb[k] - ga[k]));
                let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                let normal = if len > 0.0 { g.map(|c| c / len) } else { [0.0; 3] };
                let ((ca, seen_a), (cb, seen_b)) = (unpack_color(rgb_mean[v]), unpack_color(rgb_mean[w]));
                let (ca, cb) = (ca.map(f32::from), cb.map(f32::from));
                let c: [f32; 3] = match (seen_a > 0, seen_b > 0) {
                    (true, true) => std::array::from_fn(|k| ca[k] + s * (cb[k] - ca[k])),
                    (true, false) => [ca[0], ca[1], ca[2]],
                    (false, true) => [cb[0], cb[1], cb[2]],
                    (false, false) => [0.0; 3],
                };
                mesh.positions[next] = pos;
                mesh.normals[next] = normal;
                mesh.colors[next] = c.map(|x| (x + 0.5).floor().clamp(0.0, 255.0) as u8);
                next += 1;
            }
            let case = cases[v] as usize;
            for i in 0..t.triangle_count[case] as usize {
                let tri: [u32; 3] = std::array::from_fn(|k| {
                    let (owner, axis) = EDGE_OWNER[t.triangles[case][3 * i + k] as usize];
                    let o = voxel_at(&nb, offset(l, CORNERS[owner])).expect("an emitting cube's corners exist");
                    vertex_offsets[o] + (edges[o] & ((1 << axis) - 1)).count_ones()
                });
                mesh.triangles[triangle_offsets[v] as usize + i] = tri;
            }
        }
    }
}

/// All passes over the allocated bricks of `index`.
pub fn marching_cubes(p: &TsdfParams, index: &BrickIndex, layers: &TsdfLayers) -> Mesh {
    let bricks = index.allocated() as usize;
    let (cases, edges) = marching_cubes_classify(p, &index.table, &index.coords, bricks, &layers.tsdf, &layers.weight);
    let (vertex_offsets, vertices) = exclusive_scan(edges.iter().map(|e| e.count_ones()));
    let counts = tables().triangle_count;
    let (triangle_offsets, triangles) = exclusive_scan(cases.iter().map(|&c| counts[c as usize] as u32));
    let mut mesh = Mesh {
        positions: vec![[0.0; 3]; vertices as usize],
        normals: vec![[0.0; 3]; vertices as usize],
        colors: vec![[0; 3]; vertices as usize],
        triangles: vec![[0; 3]; triangles as usize],
    };
    marching_cubes_emit(p, &index.table, &index.coords, layers, &cases, &edges, &vertex_offsets, &triangle_offsets, &mut mesh);
    mesh
}
