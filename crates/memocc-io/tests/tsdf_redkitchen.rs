//! The geometry layer's CPU twins on real frames: the first 300 frames of 7-Scenes
//! redkitchen (../shared/data, see its README) at the seed pipeline's 4.8 cm voxels and
//! 5 cm truncation; mesh vertices must lie within one voxel of the depth points (99.9 %
//! of them; none beyond 1.5 voxels, see the comment at the bound).
//! In CI (`CI=true`) missing data fails the test; locally it says why it skips.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use memocc_core::tsdf::{TsdfConfig, TsdfVolume};
use memocc_io::{FrameFolder, FrameSource, SourceOptions};

const FRAMES: usize = 300;
/// Depth points are taken every STRIDE pixels in x and y (about 1 cm apart at 2 m), so
/// the nearest-point search stays small; that spacing is far below the voxel.
const STRIDE: usize = 2;

#[test]
fn tsdf_redkitchen_mesh_lies_within_one_voxel_of_the_depth() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/7scenes-redkitchen");
    if !dir.is_dir() {
        if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
            panic!("CI needs the real data at {}", dir.display());
        }
        eprintln!("skipping: {} is missing (see ../shared/data/README.md)", dir.display());
        return;
    }
    let folder = FrameFolder::open(&dir, &SourceOptions::default()).unwrap();
    let scene_from_world = folder.scene_from_world();
    // Allocation from every pixel (stride 1), so every depth point's brick must be
    // allocated; the default stride 4 (Open3D's) is covered in tests/tsdf_parity.rs.
    let config = TsdfConfig { alloc_stride: 1, ..TsdfConfig::default() };
    let voxel = config.voxel;
    let mut volume = TsdfVolume::new(config.clone()).unwrap();
    let mut points: HashMap<[i32; 3], Vec<[f32; 3]>> = HashMap::new();
    let cell = |p: [f32; 3]| p.map(|c| (c / voxel).floor() as i32);
    let (mut fused, mut fuse_time, mut active) = (0, 0.0, 0usize);
    for i in 0..FRAMES.min(folder.len()) {
        let frame = folder.load(i).unwrap();
        let t = Instant::now();
        match volume.integrate(&frame, &scene_from_world) {
            Ok(stats) => {
                fused += 1;
                active += stats.active_bricks;
            }
            Err(e) => {
                println!("frame {i} skipped: {e}");
                continue;
            }
        }
        fuse_time += t.elapsed().as_secs_f64();
        let pose = scene_from_world.mul(&frame.camera_to_world).0;
        let depth = frame.sanitized_depth(config.depth_max);
        let k = frame.intrinsics;
        for py in (0..frame.height as usize).step_by(STRIDE) {
            for px in (0..frame.width as usize).step_by(STRIDE) {
                let d = depth[py * frame.width as usize + px] as f64;
                if d <= 0.0 {
                    continue;
                }
                let c = [(px as f64 - k.cx as f64) / k.fx as f64 * d, (py as f64 - k.cy as f64) / k.fy as f64 * d, d];
                let p: [f32; 3] = std::array::from_fn(|r| (pose[r][0] * c[0] + pose[r][1] * c[1] + pose[r][2] * c[2] + pose[r][3]) as f32);
                points.entry(cell(p)).or_default().push(p);
            }
        }
    }
    // Every depth point's own brick was allocated (the band contains its point).
    let point_bricks: std::collections::HashSet<[i32; 3]> = points.keys().map(|c| c.map(|v| v.div_euclid(8))).collect();
    let missing = point_bricks.iter().filter(|b| volume.index.lookup(**b).is_none()).count();
    assert_eq!(missing, 0, "{missing} of {} bricks holding depth points were not allocated", point_bricks.len());
    let t = Instant::now();
    let mesh = volume.mesh();
    let mesh_ms = t.elapsed().as_secs_f64() * 1000.0;
    let mut distances: Vec<f32> = mesh
        .positions
        .iter()
        .map(|&v| {
            let c = cell(v);
            let mut best = f32::INFINITY;
            for d in 0..27 {
                let n = [c[0] + d / 9 - 1, c[1] + (d / 3) % 3 - 1, c[2] + d % 3 - 1];
                for p in points.get(&n).map(|v| v.as_slice()).unwrap_or(&[]) {
                    let e = ((p[0] - v[0]).powi(2) + (p[1] - v[1]).powi(2) + (p[2] - v[2]).powi(2)).sqrt();
                    best = best.min(e);
                }
            }
            best / voxel
        })
        .collect();
    distances.sort_by(f32::total_cmp);
    let q = |f: f64| distances[((distances.len() - 1) as f64 * f) as usize];
    println!(
        "redkitchen: {fused} frames fused, depth points in {} bricks, {:.1} ms/frame (CPU twins, allocate + integrate, one thread), {:.0} active bricks/frame, \
         {} bricks, {:.1} bytes/voxel; mesh {:.0} ms, {} vertices, {} triangles; vertex to nearest depth point \
         in voxels: median {:.3}, p99 {:.3}, p99.9 {:.3}, max {:.3}",
        point_bricks.len(),
        fuse_time * 1000.0 / fused as f64,
        active as f64 / fused as f64,
        volume.bricks(),
        volume.bytes_per_voxel(),
        mesh_ms,
        mesh.positions.len(),
        mesh.triangles.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    );
    assert_eq!(fused, FRAMES);
    assert!(mesh.triangles.len() > 5_000, "only {} triangles", mesh.triangles.len());
    // A handful of vertices (5 of 7,864 when this was written, at most 1.2 voxels) sit
    // on edges between a voxel seen once near the back of the band (tsdf about -0.95)
    // and a clamped +1 in front: with a truncation of about one voxel the clamp hides
    // how far in front that voxel really is, and the crossing lands mid-edge. Open3D's
    // TSDF has the same artefact; the bound below allows it and nothing worse.
    let far = distances.iter().filter(|&&d| d > 1.0).count();
    assert!(far * 1000 <= distances.len(), "{far} of {} vertices lie more than one voxel from every depth point", distances.len());
    assert!(q(1.0) <= 1.5, "a vertex lies {} voxels from every depth point", q(1.0));
    if let Ok(out) = std::env::var("MEMOCC_TEST_MESH") {
        memocc_io::mesh_ply::write_mesh_ply(Path::new(&out), &mesh, "7-Scenes redkitchen, 300 frames, 4.8 cm").unwrap();
    }
}
