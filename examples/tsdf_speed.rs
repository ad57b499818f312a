//! Hand-run speed check of `memocc_gpu::GpuTsdf` (not a test, not the benchmark that
//! `memocc bench tsdf` prints): frames are decoded first, then timed.
//!   cargo run --release --example tsdf_speed -- [VOXEL] [FRAMES] [DIR] [--twin] [--repeat N]
//! prints ms/frame of allocation and integration (GPU timestamps, a profiled pass over
//! the same frames), the wall-clock total per frame of an unprofiled pass, mesh ms,
//! bricks and bytes per voxel; `--repeat N` prints N such lines and the best of each
//! column (this machine is shared: the minimum is what the code costs).

use std::path::PathBuf;
use std::time::Instant;

use memocc_core::tsdf::{TsdfConfig, TsdfVolume};
use memocc_gpu::{Context, GpuTsdf};
use memocc_io::{FrameFolder, FrameSource, SourceOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let voxel: f32 = args.first().map_or(Ok(0.048), |s| s.parse())?;
    let frames: usize = args.get(1).map_or(Ok(300), |s| s.parse())?;
    let dir = args.get(2).map_or_else(|| PathBuf::from("../shared/data/7scenes-redkitchen"), PathBuf::from);
    let twin = args.iter().any(|a| a == "--twin");
    let repeat: usize = args.iter().position(|a| a == "--repeat").and_then(|i| args.get(i + 1)).map_or(Ok(1), |s| s.parse())?;
    let folder = FrameFolder::open(&dir, &SourceOptions::default())?;
    let sfw = folder.scene_from_world();
    let t = Instant::now();
    let loaded: Vec<_> = (0..frames.min(folder.len())).map(|i| folder.load(i)).collect::<Result<_, _>>()?;
    eprintln!("decoded {} frames in {:.1} s", loaded.len(), t.elapsed().as_secs_f64());
    let config = TsdfConfig { voxel, ..TsdfConfig::default() };
    let ctx = Context::headless()?;
    println!("device: {}", ctx.describe());
    let n = loaded.len() as f64;

    // Warm-up: every pipeline built (lavapipe JIT-compiles a shader on first use).
    let mut gpu = GpuTsdf::new(&ctx, config.clone())?;
    gpu.integrate(&loaded[0], &sfw)?;
    gpu.integrate_profiled(&loaded[0], &sfw)?;
    gpu.mesh()?;
    drop(gpu);

    let mut best = [f64::INFINITY; 4];
    for _ in 0..repeat {
        let mut gpu = GpuTsdf::new(&ctx, config.clone())?;
        let (mut alloc, mut integ, mut active) = (0.0, 0.0, 0usize);
        for f in &loaded {
            let (s, timing) = gpu.integrate_profiled(f, &sfw)?;
            alloc += timing.allocate.as_secs_f64();
            integ += timing.integrate.as_secs_f64();
            active += s.active_bricks;
        }
        let mut gpu = GpuTsdf::new(&ctx, config.clone())?;
        let t = Instant::now();
        for f in &loaded {
            gpu.integrate(f, &sfw)?;
        }
        let total = t.elapsed().as_secs_f64();
        let mut ahead = GpuTsdf::new(&ctx, config.clone())?;
        let t = Instant::now();
        for (i, f) in loaded.iter().enumerate() {
            match loaded.get(i + 1) {
                Some(next) => ahead.integrate_before(f, next, &sfw)?,
                None => ahead.integrate(f, &sfw)?,
            };
        }
        println!("one frame ahead: total {:.2} ms/frame (wall), against {:.2}", t.elapsed().as_secs_f64() * 1e3 / n, total * 1e3 / n);
        let t = Instant::now();
        let mesh = gpu.mesh()?;
        let mesh_s = t.elapsed().as_secs_f64();
        println!(
            "voxel {voxel} m, {} frames: allocate {:.2} ms/frame, integrate {:.2} ms/frame (GPU timestamps), total {:.2} ms/frame (wall), mesh {:.1} ms ({} vertices, {} triangles), {} bricks, {:.0} active/frame, {:.1} B/voxel",
            loaded.len(),
            1e3 * alloc / n,
            1e3 * integ / n,
            1e3 * total / n,
            1e3 * mesh_s,
            mesh.positions.len(),
            mesh.triangles.len(),
            gpu.bricks(),
            active as f64 / n,
            gpu.bytes_per_voxel()
        );
        for (b, v) in best.iter_mut().zip([alloc / n, integ / n, total / n, mesh_s]) {
            *b = b.min(1e3 * v);
        }
    }
    if repeat > 1 {
        println!("best of {repeat}: allocate {:.2}, integrate {:.2}, total {:.2} ms/frame, mesh {:.1} ms", best[0], best[1], best[2], best[3]);
    }
    if twin {
        let mut cpu = TsdfVolume::new(config)?;
        let t = Instant::now();
        for f in &loaded {
            cpu.integrate(f, &sfw)?;
        }
        let total = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let m = cpu.mesh();
        println!("twin: {:.2} ms/frame, mesh {:.1} ms ({} triangles), {} bricks", 1e3 * total / n, 1e3 * t.elapsed().as_secs_f64(), m.triangles.len(), cpu.bricks());
    }
    Ok(())
}
