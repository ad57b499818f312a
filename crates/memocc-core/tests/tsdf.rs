//! The geometry layer's CPU twins on analytic scenes: a tilted plane and a sphere seen
//! by depth maps computed by ray intersection. Run in release mode. Test names start with
//! the pass they exercise (`tsdf_allocate_`, `tsdf_integrate_`, `marching_cubes_`).

use std::collections::{BTreeMap, HashMap, HashSet};

use memocc_core::bricks::{local_coords, unpack_color, BrickIndex, TsdfLayers, BRICK_VOXELS};
use memocc_core::cpu::marching_cubes::marching_cubes;
use memocc_core::cpu::tsdf_allocate::walk_bricks;
use memocc_core::tsdf::{Mesh, TsdfConfig, TsdfParams, TsdfVolume};
use memocc_core::{ColorImage, Error, Frame, Intrinsics, Pose, Semantics};

const W: u32 = 320;
const H: u32 = 240;
const K: Intrinsics = Intrinsics { fx: 300.0, fy: 300.0, cx: 159.5, cy: 119.5 };
/// The known-answer scenes use a truncation of three voxels, so both voxels around the
/// surface stay inside the band unclamped (at the seed's 5 cm over 4.8 cm the front
/// voxel of a tilted surface clamps and the crossing moves by design, not by error).
const VOXEL: f32 = 0.04;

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
fn f64s(p: [f32; 3]) -> V3 {
    p.map(|c| c as f64)
}

/// Camera-to-world pose of an OpenCV camera at `eye` looking at `target`.
fn look_at(eye: V3, target: V3) -> Pose {
    let z = unit(sub(target, eye));
    let up = if z[2].abs() < 0.9 { [0.0, 0.0, -1.0] } else { [0.0, -1.0, 0.0] };
    let x = unit(cross(z, up));
    let y = cross(z, x);
    Pose([[x[0], y[0], z[0], eye[0]], [x[1], y[1], z[1], eye[1]], [x[2], y[2], z[2], eye[2]], [0.0, 0.0, 0.0, 1.0]])
}

#[derive(Clone, Copy)]
enum Surface {
    /// n . x = c, seen from the side n points to.
    Plane { n: V3, c: f64 },
    Sphere { centre: V3, radius: f64 },
}

impl Surface {
    /// Ray parameter of the first hit of `o + s d`.
    fn hit(&self, o: V3, d: V3) -> Option<f64> {
        match *self {
            Surface::Plane { n, c } => {
                let s = (c - dot(n, o)) / dot(n, d);
                (dot(n, d) < 0.0 && s > 0.0).then_some(s)
            }
            Surface::Sphere { centre, radius } => {
                let oc = sub(o, centre);
                let (a, b, cc) = (dot(d, d), dot(oc, d), dot(oc, oc) - radius * radius);
                let disc = b * b - a * cc;
                (disc >= 0.0).then(|| (-b - disc.sqrt()) / a).filter(|&s| s > 0.0)
            }
        }
    }

    fn distance(&self, p: V3) -> f64 {
        match *self {
            Surface::Plane { n, c } => dot(n, p) - c,
            Surface::Sphere { centre, radius } => dot(sub(p, centre), sub(p, centre)).sqrt() - radius,
        }
    }

    fn normal(&self, p: V3) -> V3 {
        match *self {
            Surface::Plane { n, .. } => n,
            Surface::Sphere { centre, .. } => unit(sub(p, centre)),
        }
    }
}

/// The depth map of `surface` (0 where the ray misses): with `r = ((px-cx)/fx, (py-cy)/fy, 1)`
/// the hit is at `s r` in the camera, so its depth is `s`.
fn render(surface: Surface, pose: &Pose) -> Vec<f32> {
    let m = &pose.0;
    let o = [m[0][3], m[1][3], m[2][3]];
    let mut depth = vec![0.0f32; (W * H) as usize];
    for py in 0..H {
        for px in 0..W {
            let r = [(px as f64 - K.cx as f64) / K.fx as f64, (py as f64 - K.cy as f64) / K.fy as f64, 1.0];
            let d = [0, 1, 2].map(|i| m[i][0] * r[0] + m[i][1] * r[1] + m[i][2] * r[2]);
            if let Some(s) = surface.hit(o, d) {
                depth[(py * W + px) as usize] = s as f32;
            }
        }
    }
    depth
}

fn frame(pose: Pose, depth: Vec<f32>, color: Option<(u32, [u8; 3])>) -> Frame {
    let color = color.map(|(width, rgb)| ColorImage {
        width,
        height: H,
        intrinsics: K,
        color_from_depth: Pose::IDENTITY,
        rgb: (0..width * H).flat_map(|_| rgb).collect(),
    });
    Frame { width: W, height: H, intrinsics: K, camera_to_world: pose, depth: Some(depth), semantics: Semantics::None, color }
}

fn plane() -> Surface {
    Surface::Plane { n: unit([0.2, -0.15, 1.0]), c: 0.013 }
}

fn plane_poses() -> Vec<Pose> {
    let Surface::Plane { n, .. } = plane() else { unreachable!() };
    let target = [0.05, -0.03, 0.0];
    [[0.0, 0.0], [0.25, 0.1], [-0.2, 0.15], [0.1, -0.25]]
        .iter()
        .map(|&[a, b]| {
            let eye = [target[0] + 1.2 * n[0] + a, target[1] + 1.2 * n[1] + b, target[2] + 1.2 * n[2]];
            look_at(eye, [target[0] + 0.3 * a, target[1] + 0.3 * b, target[2]])
        })
        .collect()
}

const SPHERE: Surface = Surface::Sphere { centre: [0.1, 0.05, 0.02], radius: 0.3 };
/// Where the sphere's cameras sit, around this direction from the centre.
const SPHERE_AXIS: V3 = [0.0, 0.0, 1.0];

fn sphere_poses() -> Vec<Pose> {
    let Surface::Sphere { centre, .. } = SPHERE else { unreachable!() };
    [[0.0, 0.0], [0.35, 0.0], [-0.3, 0.2], [0.1, -0.35], [-0.15, -0.3]]
        .iter()
        .map(|&[a, b]| {
            let dir = unit([SPHERE_AXIS[0] + a, SPHERE_AXIS[1] + b, SPHERE_AXIS[2]]);
            look_at([centre[0] + 1.0 * dir[0], centre[1] + 1.0 * dir[1], centre[2] + 1.0 * dir[2]], centre)
        })
        .collect()
}

fn fuse(config: TsdfConfig, surface: Surface, poses: &[Pose]) -> TsdfVolume {
    let mut volume = TsdfVolume::new(config).unwrap();
    for pose in poses {
        volume.integrate(&frame(*pose, render(surface, pose), None), &Pose::IDENTITY).unwrap();
    }
    volume
}

fn voxel_centre(b: [i32; 3], l: [u32; 3]) -> V3 {
    std::array::from_fn(|a| (b[a] as f32 * 8.0 * VOXEL + (l[a] as f32 + 0.5) * VOXEL) as f64)
}

/// Every zero crossing between two observed neighbouring voxels, with the surface's
/// normal there.
fn zero_crossings(volume: &TsdfVolume) -> Vec<V3> {
    let (index, layers) = (&volume.index, &volume.layers);
    let mut out = Vec::new();
    for (b, slot) in index.brick_map() {
        for local in 0..BRICK_VOXELS {
            let v = slot as usize * BRICK_VOXELS + local;
            if layers.weight[v] == 0.0 {
                continue;
            }
            let l = local_coords(local);
            for axis in 0..3 {
                let mut g: [i32; 3] = std::array::from_fn(|a| b[a] * 8 + l[a] as i32);
                g[axis] += 1;
                let nb = g.map(|c| c.div_euclid(8));
                let Some(ns) = index.lookup(nb) else { continue };
                let w = ns as usize * BRICK_VOXELS + memocc_core::bricks::local_index(g.map(|c| c.rem_euclid(8) as u32));
                let (fa, fb) = (layers.tsdf[v], layers.tsdf[w]);
                if layers.weight[w] == 0.0 || (fa < 0.0) == (fb < 0.0) {
                    continue;
                }
                let mut p = voxel_centre(b, l);
                p[axis] += (fa / (fa - fb)) as f64 * VOXEL as f64;
                out.push(p);
            }
        }
    }
    out
}

/// Largest distance from the surface, in voxels, over the points the filter keeps.
fn worst(points: &[V3], surface: Surface, keep: impl Fn(V3) -> bool) -> (f64, usize) {
    let kept: Vec<&V3> = points.iter().filter(|&&p| keep(p)).collect();
    let worst = kept.iter().map(|&&p| surface.distance(p).abs()).fold(0.0, f64::max);
    (worst / VOXEL as f64, kept.len())
}

/// Sphere points whose normal is within 30 degrees of the cameras' axis: every camera
/// (at most 25 degrees off it) sees them at under 55 degrees. Projective distances of
/// grazing views exceed the band and clamp, which moves crossings by design.
fn facing_cameras(p: V3) -> bool {
    dot(SPHERE.normal(p), SPHERE_AXIS) > 30f64.to_radians().cos()
}

#[test]
fn tsdf_integrate_plane_zero_crossings_within_a_tenth_of_a_voxel() {
    let volume = fuse(config(), plane(), &plane_poses());
    let (worst, n) = worst(&zero_crossings(&volume), plane(), |_| true);
    println!("plane: {n} zero crossings, worst {worst:.4} voxel, {} bricks", volume.bricks());
    assert!(n > 800, "only {n} crossings");
    assert!(worst <= 0.1, "a zero crossing lies {worst:.4} voxel from the plane");
}

#[test]
fn tsdf_integrate_sphere_zero_crossings_within_a_tenth_of_a_voxel() {
    let volume = fuse(config(), SPHERE, &sphere_poses());
    let (worst, n) = worst(&zero_crossings(&volume), SPHERE, facing_cameras);
    println!("sphere: {n} zero crossings facing the cameras, worst {worst:.4} voxel");
    assert!(n > 40, "only {n} crossings");
    assert!(worst <= 0.1, "a zero crossing lies {worst:.4} voxel from the sphere");
}

#[test]
fn marching_cubes_plane_vertices_within_a_tenth_of_a_voxel() {
    let volume = fuse(config(), plane(), &plane_poses());
    let mesh = volume.mesh();
    let (worst, n) = worst(&mesh.positions.iter().map(|&p| f64s(p)).collect::<Vec<_>>(), plane(), |_| true);
    println!("plane mesh: {n} vertices, {} triangles, worst {worst:.4} voxel", mesh.triangles.len());
    assert!(worst <= 0.1, "a vertex lies {worst:.4} voxel from the plane");
    let Surface::Plane { n: normal, .. } = plane() else { unreachable!() };
    let off = mesh.normals.iter().filter(|&&m| dot(f64s(m), normal) < 0.95).count();
    assert!(off * 100 <= mesh.normals.len(), "{off} of {} vertex normals are more than 18 degrees off", mesh.normals.len());
}

#[test]
fn marching_cubes_sphere_vertices_within_a_tenth_of_a_voxel() {
    let volume = fuse(config(), SPHERE, &sphere_poses());
    let mesh = volume.mesh();
    let points: Vec<V3> = mesh.positions.iter().map(|&p| f64s(p)).collect();
    let (worst, n) = worst(&points, SPHERE, facing_cameras);
    println!("sphere mesh: {n} vertices facing the cameras, worst {worst:.4} voxel");
    assert!(n > 40, "only {n} vertices");
    assert!(worst <= 0.1, "a vertex lies {worst:.4} voxel from the sphere");
    for (p, m) in points.iter().zip(&mesh.normals) {
        if facing_cameras(*p) {
            assert!(dot(f64s(*m), SPHERE.normal(*p)) > 0.9, "normal {m:?} at {p:?}");
        }
    }
    outward_winding(&mesh, |p| SPHERE.normal(p), facing_cameras);
}

/// Every kept triangle's geometric normal points into free space.
fn outward_winding(mesh: &Mesh, normal: impl Fn(V3) -> V3, keep: impl Fn(V3) -> bool) {
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| f64s(mesh.positions[i as usize]));
        if !keep(a) {
            continue;
        }
        let n = cross(sub(b, a), sub(c, a));
        assert!(dot(n, normal(a)) > 0.0, "triangle {t:?} faces the inside");
    }
}

#[test]
fn marching_cubes_plane_across_brick_borders_is_watertight() {
    let volume = fuse(config(), plane(), &plane_poses());
    let mesh = volume.mesh();
    // A disc well inside every camera's view: any crack there leaves an edge used once.
    let centre = [0.05, -0.03, 0.0];
    let inside = |p: V3| dot(sub(p, centre), sub(p, centre)).sqrt() < 0.35;
    let mut uses: HashMap<(u32, u32), u32> = HashMap::new();
    let mut bricks = HashSet::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
        bricks.insert(mesh.positions[t[0] as usize].map(|c| (c / (8.0 * VOXEL)).floor() as i32));
    }
    let mut interior = 0;
    for (&(a, b), &n) in &uses {
        assert!(n <= 2, "edge {a}-{b} is shared by {n} triangles");
        if inside(f64s(mesh.positions[a as usize])) && inside(f64s(mesh.positions[b as usize])) {
            interior += 1;
            let (pa, pb) = (mesh.positions[a as usize], mesh.positions[b as usize]);
            assert_eq!(n, 2, "crack: edge {pa:?}-{pb:?} inside the disc has one triangle");
        }
    }
    assert!(interior > 500 && bricks.len() > 8, "{interior} interior edges over {} bricks", bricks.len());
    let Surface::Plane { n, .. } = plane() else { unreachable!() };
    outward_winding(&mesh, |_| n, |_| true);
}

#[test]
fn tsdf_allocate_frame_that_sees_nothing_allocates_nothing() {
    let pose = plane_poses()[0];
    let mut volume = TsdfVolume::new(config()).unwrap();
    let invalid = [0.0, f32::NAN, f32::INFINITY, -1.0, 65.535, 5.001];
    let depth: Vec<f32> = (0..W * H).map(|i| invalid[i as usize % invalid.len()]).collect();
    let stats = volume.integrate(&frame(pose, depth, Some((W, [9, 9, 9]))), &Pose::IDENTITY).unwrap();
    assert_eq!((stats.active_bricks, stats.new_bricks, volume.bricks()), (0, 0, 0));
    assert!(volume.index.brick_map().is_empty());
    assert_eq!(volume.mesh(), Mesh::default());
}

#[test]
fn tsdf_allocate_marks_every_brick_the_band_crosses() {
    // The DDA against dense sampling of the same segments.
    let mut seed = 12345u64;
    let mut rand = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32 * 6.0 - 3.0
    };
    for _ in 0..2000 {
        let a = [rand(), rand(), rand()];
        let b = [a[0] + rand() * 0.5, a[1] + rand() * 0.5, a[2] + rand() * 0.5];
        let mut cells = Vec::new();
        walk_bricks(a, b, |c| cells.push(c));
        assert_eq!(cells[0], a.map(|v| v.floor() as i32));
        assert_eq!(*cells.last().unwrap(), b.map(|v| v.floor() as i32));
        for w in cells.windows(2) {
            let d: i32 = (0..3).map(|k| (w[0][k] - w[1][k]).abs()).sum();
            assert_eq!(d, 1, "cells {:?} -> {:?} are not face neighbours", w[0], w[1]);
        }
        let set: HashSet<[i32; 3]> = cells.iter().copied().collect();
        for i in 0..=4000 {
            let t = i as f32 / 4000.0;
            let p: [f32; 3] = std::array::from_fn(|k| a[k] + t * (b[k] - a[k]));
            let c = p.map(|v| v.floor() as i32);
            // Sampling may land a hair across a corner the exact segment misses by 1e-6.
            let near_corner = p.iter().filter(|v| (*v - v.round()).abs() < 1e-4).count() >= 2;
            assert!(set.contains(&c) || near_corner, "segment {a:?}-{b:?} passes {c:?}, the DDA misses it");
        }
    }
    // And on a frame, at allocation stride 1: every point of every pixel's band lies in
    // an allocated brick.
    let pose = plane_poses()[1];
    let depth = render(plane(), &pose);
    let mut volume = TsdfVolume::new(TsdfConfig { alloc_stride: 1, ..config() }).unwrap();
    volume.integrate(&frame(pose, depth.clone(), None), &Pose::IDENTITY).unwrap();
    let p = TsdfParams::new(&volume.config, &volume.index, &frame(pose, vec![], None), &Pose::IDENTITY, 1);
    for (pixel, &d) in depth.iter().enumerate().step_by(37) {
        let (px, py) = ((pixel as u32 % W) as f32, (pixel as u32 / W) as f32);
        for i in 0..=20 {
            let z = d - p.tsdf[0] + 2.0 * p.tsdf[0] * i as f32 / 20.0;
            let s = Pose::apply_rows(&p.scene_from_camera, [(px - K.cx) / K.fx * z, (py - K.cy) / K.fy * z, z]);
            let b = s.map(|c| (c * p.voxel[3]).floor() as i32);
            assert!(volume.index.lookup(b).is_some(), "pixel {pixel} depth {z}: brick {b:?} missing");
        }
    }
}

/// Brick coordinates to (tsdf, weight, colour) of all 512 voxels.
type VoxelMap = BTreeMap<[i32; 3], Vec<(f32, f32, u32)>>;

fn voxel_map(volume: &TsdfVolume) -> VoxelMap {
    let l = &volume.layers;
    volume
        .index
        .brick_map()
        .into_iter()
        .map(|(b, s)| {
            let r = s as usize * BRICK_VOXELS..(s as usize + 1) * BRICK_VOXELS;
            (b, r.map(|v| (l.tsdf[v], l.weight[v], l.color[v])).collect())
        })
        .collect()
}

#[test]
fn tsdf_allocate_grows_table_and_pool_without_losing_a_brick() {
    let poses = plane_poses();
    let small = TsdfConfig { table_capacity: 16, pool_capacity: 2, ..config() };
    let mut grown = TsdfVolume::new(small).unwrap();
    let mut reference = TsdfVolume::new(TsdfConfig { table_capacity: 1 << 16, pool_capacity: 1 << 12, ..config() }).unwrap();
    let (mut table_growths, mut pool_growths) = (0, 0);
    for (i, pose) in poses.iter().enumerate() {
        let f = frame(*pose, render(plane(), pose), Some((W, [10 * i as u8, 20, 30])));
        let s = grown.integrate(&f, &Pose::IDENTITY).unwrap();
        let r = reference.integrate(&f, &Pose::IDENTITY).unwrap();
        assert_eq!(s.active_bricks, r.active_bricks);
        assert_eq!(s.new_bricks, r.new_bricks);
        assert_eq!(r.table_growths + r.pool_growths, 0);
        table_growths += s.table_growths;
        pool_growths += s.pool_growths;
    }
    println!("{} bricks; small index grew its table by rerun {table_growths}x, its pool {pool_growths}x, to {} entries", grown.bricks(), grown.index.capacity());
    assert!(pool_growths > 0 && table_growths + (grown.index.capacity() > 16) as u32 > 0);
    assert_eq!(grown.bricks(), reference.bricks());
    assert!(voxel_map(&grown) == voxel_map(&reference), "the grown volume differs from the reference");
    let sorted = |m: &Mesh| {
        let mut v: Vec<[u32; 3]> = m.positions.iter().map(|p| p.map(f32::to_bits)).collect();
        v.sort();
        v
    };
    let (a, b) = (grown.mesh(), reference.mesh());
    assert_eq!(a.triangles.len(), b.triangles.len());
    assert_eq!(sorted(&a), sorted(&b));
}

#[test]
fn tsdf_allocate_refuses_bricks_beyond_the_key_range() {
    let pose = plane_poses()[0];
    let mut volume = TsdfVolume::new(TsdfConfig { origin_brick: [600, 0, 0], ..config() }).unwrap();
    let err = volume.integrate(&frame(pose, render(plane(), &pose), None), &Pose::IDENTITY).unwrap_err();
    assert!(matches!(err, Error::BrickOutOfRange { origin: [600, 0, 0], limit: 511, .. }), "{err}");
    println!("{err}");
    let mut index = BrickIndex::new([0, 0, 0], 16, 1).unwrap();
    assert!(index.insert([511, -511, 0]).is_ok());
    assert!(matches!(index.insert([512, 0, 0]), Err(Error::BrickOutOfRange { .. })));
    assert!(matches!(index.insert([0, -512, 0]), Err(Error::BrickOutOfRange { .. })));
}

#[test]
fn tsdf_integrate_skips_invalid_depth_pixels() {
    let pose = plane_poses()[2];
    let depth = render(plane(), &pose);
    let mut holes = depth.clone();
    let bad = [0.0, f32::NAN, f32::INFINITY, -0.5, 65.535, 7.0];
    for py in 60..180 {
        for px in 100..200 {
            holes[(py * W + px) as usize] = bad[(px + py) as usize % bad.len()];
        }
    }
    let run = |d: Vec<f32>| {
        let mut v = TsdfVolume::new(config()).unwrap();
        v.integrate(&frame(pose, d, None), &Pose::IDENTITY).unwrap();
        v
    };
    let (full, holed) = (run(depth), run(holes));
    let (full_map, holed_map) = (voxel_map(&full), voxel_map(&holed));
    let p = TsdfParams::new(&holed.config, &holed.index, &frame(pose, vec![], None), &Pose::IDENTITY, 1);
    let (mut same, mut skipped) = (0, 0);
    for (b, voxels) in &holed_map {
        for (local, &(t, w, _)) in voxels.iter().enumerate() {
            let c = Pose::apply_rows(&p.camera_from_scene, voxel_centre(*b, local_coords(local)).map(|x| x as f32));
            let px = (K.fx * c[0] / c[2] + K.cx + 0.5).floor();
            let py = (K.fy * c[1] / c[2] + K.cy + 0.5).floor();
            let in_hole = (100.0..200.0).contains(&px) && (60.0..180.0).contains(&py);
            if in_hole {
                assert_eq!(w, 0.0, "a voxel on an invalid pixel ({px}, {py}) was integrated");
                skipped += 1;
            } else if w > 0.0 {
                let full_v = full_map[b][local];
                assert_eq!((t, w), (full_v.0, full_v.1));
                same += 1;
            }
        }
    }
    println!("{same} voxels as without holes, {skipped} voxels on invalid pixels skipped");
    assert!(same > 1000 && skipped > 100);
}

#[test]
fn tsdf_integrate_colour_running_average_and_invalid_colour() {
    let pose = plane_poses()[0];
    let depth = render(plane(), &pose);
    let mut coloured = TsdfVolume::new(config()).unwrap();
    coloured.integrate(&frame(pose, depth.clone(), Some((W, [200, 100, 50]))), &Pose::IDENTITY).unwrap();
    // The second colour image is half as wide: voxels seen right of it keep one sample.
    coloured.integrate(&frame(pose, depth.clone(), Some((W / 2, [100, 50, 250]))), &Pose::IDENTITY).unwrap();
    let mut plain = TsdfVolume::new(config()).unwrap();
    for _ in 0..2 {
        plain.integrate(&frame(pose, depth.clone(), None), &Pose::IDENTITY).unwrap();
    }
    let (c, g) = (voxel_map(&coloured), voxel_map(&plain));
    assert_eq!(c.keys().collect::<Vec<_>>(), g.keys().collect::<Vec<_>>());
    let (mut both, mut one) = (0, 0);
    for (b, voxels) in &c {
        for (local, &(t, w, color)) in voxels.iter().enumerate() {
            let (gt, gw, g_color) = g[b][local];
            assert_eq!((t, w), (gt, gw), "colour changed the TSDF");
            assert_eq!(g_color, 0, "a frame without colour wrote colour");
            match unpack_color(color) {
                (rgb, 2) => {
                    assert_eq!(rgb, [150, 75, 150]);
                    both += 1;
                }
                (rgb, 1) => {
                    assert_eq!((rgb, w), ([200, 100, 50], 2.0));
                    one += 1;
                }
                (_, n) => assert_eq!((n, w), (0, 0.0)),
            }
        }
    }
    println!("{both} voxels averaged two colours, {one} kept one (outside the second image)");
    assert!(both > 1000 && one > 1000);
    let mesh = plain.mesh();
    assert!(!mesh.colors.is_empty() && mesh.colors.iter().all(|&c| c == [0, 0, 0]));
}

#[test]
fn marching_cubes_emits_nothing_next_to_unobserved_voxels_or_missing_bricks() {
    // One brick, TSDF of the plane x = 3.3 voxels (exactly linear), all observed but one voxel.
    let mut index = BrickIndex::new([0, 0, 0], 16, 1).unwrap();
    let slot = index.insert([0, 0, 0]).unwrap() as usize;
    let mut layers = TsdfLayers::new(index.pool_capacity);
    let plane_x = 3.3 * VOXEL;
    for local in 0..BRICK_VOXELS {
        let x = voxel_centre([0, 0, 0], local_coords(local))[0] as f32;
        layers.tsdf[slot * BRICK_VOXELS + local] = (x - plane_x) / (3.0 * VOXEL);
        layers.weight[slot * BRICK_VOXELS + local] = 1.0;
    }
    let hole = memocc_core::bricks::local_index([3, 4, 4]);
    let p = TsdfParams::for_mesh(&config(), &index);
    let full = marching_cubes(&p, &index, &layers);
    layers.weight[slot * BRICK_VOXELS + hole] = 0.0;
    let holed = marching_cubes(&p, &index, &layers);
    // 7 x 7 cubes of the plane (the last layer has no +y/+z neighbour brick), 2 triangles each.
    assert_eq!(full.triangles.len(), 7 * 7 * 2);
    assert_eq!(holed.triangles.len(), (7 * 7 - 4) * 2);
    let h = voxel_centre([0, 0, 0], local_coords(hole));
    for m in [&full, &holed] {
        for (i, p) in m.positions.iter().enumerate() {
            assert!((p[0] - plane_x).abs() < 1e-5, "vertex {p:?} is off the plane");
            assert!(p[1] <= 7.5 * VOXEL + 1e-6 && p[2] <= 7.5 * VOXEL + 1e-6, "a vertex {p:?} reaches into a missing brick");
            assert!(dot(f64s(m.normals[i]), [1.0, 0.0, 0.0]) > 0.999);
        }
        outward_winding(m, |_| [1.0, 0.0, 0.0], |_| true);
    }
    assert!(holed.positions.iter().all(|&q| dot(sub(f64s(q), h), sub(f64s(q), h)).sqrt() > 0.99 * VOXEL as f64));
}

#[test]
fn tsdf_integrate_raw_depth_fuses_as_its_sanitised_copy() {
    // The twins (and shaders) read depth as it comes and test `0 < d <= depth_max`:
    // NaN, infinities, negatives and far values must fuse exactly as their sanitised 0.
    let pose = sphere_poses()[0];
    let mut raw = render(SPHERE, &pose);
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, 5.5, 65.535];
    for (i, d) in raw.iter_mut().enumerate().filter(|(i, _)| i % 7 == 0) {
        *d = bad[(i / 7) % bad.len()];
    }
    let f = frame(pose, raw, Some((W, [200, 100, 50])));
    let clean = Frame { depth: Some(f.sanitized_depth(config().depth_max)), ..f.clone() };
    let mut a = TsdfVolume::new(config()).unwrap();
    let mut b = TsdfVolume::new(config()).unwrap();
    a.integrate(&f, &Pose::IDENTITY).unwrap();
    b.integrate(&clean, &Pose::IDENTITY).unwrap();
    assert!(a.bricks() > 0);
    assert_eq!(a.index.table, b.index.table);
    assert_eq!(a.layers, b.layers);
}

#[test]
fn tsdf_integrate_pack_rgb_packs_every_pixel() {
    use memocc_core::cpu::tsdf_integrate::pack_rgb;
    for n in [1usize, 2, 3, 4, 5, 7, 8, 33] {
        let bytes: Vec<u8> = (0..3 * n).map(|i| (i * 37 + 11) as u8).collect();
        let words = pack_rgb(&bytes);
        assert_eq!(words.len(), n);
        for (i, c) in bytes.chunks_exact(3).enumerate() {
            assert_eq!(words[i], c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16, "pixel {i} of {n}");
        }
    }
}

/// The colour camera's own pose: a colour camera turned away or far to the side sees
/// none of the voxels, which keep their TSDF and get no colour; beside the depth camera
/// it colours them.
#[test]
fn tsdf_integrate_colour_goes_through_the_colour_extrinsics() {
    let pose = plane_poses()[0];
    let depth = render(plane(), &pose);
    let coloured = |color_from_depth: Pose| {
        let mut f = frame(pose, depth.clone(), Some((W, [10, 20, 30])));
        f.color.as_mut().unwrap().color_from_depth = color_from_depth;
        let mut v = TsdfVolume::new(config()).unwrap();
        v.integrate(&f, &Pose::IDENTITY).unwrap();
        let seen = v.layers.weight.iter().filter(|&&w| w > 0.0).count();
        let with_colour = v.layers.color.iter().filter(|&&c| unpack_color(c).1 > 0).count();
        (seen, with_colour)
    };
    let mut beside = Pose::IDENTITY;
    beside.0[0][3] = -0.02;
    let (seen, near) = coloured(beside);
    assert!(seen > 1000 && near * 10 > seen * 8, "{near} of {seen} voxels coloured by a camera 2 cm aside");
    let turned = Pose([[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]);
    let mut far = Pose::IDENTITY;
    far.0[0][3] = 10.0;
    for other in [turned, far] {
        assert_eq!(coloured(other), (seen, 0), "{other:?}");
    }
}
