//! Shared by the integration tests: a small box room rendered by ray casting (known
//! truth, noise from a seeded generator), the GPU context rule, and comparisons that
//! name the worst voxel.
#![allow(dead_code, clippy::neg_cmp_op_on_partial_ord)]

use memocc_core::{Frame, GridSpec, Intrinsics, Pose, Semantics};

/// Deterministic generator (64-bit LCG, high bits): tests need no `rand`.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u32(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.next_u32() as f32 / (1u64 << 31) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn normal(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

/// The GPU context for a test. Without an adapter, CI (`CI=true`) and
/// `MEMOCC_REQUIRE_GPU=1` fail the test; elsewhere it says why it skips.
pub fn gpu() -> Option<memocc_gpu::Context> {
    match memocc_gpu::Context::headless() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            let required = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
                || std::env::var("MEMOCC_REQUIRE_GPU").is_ok_and(|v| v == "1");
            if required {
                panic!("a GPU adapter is required here (CI or MEMOCC_REQUIRE_GPU=1): {e}");
            }
            eprintln!("SKIPPED: no GPU adapter ({e}); set MEMOCC_REQUIRE_GPU=1 to make this a failure");
            None
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct SceneBox {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub label: u16,
}

/// A 4 x 4 m room in the z-up scene frame: floor (1), walls (2), a table (3), a cabinet
/// (4), a box (5) that the table hides from some views.
pub struct Room {
    pub boxes: Vec<SceneBox>,
}

pub const ROOM_CLASSES: u32 = 6;

impl Room {
    pub fn new() -> Room {
        let b = |min: [f32; 3], max: [f32; 3], label| SceneBox { min, max, label };
        Room {
            boxes: vec![
                b([-2.0, -2.0, -0.3], [2.0, 2.0, 0.0], 1),
                b([-2.0, -2.0, 0.0], [-1.8, 2.0, 2.0], 2),
                b([1.8, -2.0, 0.0], [2.0, 2.0, 2.0], 2),
                b([-2.0, -2.0, 0.0], [2.0, -1.8, 2.0], 2),
                b([-2.0, 1.8, 0.0], [2.0, 2.0, 2.0], 2),
                b([0.2, -0.5, 0.0], [1.0, 0.5, 0.7], 3),
                b([-1.7, 1.0, 0.0], [-1.0, 1.7, 1.2], 4),
                b([1.2, -0.2, 0.0], [1.5, 0.2, 0.4], 5),
            ],
        }
    }

    /// The grid the tests map it into: 0.2 m voxels over the room; the cameras stand
    /// inside it, so some voxels are behind them.
    pub fn grid() -> GridSpec {
        GridSpec { min: [-2.0, -2.0, -0.2], voxel: 0.2, dims: [20, 20, 12] }
    }

    /// Nearest hit along a ray: distance and label.
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3]) -> Option<(f32, u16)> {
        let mut best: Option<(f32, u16)> = None;
        for b in &self.boxes {
            let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
            for a in 0..3 {
                let inv = 1.0 / dir[a];
                let (mut near, mut far) = ((b.min[a] - origin[a]) * inv, (b.max[a] - origin[a]) * inv);
                if near > far {
                    std::mem::swap(&mut near, &mut far);
                }
                t0 = t0.max(near);
                t1 = t1.min(far);
            }
            if t0 <= t1 && t0 > 1e-4 && best.is_none_or(|(t, _)| t0 < t) {
                best = Some((t0, b.label));
            }
        }
        best
    }

    /// Label of the box containing a point (walls win over the floor), 0 for air.
    pub fn label_at(&self, p: [f32; 3]) -> u16 {
        let mut label = 0;
        for b in &self.boxes {
            if (0..3).all(|a| p[a] >= b.min[a] && p[a] < b.max[a]) {
                label = b.label;
            }
        }
        label
    }
}

/// OpenCV camera-to-world pose at `eye` looking at `target` with z up.
pub fn look_at(eye: [f32; 3], target: [f32; 3]) -> Pose {
    let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f32; 3], b: [f32; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let norm = |a: [f32; 3]| {
        let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        [a[0] / l, a[1] / l, a[2] / l]
    };
    let forward = norm(sub(target, eye));
    let right = norm(cross(forward, [0.0, 0.0, 1.0]));
    let down = cross(forward, right);
    let mut m = Pose::IDENTITY.0;
    for r in 0..3 {
        m[r][0] = right[r] as f64;
        m[r][1] = down[r] as f64;
        m[r][2] = forward[r] as f64;
        m[r][3] = eye[r] as f64;
    }
    Pose(m)
}

pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Depth noise, metres (Gaussian, constant over range: enough for the tests).
    pub depth_sigma: f32,
    /// Share of pixels whose label is replaced by a random class.
    pub label_noise: f32,
    /// Share of pixels made invalid (0, NaN, or far beyond range), and void-labelled.
    pub invalid: f32,
    /// Chance, per frame and class, that the whole class is seen as another one (the
    /// way a 2D network confuses an object), so one frame cannot outvote it.
    pub class_flip: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { width: 64, height: 48, depth_sigma: 0.0, label_noise: 0.0, invalid: 0.0, class_flip: 0.0 }
    }
}

pub fn intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = width as f32 * 0.75;
    Intrinsics { fx: f, fy: f, cx: (width as f32 - 1.0) / 2.0, cy: (height as f32 - 1.0) / 2.0 }
}

/// Ray-cast one frame of the room.
pub fn render(room: &Room, pose: Pose, opts: &RenderOptions, rng: &mut Rng) -> Frame {
    let k = intrinsics(opts.width, opts.height);
    let rows = pose.rows_f32();
    let origin = [rows[0][3], rows[1][3], rows[2][3]];
    let n = (opts.width * opts.height) as usize;
    let mut depth = vec![0.0f32; n];
    let mut labels = vec![0u16; n];
    let seen_as: Vec<u16> = (0..=ROOM_CLASSES as u16)
        .map(|class| if class > 0 && rng.uniform() < opts.class_flip { 1 + (class + rng.next_u32() as u16 % (ROOM_CLASSES as u16 - 1)) % ROOM_CLASSES as u16 } else { class })
        .collect();
    for py in 0..opts.height {
        for px in 0..opts.width {
            let i = (py * opts.width + px) as usize;
            let ray_c = [(px as f32 - k.cx) / k.fx, (py as f32 - k.cy) / k.fy, 1.0];
            let dir = [0, 1, 2].map(|r| rows[r][0] * ray_c[0] + rows[r][1] * ray_c[1] + rows[r][2] * ray_c[2]);
            if let Some((t, label)) = room.cast(origin, dir) {
                depth[i] = t + opts.depth_sigma * rng.normal(); // t along a ray with unit z is the depth
                labels[i] = if rng.uniform() < opts.label_noise { 1 + (rng.next_u32() % ROOM_CLASSES) as u16 } else { seen_as[label as usize] };
            }
            if rng.uniform() < opts.invalid {
                depth[i] = [0.0, f32::NAN, 50.0][(rng.next_u32() % 3) as usize];
                labels[i] = 0;
            }
        }
    }
    Frame {
        width: opts.width,
        height: opts.height,
        intrinsics: k,
        camera_to_world: pose,
        depth: Some(depth),
        semantics: Semantics::Labels(labels),
        color: None,
    }
}

/// A loop of cameras inside the room looking at its contents; `count` poses.
pub fn orbit(count: usize) -> Vec<Pose> {
    (0..count)
        .map(|i| {
            let a = i as f32 / count as f32 * std::f32::consts::TAU;
            let eye = [1.1 * a.cos() - 0.3, 1.1 * a.sin(), 1.3];
            let target = [0.6 * (a + 2.4).cos(), 0.6 * (a + 2.4).sin(), 0.3];
            look_at(eye, target)
        })
        .collect()
}

/// Mean IoU over the classes present in truth or prediction, over voxels both observed
/// (prediction != 255) and known: a plain stand-in for the EmbodiedScan metric.
pub fn mean_iou(pred: &[u8], truth: &[u8]) -> f64 {
    let mut ious = Vec::new();
    for class in 0..=255u8 {
        let (mut inter, mut union) = (0usize, 0usize);
        for (&p, &t) in pred.iter().zip(truth) {
            if p == 255 {
                continue;
            }
            inter += (p == class && t == class) as usize;
            union += (p == class || t == class) as usize;
        }
        if union > 0 {
            ious.push(inter as f64 / union as f64);
        }
    }
    ious.iter().sum::<f64>() / ious.len().max(1) as f64
}

/// Ground-truth label of every grid voxel (centre inside a box), in grid order.
pub fn truth(room: &Room, grid: &GridSpec) -> Vec<u8> {
    (0..grid.voxel_count()).map(|i| room.label_at(grid.voxel_centre(grid.voxel_coords(i))) as u8).collect()
}

/// Assert `|g - c| <= atol + rtol |c|` everywhere; the failure names the pass and the
/// worst voxel (of `voxels` per channel plane) with both values.
pub fn assert_close(pass: &str, gpu: &[f32], cpu: &[f32], voxels: usize, atol: f32, rtol: f32) {
    assert_eq!(gpu.len(), cpu.len(), "{pass}: GPU has {} values, CPU {}", gpu.len(), cpu.len());
    let mut worst: Option<(usize, f32)> = None;
    for (i, (&g, &c)) in gpu.iter().zip(cpu).enumerate() {
        let excess = (g - c).abs() - (atol + rtol * c.abs());
        if !(excess <= 0.0) && worst.is_none_or(|(_, e)| excess > e || excess.is_nan()) {
            worst = Some((i, excess));
        }
    }
    if let Some((i, _)) = worst {
        let (channel, voxel) = (i / voxels, i % voxels);
        panic!("{pass}: worst at channel {channel}, voxel {voxel}: GPU {} vs CPU {} (atol {atol}, rtol {rtol})", gpu[i], cpu[i]);
    }
}

pub fn assert_equal<T: PartialEq + std::fmt::Debug>(pass: &str, gpu: &[T], cpu: &[T]) {
    assert_eq!(gpu.len(), cpu.len(), "{pass}: GPU has {} values, CPU {}", gpu.len(), cpu.len());
    let bad: Vec<usize> = (0..gpu.len()).filter(|&i| gpu[i] != cpu[i]).collect();
    if let Some(&i) = bad.first() {
        panic!("{pass}: {} elements differ; first at {i}: GPU {:?} vs CPU {:?}", bad.len(), gpu[i], cpu[i]);
    }
}

pub use memocc_gpu::Mapper;

/// The CPU mapper always, the GPU one where there is an adapter (see [`gpu`]), behind
/// the one interface, so behaviour tests run on both.
pub fn both_mappers(config: &memocc_core::MapperConfig) -> Vec<Box<dyn Mapper>> {
    let mut out: Vec<Box<dyn Mapper>> = vec![Box::new(memocc_core::CpuMapper::new(config.clone()).unwrap())];
    if let Some(ctx) = gpu() {
        out.push(Box::new(memocc_gpu::GpuMapper::new(&ctx, config.clone()).unwrap()));
    }
    out
}

/// Surface truth: the majority true label of the noiseless depth points in each voxel
/// over the given views (as EmbodiedScan derives occupancy from points); 0 elsewhere.
pub fn surface_truth(room: &Room, grid: &GridSpec, poses: &[Pose]) -> Vec<u8> {
    let n = grid.voxel_count();
    let mut counts = vec![[0u32; 8]; n];
    let mut rng = Rng(1);
    for &pose in poses {
        let frame = render(room, pose, &RenderOptions::default(), &mut rng);
        let rows = pose.rows_f32();
        let (Some(depth), Semantics::Labels(labels)) = (&frame.depth, &frame.semantics) else { unreachable!() };
        for (i, (&d, &l)) in depth.iter().zip(labels).enumerate() {
            if d <= 0.0 {
                continue;
            }
            let (px, py) = ((i as u32 % frame.width) as f32, (i as u32 / frame.width) as f32);
            let k = frame.intrinsics;
            let p = Pose::apply_rows(&rows, k.back_project(px, py, d));
            if let Some(c) = grid.voxel_of_point(p) {
                counts[grid.voxel_index(c[0], c[1], c[2])][l as usize] += 1;
            }
        }
    }
    counts.iter().map(|c| (0..8).max_by_key(|&k| (c[k], std::cmp::Reverse(k))).filter(|&k| c[k] > 0).unwrap_or(0) as u8).collect()
}

/// Share of surface-truth voxels whose predicted label is their true label.
pub fn surface_accuracy(pred: &[u8], truth: &[u8]) -> f64 {
    let surface: Vec<usize> = (0..truth.len()).filter(|&i| truth[i] != 0).collect();
    surface.iter().filter(|&&i| pred[i] == truth[i]).count() as f64 / surface.len() as f64
}

/// ../shared/data, or None locally when it is absent (CI fails instead).
pub fn shared_data(folder: &str) -> Option<std::path::PathBuf> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(folder);
    if path.exists() {
        return Some(path);
    }
    if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
        panic!("CI needs the real data at {}", path.display());
    }
    eprintln!("SKIPPED: {} is absent", path.display());
    None
}
