//! The geometry layer's GPU passes (`memocc_gpu::GpuTsdf`) against their CPU twins
//! (`memocc_core::tsdf::TsdfVolume`) on the same frames. GPU and twin hand out slots in
//! different orders, so everything is compared by brick coordinates: brick sets and
//! frame statistics exactly, tsdf / weight / colour within 1e-5 + 1e-5 |x|, meshes as
//! sorted vertex sets (same counts, positions within 1e-5 m) and triangle sets.
//! Test names start with the pass (`tsdf_allocate_gpu_`, `tsdf_integrate_gpu_`,
//! `marching_cubes_gpu_`), so `cargo test tsdf_integrate` selects them.

mod support;

use std::collections::BTreeMap;

use memocc_core::bricks::{BrickIndex, TsdfLayers, BRICK_VOXELS};
use memocc_core::tsdf::{Mesh, TsdfConfig, TsdfVolume};
use memocc_core::{ColorImage, Error as CoreError, Frame, Intrinsics, Pose, Semantics};
use memocc_gpu::{Context, Error, GpuTsdf};

const W: u32 = 160;
const H: u32 = 120;
const K: Intrinsics = Intrinsics { fx: 150.0, fy: 150.0, cx: 79.5, cy: 59.5 };
const VOXEL: f32 = 0.04;
const TOL: f32 = 1e-5;

fn config() -> TsdfConfig {
    TsdfConfig { voxel: VOXEL, trunc: 3.0 * VOXEL, ..TsdfConfig::default() }
}

type V3 = [f64; 3];
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn unit(a: V3) -> V3 {
    let l = dot(a, a).sqrt();
    a.map(|c| c / l)
}

fn look_at(eye: V3, target: V3) -> Pose {
    let z = unit(sub(target, eye));
    let up = if z[2].abs() < 0.9 { [0.0, 0.0, -1.0] } else { [0.0, -1.0, 0.0] };
    let x = unit(cross(z, up));
    let y = cross(z, x);
    Pose([[x[0], y[0], z[0], eye[0]], [x[1], y[1], z[1], eye[1]], [x[2], y[2], z[2], eye[2]], [0.0, 0.0, 0.0, 1.0]])
}

/// Depth of a tilted plane and a sphere in front of it, seen from `pose`, so bricks
/// are cut at many angles and the surface crosses brick borders everywhere.
fn render(pose: &Pose) -> Vec<f32> {
    let m = &pose.0;
    let o = [m[0][3], m[1][3], m[2][3]];
    let n = unit([0.2, -0.15, 1.0]);
    let (centre, radius) = ([0.1, 0.05, 0.25], 0.18);
    let mut depth = vec![0.0f32; (W * H) as usize];
    for py in 0..H {
        for px in 0..W {
            let r = [(px as f64 - K.cx as f64) / K.fx as f64, (py as f64 - K.cy as f64) / K.fy as f64, 1.0];
            let d = [0, 1, 2].map(|i| m[i][0] * r[0] + m[i][1] * r[1] + m[i][2] * r[2]);
            let mut best = f64::INFINITY;
            let s = (0.013 - dot(n, o)) / dot(n, d);
            if dot(n, d) < 0.0 && s > 0.0 {
                best = s;
            }
            let oc = sub(o, centre);
            let (a, b, c) = (dot(d, d), dot(oc, d), dot(oc, oc) - radius * radius);
            let disc = b * b - a * c;
            if disc >= 0.0 {
                let s = (-b - disc.sqrt()) / a;
                if s > 0.0 && s < best {
                    best = s;
                }
            }
            if best.is_finite() {
                depth[(py * W + px) as usize] = best as f32;
            }
        }
    }
    depth
}

fn poses() -> Vec<Pose> {
    let n = unit([0.2, -0.15, 1.0]);
    let target = [0.05, -0.03, 0.0];
    [[0.0, 0.0], [0.25, 0.1], [-0.2, 0.15], [0.1, -0.25]]
        .iter()
        .map(|&[a, b]| look_at([target[0] + 1.2 * n[0] + a, target[1] + 1.2 * n[1] + b, target[2] + 1.2 * n[2]], [target[0] + 0.3 * a, target[1] + 0.3 * b, target[2]]))
        .collect()
}

/// A colour image `width` wide (narrower than the depth: voxels beyond it get no colour)
/// with a gradient, so interpolated colours differ per voxel.
fn frame(pose: Pose, depth: Vec<f32>, color_width: Option<u32>) -> Frame {
    let color = color_width.map(|width| ColorImage {
        width,
        height: H,
        intrinsics: K,
        color_from_depth: Pose::IDENTITY,
        rgb: (0..width * H).flat_map(|i| [(i % width * 255 / width) as u8, (i / width * 2) as u8, 77]).collect(),
    });
    Frame { width: W, height: H, intrinsics: K, camera_to_world: pose, depth: Some(depth), semantics: Semantics::None, color }
}

/// Frames with holes of invalid depth, one without colour, one with a narrow colour image.
fn frames() -> Vec<Frame> {
    let bad = [0.0, f32::NAN, f32::INFINITY, -0.5, 65.535, 7.0];
    poses()
        .into_iter()
        .enumerate()
        .map(|(i, pose)| {
            let mut depth = render(&pose);
            if i == 1 {
                for (p, d) in depth.iter_mut().enumerate().filter(|(p, _)| (p / W as usize) % 9 < 3) {
                    *d = bad[p % bad.len()];
                }
            }
            let color = match i {
                2 => None,
                3 => Some(W / 2 + 3),
                _ => Some(W),
            };
            let mut f = frame(pose, depth, color);
            if i == 0 {
                // A colour camera beside the depth camera (3 cm, turned 4 degrees about y).
                let (s, c) = 4f64.to_radians().sin_cos();
                f.color.as_mut().unwrap().color_from_depth = Pose([[c, 0.0, s, -0.03], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]]);
            }
            f
        })
        .collect()
}

type VoxelMap = BTreeMap<[i32; 3], Vec<(f32, f32, u32)>>;

fn voxel_map(index: &BrickIndex, l: &TsdfLayers) -> VoxelMap {
    index
        .brick_map()
        .into_iter()
        .map(|(b, s)| {
            let r = s as usize * BRICK_VOXELS..(s as usize + 1) * BRICK_VOXELS;
            (b, r.map(|v| (l.tsdf[v], l.weight[v], l.color[v])).collect())
        })
        .collect()
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= TOL + TOL * b.abs()
}

fn assert_layers_match(gpu: &GpuTsdf, cpu: &TsdfVolume) {
    let g = voxel_map(&gpu.read_index().unwrap(), &gpu.read_layers().unwrap());
    let c = voxel_map(&cpu.index, &cpu.layers);
    assert_eq!(g.keys().collect::<Vec<_>>(), c.keys().collect::<Vec<_>>(), "allocated brick sets differ");
    let (mut bad, mut observed) = (0, 0);
    for (b, cv) in &c {
        for (i, (x, y)) in g[b].iter().zip(cv).enumerate() {
            observed += (y.1 > 0.0) as usize;
            let ok = close(x.0, y.0) && close(x.1, y.1) && x.2 == y.2;
            if !ok {
                if bad < 5 {
                    eprintln!("brick {b:?} voxel {i}: gpu {x:?} twin {y:?}");
                }
                bad += 1;
            }
        }
    }
    assert_eq!(bad, 0, "{bad} voxels differ");
    assert!(observed > 1000, "only {observed} voxels observed");
}

fn fuse_both(ctx: &Context, config: TsdfConfig, frames: &[Frame]) -> (GpuTsdf, TsdfVolume) {
    let mut gpu = GpuTsdf::new(ctx, config.clone()).unwrap();
    let mut cpu = TsdfVolume::new(config).unwrap();
    for (i, f) in frames.iter().enumerate() {
        let g = gpu.integrate(f, &Pose::IDENTITY).unwrap();
        let c = cpu.integrate(f, &Pose::IDENTITY).unwrap();
        assert_eq!((g.active_bricks, g.new_bricks), (c.active_bricks, c.new_bricks), "frame {i}");
    }
    (gpu, cpu)
}

#[test]
fn tsdf_allocate_gpu_brick_sets_match_the_twin() {
    let Some(ctx) = support::gpu() else { return };
    // Every pixel (stride 1) and Open3D's sampling (the default stride 4) alike.
    let (gpu, cpu) = fuse_both(&ctx, TsdfConfig { alloc_stride: 1, ..config() }, &frames());
    assert_eq!(gpu.brick_map().unwrap().into_keys().collect::<Vec<_>>(), cpu.index.brick_map().into_keys().collect::<Vec<_>>());
    assert_layers_match(&gpu, &cpu);
    let (gpu, cpu) = fuse_both(&ctx, config(), &frames());
    let g: Vec<_> = gpu.brick_map().unwrap().into_keys().collect();
    let c: Vec<_> = cpu.index.brick_map().into_keys().collect();
    assert_eq!(g, c);
    assert_eq!(gpu.bricks(), cpu.bricks());
    // Slots are unique and below the count; coords agree with the keys.
    let index = gpu.read_index().unwrap();
    let mut slots: Vec<u32> = index.brick_map().into_values().collect();
    slots.sort();
    assert_eq!(slots, (0..gpu.bricks()).collect::<Vec<_>>());
    for (b, s) in index.brick_map() {
        assert_eq!(&index.coords[s as usize][..3], &b[..]);
    }
    println!("{} bricks, {:.1} B/voxel", gpu.bricks(), gpu.bytes_per_voxel());
}

#[test]
fn tsdf_allocate_gpu_bands_longer_than_an_invocations_cell_set_match_the_twin() {
    let Some(ctx) = support::gpu() else { return };
    // 4 cm bricks and a 32 cm band: a sample's walk crosses 9-20 bricks, more than the
    // shader's set of 8 distinct bricks an invocation gathers before inserting them, so
    // walks stop and restart mid-sample (every pixel: 8 neighbouring bands per set).
    let long = TsdfConfig { voxel: 0.005, trunc: 0.16, alloc_stride: 1, ..TsdfConfig::default() };
    let (gpu, cpu) = fuse_both(&ctx, long, &frames()[..2]);
    let g: Vec<_> = gpu.brick_map().unwrap().into_keys().collect();
    assert_eq!(g, cpu.index.brick_map().into_keys().collect::<Vec<_>>());
    println!("{} bricks", g.len());
}

#[test]
fn tsdf_allocate_gpu_frame_that_sees_nothing_allocates_nothing() {
    let Some(ctx) = support::gpu() else { return };
    let invalid = [0.0, f32::NAN, f32::INFINITY, -1.0, 65.535, 5.001];
    let depth: Vec<f32> = (0..W * H).map(|i| invalid[i as usize % invalid.len()]).collect();
    let mut gpu = GpuTsdf::new(&ctx, config()).unwrap();
    let stats = gpu.integrate(&frame(poses()[0], depth, Some(W)), &Pose::IDENTITY).unwrap();
    assert_eq!((stats.active_bricks, stats.new_bricks, gpu.bricks()), (0, 0, 0));
    assert!(gpu.brick_map().unwrap().is_empty());
    assert_eq!(gpu.mesh().unwrap(), Mesh::default());
}

#[test]
fn tsdf_allocate_gpu_grows_table_and_pool_without_losing_a_brick() {
    let Some(ctx) = support::gpu() else { return };
    let small = TsdfConfig { table_capacity: 16, pool_capacity: 2, ..config() };
    let mut gpu = GpuTsdf::new(&ctx, small.clone()).unwrap();
    let mut cpu = TsdfVolume::new(small).unwrap();
    let (mut table_growths, mut pool_growths) = (0, 0);
    for f in &frames() {
        let g = gpu.integrate(f, &Pose::IDENTITY).unwrap();
        let c = cpu.integrate(f, &Pose::IDENTITY).unwrap();
        assert_eq!((g.active_bricks, g.new_bricks), (c.active_bricks, c.new_bricks));
        table_growths += g.table_growths;
        pool_growths += g.pool_growths;
    }
    println!("{} bricks; table grew by rerun {table_growths}x, pool {pool_growths}x", gpu.bricks());
    assert!(pool_growths > 0 && table_growths > 0);
    assert_layers_match(&gpu, &cpu);
}

#[test]
fn tsdf_allocate_gpu_refuses_bricks_beyond_the_key_range() {
    let Some(ctx) = support::gpu() else { return };
    let pose = poses()[0];
    let mut gpu = GpuTsdf::new(&ctx, TsdfConfig { origin_brick: [600, 0, 0], ..config() }).unwrap();
    let err = gpu.integrate(&frame(pose, render(&pose), None), &Pose::IDENTITY).unwrap_err();
    assert!(matches!(err, Error::Core(CoreError::BrickOutOfRange { origin: [600, 0, 0], limit: 511, .. })), "{err}");
    println!("{err}");
    // The refused frame left the TSDF untouched.
    let layers = gpu.read_layers().unwrap();
    assert!(layers.weight.iter().all(|&w| w == 0.0));
}

#[test]
fn tsdf_integrate_gpu_layers_match_the_twin() {
    let Some(ctx) = support::gpu() else { return };
    let (gpu, cpu) = fuse_both(&ctx, config(), &frames());
    assert_layers_match(&gpu, &cpu);
    // Voxels without colour exist (the colour-less frame, the narrow colour image).
    let layers = gpu.read_layers().unwrap();
    let uncoloured = layers.weight.iter().zip(&layers.color).filter(|(w, &c)| **w > 0.0 && ((c >> 24) as f32) < **w).count();
    assert!(uncoloured > 0);
}

#[test]
fn tsdf_integrate_gpu_one_frame_ahead_matches_the_twin() {
    // Each call also stages the next frame (`integrate_before`), through pool and table
    // growth; then a call with another frame than the one staged (even one whose depth
    // lies in the same memory, changed) and a staged frame that is invalid: each call
    // fuses its own frame.
    let Some(ctx) = support::gpu() else { return };
    let small = TsdfConfig { table_capacity: 16, pool_capacity: 2, ..config() };
    let (mut gpu, mut cpu) = (GpuTsdf::new(&ctx, small.clone()).unwrap(), TsdfVolume::new(small).unwrap());
    let mut frames = frames();
    for (i, f) in frames.iter().enumerate() {
        let g = match frames.get(i + 1) {
            Some(next) => gpu.integrate_before(f, next, &Pose::IDENTITY).unwrap(),
            None => gpu.integrate(f, &Pose::IDENTITY).unwrap(),
        };
        let c = cpu.integrate(f, &Pose::IDENTITY).unwrap();
        assert_eq!((g.active_bricks, g.new_bricks, g.pool_growths, g.table_growths), (c.active_bricks, c.new_bricks, c.pool_growths, c.table_growths), "frame {i}");
    }
    assert_layers_match(&gpu, &cpu);
    let (first, second) = (frames[0].clone(), frames[1].clone());
    gpu.integrate_before(&first, &frames[2], &Pose::IDENTITY).unwrap();
    cpu.integrate(&first, &Pose::IDENTITY).unwrap();
    // Staged frames[2]; its depth changes in place before the call that fuses it.
    for d in frames[2].depth.as_mut().unwrap().iter_mut().step_by(3) {
        *d *= 0.97;
    }
    let mut invalid = second.clone();
    invalid.depth.as_mut().unwrap().pop();
    gpu.integrate_before(&frames[2], &invalid, &Pose::IDENTITY).unwrap();
    cpu.integrate(&frames[2], &Pose::IDENTITY).unwrap();
    assert!(gpu.integrate(&invalid, &Pose::IDENTITY).is_err() && cpu.integrate(&invalid, &Pose::IDENTITY).is_err());
    gpu.integrate_before(&second, &first, &Pose::IDENTITY).unwrap();
    cpu.integrate(&second, &Pose::IDENTITY).unwrap();
    gpu.integrate(&frames[3], &Pose::IDENTITY).unwrap();
    cpu.integrate(&frames[3], &Pose::IDENTITY).unwrap();
    assert_layers_match(&gpu, &cpu);
}

#[test]
fn tsdf_integrate_gpu_profiled_matches_and_times() {
    let Some(ctx) = support::gpu() else { return };
    let frames = frames();
    let mut gpu = GpuTsdf::new(&ctx, config()).unwrap();
    let mut cpu = TsdfVolume::new(config()).unwrap();
    for f in &frames {
        let (s, t) = gpu.integrate_profiled(f, &Pose::IDENTITY).unwrap();
        assert_eq!(s, cpu.integrate(f, &Pose::IDENTITY).unwrap());
        println!("allocate {:?}, integrate {:?}", t.allocate, t.integrate);
    }
    assert_layers_match(&gpu, &cpu);
}

/// Vertices as sorted (position, normal, colour); triangles as sorted position triples
/// rotated to start at their least vertex (winding kept).
fn mesh_sets(m: &Mesh) -> (Vec<([f32; 3], [f32; 3], [u8; 3])>, Vec<[[i64; 3]; 3]>) {
    let q = |p: [f32; 3]| p.map(|c| (c as f64 * 1e4).round() as i64);
    let mut v: Vec<_> = (0..m.positions.len()).map(|i| (m.positions[i], m.normals[i], m.colors[i])).collect();
    v.sort_by_key(|x| q(x.0));
    let mut t: Vec<[[i64; 3]; 3]> = m
        .triangles
        .iter()
        .map(|tri| {
            let p = tri.map(|i| q(m.positions[i as usize]));
            let first = (0..3).min_by_key(|&k| p[k]).unwrap();
            [p[first], p[(first + 1) % 3], p[(first + 2) % 3]]
        })
        .collect();
    t.sort();
    (v, t)
}

fn assert_meshes_match(g: &Mesh, c: &Mesh) {
    assert_eq!((g.positions.len(), g.triangles.len()), (c.positions.len(), c.triangles.len()), "vertex / triangle counts");
    let (gv, gt) = mesh_sets(g);
    let (cv, ct) = mesh_sets(c);
    for (a, b) in gv.iter().zip(&cv) {
        assert!((0..3).all(|k| (a.0[k] - b.0[k]).abs() <= 1e-5), "vertex {a:?} vs {b:?}");
        assert!((0..3).all(|k| (a.1[k] - b.1[k]).abs() <= 1e-4), "normal {a:?} vs {b:?}");
        assert!((0..3).all(|k| a.2[k].abs_diff(b.2[k]) <= 1), "colour {a:?} vs {b:?}");
    }
    assert!(gt == ct, "triangle sets differ");
    for t in &g.triangles {
        assert!(t.iter().all(|&i| (i as usize) < g.positions.len()));
    }
}

#[test]
fn marching_cubes_gpu_mesh_matches_the_twin() {
    let Some(ctx) = support::gpu() else { return };
    let (gpu, cpu) = fuse_both(&ctx, config(), &frames());
    let (g, c) = (gpu.mesh().unwrap(), cpu.mesh());
    println!("{} vertices, {} triangles", g.positions.len(), g.triangles.len());
    assert!(c.triangles.len() > 1000);
    assert_meshes_match(&g, &c);
}

#[test]
fn tsdf_integrate_gpu_redkitchen_frames_match_the_twin() {
    use memocc_io::{FrameFolder, FrameSource, SourceOptions};
    let Some(ctx) = support::gpu() else { return };
    let Some(dir) = support::shared_data("7scenes-redkitchen") else { return };
    let folder = FrameFolder::open(&dir, &SourceOptions::default()).unwrap();
    let sfw = folder.scene_from_world();
    let config = TsdfConfig::default();
    let mut gpu = GpuTsdf::new(&ctx, config.clone()).unwrap();
    let mut cpu = TsdfVolume::new(config).unwrap();
    for i in [0, 20, 40] {
        let f = folder.load(i).unwrap();
        let g = gpu.integrate(&f, &sfw).unwrap();
        let c = cpu.integrate(&f, &sfw).unwrap();
        assert_eq!((g.active_bricks, g.new_bricks), (c.active_bricks, c.new_bricks), "frame {i}");
    }
    assert_layers_match(&gpu, &cpu);
    assert_meshes_match(&gpu.mesh().unwrap(), &cpu.mesh());
}

/// Allocation at stride 4 (Open3D's sampling, the default) on real frames: the share of
/// depth points (every pixel of each frame, after the frame is fused) that lie in an
/// allocated brick must be at least 99.9 %; at stride 1 it is 100 %.
#[test]
fn tsdf_allocate_stride_4_covers_the_redkitchen_depth_points() {
    use memocc_io::{FrameFolder, FrameSource, SourceOptions};
    let Some(dir) = support::shared_data("7scenes-redkitchen") else { return };
    let folder = FrameFolder::open(&dir, &SourceOptions::default()).unwrap();
    let sfw = folder.scene_from_world();
    for (voxel, stride) in [(0.048, 4), (0.02, 4), (0.048, 1)] {
        let config = TsdfConfig { voxel, alloc_stride: stride, ..TsdfConfig::default() };
        let mut cpu = TsdfVolume::new(config.clone()).unwrap();
        let (mut inside, mut total) = (0usize, 0usize);
        for i in [0, 20, 40, 60, 80] {
            let f = folder.load(i).unwrap();
            // A fresh volume per frame: only this frame's allocation counts.
            let mut one = TsdfVolume::new(config.clone()).unwrap();
            one.integrate(&f, &sfw).unwrap();
            cpu.integrate(&f, &sfw).unwrap();
            let p = memocc_core::tsdf::TsdfParams::new(&config, &one.index, &f, &sfw, 1);
            let depth = f.sanitized_depth(config.depth_max);
            let k = f.intrinsics;
            for (pixel, &d) in depth.iter().enumerate() {
                // Sanitised: 0 where invalid, never NaN.
                if d <= 0.0 {
                    continue;
                }
                let (px, py) = ((pixel as u32 % f.width) as f32, (pixel as u32 / f.width) as f32);
                let s = Pose::apply_rows(&p.scene_from_camera, [(px - k.cx) / k.fx * d, (py - k.cy) / k.fy * d, d]);
                total += 1;
                inside += one.index.lookup(s.map(|c| (c * p.voxel[3]).floor() as i32)).is_some() as usize;
            }
        }
        let share = inside as f64 / total as f64;
        println!("voxel {voxel} m, stride {stride}: {inside} of {total} depth points in allocated bricks ({:.4} %), {} bricks after 5 frames", 100.0 * share, cpu.bricks());
        if stride == 1 {
            assert_eq!(inside, total);
        } else {
            assert!(share >= 0.999, "only {:.4} % of the depth points lie in allocated bricks", 100.0 * share);
        }
    }
}
