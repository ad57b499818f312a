//! `memocc bench`: per-pass and whole-step milliseconds per frame, GPU against the CPU
//! twins, on the same decoded frames in the same run. Absolute times on a shared
//! machine (and on lavapipe, which is CPU time) are noisy; the ratios are the figure.
//! The backends take turns for `--rounds` rounds and each row is its best round (what
//! the code costs when nothing else runs); every round's whole steps are printed.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::{schedule, CpuMapper, Frame, FusionMode, GridSpec, MapperConfig, Pose, Semantics, StageTimes, Timing};
use memocc_io::{FrameFolder, FrameSource, SourceOptions};

use crate::progress::bar as progress;

/// `memocc bench [flags]` is the semantic bench, `memocc bench tsdf [flags]` the
/// geometry layer's.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchCli {
    #[command(subcommand)]
    mode: Option<Mode>,
    #[command(flatten)]
    semantic: Args,
}

#[derive(clap::Subcommand)]
enum Mode {
    /// TSDF allocation, integration and mesh milliseconds, memocc's backends beside
    /// Open3D's VoxelBlockGrid (when it imports) on the same frames, with ratios.
    Tsdf(crate::bench_tsdf::Args),
    /// Resident memory over a very long run: a synthetic room's walk fused again and
    /// again (20,000 frames by default), sampled every 1,000 frames.
    Soak(crate::bench_soak::Args),
}

pub fn run_cli(cli: BenchCli) -> Result<()> {
    match cli.mode {
        Some(Mode::Tsdf(args)) => crate::bench_tsdf::run(args),
        Some(Mode::Soak(args)) => crate::bench_soak::run(args),
        None => run(cli.semantic),
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// A 7-Scenes / 3DMatch frame folder.
    #[arg(long, default_value = "../shared/data/7scenes-redkitchen")]
    data: PathBuf,
    /// Frames to time, spread evenly over the sequence.
    #[arg(long, default_value_t = 30)]
    frames: usize,
    /// Semantic classes K (EmbodiedScan: 80).
    #[arg(long, default_value_t = 80)]
    classes: u32,
    #[arg(long, default_value = "smec")]
    fusion: String,
    /// `embodiedscan` or `MINX,MINY,MINZ,VOXEL,NX,NY,NZ` (write `--grid=-1,...`).
    #[arg(long, default_value = "embodiedscan")]
    grid: String,
    #[command(flatten)]
    geometry: crate::engine::GeometryArgs,
    /// Rounds of both backends in turn; each row reports its best round.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Write the numbers as JSON too.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// 7-Scenes has no labels: give every 40 x 40 pixel block a class, cycling through all
/// K, so the passes carry a realistic label load. The labels mean nothing.
fn block_labels(frame: &mut Frame, classes: u32) {
    let w = frame.width as usize;
    let labels = (0..frame.pixel_count()).map(|i| (1 + ((i % w) / 40 + 7 * ((i / w) / 40)) % classes as usize) as u16).collect();
    frame.semantics = Semantics::Labels(labels);
}

/// The folder's alignment (7-Scenes: gravity down -z), shifted so the first camera
/// stands at x = y = 0, z = 1.2 m of the scene frame: the EmbodiedScan grid then covers
/// the room around the start of the trajectory.
fn scene_alignment(source: &FrameFolder, first: &Pose) -> Pose {
    let rotation = source.scene_from_world();
    let t = rotation.mul(first).translation();
    let mut shift = Pose::IDENTITY;
    shift.0[0][3] = -t[0];
    shift.0[1][3] = -t[1];
    shift.0[2][3] = 1.2 - t[2];
    shift.mul(&rotation)
}

/// Per stage, the fastest round's sum.
fn fastest<'a>(mut rounds: impl Iterator<Item = &'a StageTimes>) -> StageTimes {
    let mut best = rounds.next().expect("one round at least").clone();
    for round in rounds {
        best.upload = best.upload.min(round.upload);
        for (stage, d) in &mut best.stages {
            *d = (*d).min(round.get(*stage));
        }
    }
    best
}

fn ms(d: Duration, frames: usize) -> f64 {
    d.as_secs_f64() * 1e3 / frames as f64
}

pub fn run(args: Args) -> Result<()> {
    let source = FrameFolder::open(&args.data, &SourceOptions::default())
        .with_context(|| format!("bench needs RGB-D frames (--data {})", args.data.display()))?;
    if args.frames == 0 || args.rounds == 0 {
        bail!("--frames and --rounds must be at least 1");
    }
    let stride = (source.len() / args.frames).max(1);
    let ids: Vec<usize> = (0..source.len()).step_by(stride).take(args.frames).collect();
    let bar = progress(ids.len(), "decoding");
    let mut frames = Vec::new();
    for &id in &ids {
        let mut frame = source.load(id)?;
        block_labels(&mut frame, args.classes);
        frames.push(frame);
        bar.inc(1);
    }
    bar.finish_and_clear();

    let mut config = MapperConfig::new(args.grid.parse::<GridSpec>()?, args.classes, crate::weights::default_weights(args.fusion.parse()?, args.classes));
    config.fusion = args.fusion.parse::<FusionMode>()?;
    config.scene_from_world = scene_alignment(&source, &frames[0].camera_to_world);
    args.geometry.apply(&mut config)?;
    let n = frames.len();

    let ctx = memocc_gpu::Context::headless()?;
    // Per round: GPU passes and step, CPU twins' passes and step.
    let mut rounds: Vec<(StageTimes, Duration, StageTimes, Duration)> = Vec::new();
    let mut observed = 0;
    for _ in 0..args.rounds {
        let gpu_stages = {
            let mut mapper = memocc_gpu::GpuMapper::new(&ctx, config.clone())?;
            mapper.integrate_profiled(&frames[0])?; // warm-up: first submissions compile pipelines on some drivers
            let bar = progress(n, "GPU per pass");
            let mut sum = StageTimes::default();
            for f in &frames {
                sum.add(&mapper.integrate_profiled(f)?);
                bar.inc(1);
            }
            bar.finish_and_clear();
            sum
        };
        let (gpu_step, seen) = {
            let mut mapper = memocc_gpu::GpuMapper::new(&ctx, config.clone())?;
            mapper.integrate(&frames[0])?;
            ctx.wait()?;
            let bar = progress(n, "GPU step");
            let start = Instant::now();
            for f in &frames {
                mapper.integrate(f)?;
                ctx.wait()?; // a frame is done when the GPU is, not when it is queued
                bar.inc(1);
            }
            let elapsed = start.elapsed();
            bar.finish_and_clear();
            (elapsed, mapper.read_confidence()?.iter().filter(|&&c| c > 0.0).count())
        };
        let (cpu_stages, cpu_step) = {
            let mut mapper = CpuMapper::new(config.clone())?;
            let bar = progress(n, "CPU twins");
            let mut sum = StageTimes::default();
            let start = Instant::now();
            for f in &frames {
                mapper.integrate(f)?;
                sum.add(mapper.stage_times());
                bar.inc(1);
            }
            let elapsed = start.elapsed();
            bar.finish_and_clear();
            (sum, elapsed)
        };

        observed = seen;
        rounds.push((gpu_stages, gpu_step, cpu_stages, cpu_step));
    }
    let gpu_stages = fastest(rounds.iter().map(|r| &r.0));
    let cpu_stages = fastest(rounds.iter().map(|r| &r.2));
    let gpu_step = rounds.iter().map(|r| r.1).min().expect("one round at least");
    let cpu_step = rounds.iter().map(|r| r.3).min().expect("one round at least");

    let g = &config.grid;
    println!(
        "memocc bench: {} frames of {} ({}x{}), fusion {}, geometry {}, K = {} (C = {})",
        n,
        args.data.display(),
        frames[0].width,
        frames[0].height,
        config.fusion,
        config.geometry.name(),
        args.classes,
        config.channels()
    );
    println!("grid {}x{}x{} = {} voxels of {} m; {} observed after the run", g.dims[0], g.dims[1], g.dims[2], g.voxel_count(), g.voxel, observed);
    println!("GPU: {}", ctx.describe());
    println!();
    println!("{:<26} {:>10} {:>10} {:>9}", "ms per frame", "GPU", "CPU twin", "CPU/GPU");
    let mut rows = vec![("upload / prepare".to_string(), gpu_stages.upload, cpu_stages.upload)];
    for stage in schedule(&config, false) {
        rows.push((stage.name().to_string(), gpu_stages.get(stage), cpu_stages.get(stage)));
    }
    rows.push(("sum of passes".into(), gpu_stages.total(), cpu_stages.total()));
    rows.push(("whole step, one submission".into(), gpu_step, cpu_step));
    let mut json_rows = Vec::new();
    for (name, gpu, cpu) in rows {
        let (gm, cm) = (ms(gpu, n), ms(cpu, n));
        println!("{name:<26} {gm:>10.2} {cm:>10.2} {:>8.1}x", cm / gm.max(1e-9));
        json_rows.push(serde_json::json!({ "stage": name, "gpu_ms": gm, "cpu_ms": cm }));
    }
    println!("\nframes per second: GPU {:.1}, CPU {:.1}", n as f64 / gpu_step.as_secs_f64(), n as f64 / cpu_step.as_secs_f64());
    if rounds.len() > 1 {
        let steps = |step: fn(&(StageTimes, Duration, StageTimes, Duration)) -> Duration| rounds.iter().map(|r| format!("{:.2}", ms(step(r), n))).collect::<Vec<_>>().join(" ");
        println!("(each row: the best of {} rounds, the backends in turn; whole step ms by round: GPU {}, CPU {})", rounds.len(), steps(|r| r.1), steps(|r| r.3));
    }
    match gpu_stages.timing {
        Timing::GpuTimestamps => println!("(per-pass GPU times: timestamp queries around each pass, one submission per frame; the whole step is wall time)"),
        _ => println!("(per-pass GPU times: each pass submitted and waited for on its own, the adapter has no timestamp queries; the whole step submits once)"),
    }
    if let Some(path) = args.json {
        let json = serde_json::json!({
            "frames": n, "data": args.data, "fusion": config.fusion.to_string(), "geometry": config.geometry.name(), "classes": args.classes,
            "grid": { "dims": g.dims, "voxel": g.voxel, "min": g.min }, "gpu": ctx.describe(), "stages": json_rows, "gpu_stage_timing": format!("{:?}", gpu_stages.timing),
        });
        std::fs::write(&path, serde_json::to_string_pretty(&json)?).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
