//! `memocc bench soak`: memory over a very long run. One synthetic room's walk (decoded
//! once) is fused again and again by one mapper, as a robot circling a room would, for
//! `--frames` frames; the process's resident memory (VmRSS) is sampled every
//! `--every` frames. What it shows: whether anything grows per frame (a leak, an
//! unbounded queue) once the map has seen the room. It is a benchmark, not a test.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context as _, Result};
use memocc_core::{ClassList, FusionMode};
use memocc_io::grid_file::GridFile;
use memocc_io::{FrameFolder, SourceOptions};

use crate::engine::{decode_frames, Backend};

#[derive(clap::Args)]
pub struct Args {
    /// Frames to fuse in all (the walk, repeated).
    #[arg(long, default_value_t = 20_000)]
    frames: usize,
    /// Sample the resident memory every this many frames.
    #[arg(long, default_value_t = 1_000)]
    every: usize,
    /// Frames of the walk, and its images' size.
    #[arg(long, default_value_t = 40)]
    walk: usize,
    #[arg(long, default_value = "320x240")]
    size: String,
    #[arg(long, default_value = "smec")]
    fusion: String,
    #[command(flatten)]
    geometry: crate::engine::GeometryArgs,
    /// gpu or cpu; default: the GPU, else the CPU with a notice.
    #[arg(long)]
    backend: Option<String>,
    /// Where the room is rendered (kept) and the samples written: soak.json, soak.png.
    #[arg(long, default_value = "memocc-soak")]
    out: PathBuf,
}

/// The process's resident memory, MiB (Linux /proc; None elsewhere).
fn resident_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kib: f64 = status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib / 1024.0)
}

pub fn run(args: Args) -> Result<()> {
    if args.every == 0 || args.frames < args.every {
        bail!("--every {} must be at least 1 and at most --frames {}", args.every, args.frames);
    }
    let (width, height) = args.size.split_once('x').and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?))).with_context(|| format!("--size {}: expected WxH", args.size))?;
    let scene = args.out.join("scene");
    if !scene.join("gt/grid.json").exists() {
        let options = memocc_synth::SynthOptions { seed: 7, frames: args.walk, width, height, ..Default::default() };
        memocc_synth::generate(&options, &scene, &|_, _| {})?;
    }
    let grid_file = GridFile::read(&scene.join("gt/grid.json"))?;
    let walk = decode_frames(&FrameFolder::open(&scene, &SourceOptions { labels: Some("label-pred".into()), ..Default::default() })?)?;
    let classes = ClassList::embodiedscan().classes();
    let fusion: FusionMode = args.fusion.parse()?;
    let mut config = grid_file.mapper_config(classes, crate::weights::default_weights(fusion, classes));
    config.fusion = fusion;
    args.geometry.apply(&mut config)?;
    let backend = Backend::pick(args.backend.as_deref())?;
    let mut mapper = backend.mapper(&config)?;

    let progress = crate::progress::bar(args.frames, "soak");
    let start = Instant::now();
    let mut samples: Vec<(usize, f64, f64)> = Vec::new(); // frames, MiB, ms per frame since the last sample
    let mut since = Instant::now();
    for i in 0..args.frames {
        mapper.integrate(&walk[i % walk.len()])?;
        if (i + 1) % args.every == 0 {
            // Let the queued frames finish, so the sample sees the steady state.
            mapper.read_labels()?;
            let ms = since.elapsed().as_secs_f64() * 1e3 / args.every as f64;
            samples.push((i + 1, resident_mib().unwrap_or(f64::NAN), ms));
            since = Instant::now();
        }
        progress.inc(1);
    }
    progress.finish_and_clear();

    println!(
        "memocc bench soak: {} frames ({} x the {}-frame walk of a synthetic room, {}x{}), {}, geometry {}, {}",
        args.frames,
        args.frames / walk.len(),
        walk.len(),
        width,
        height,
        config.fusion,
        config.geometry.name(),
        backend.describe()
    );
    println!("{:>8}  {:>12}  {:>10}", "frames", "resident MiB", "ms/frame");
    for (frames, mib, ms) in &samples {
        println!("{frames:>8}  {mib:>12.1}  {ms:>10.2}");
    }
    // Growth after warm-up: the last sample against the second (the first holds the
    // pipelines' and the map's first allocations).
    let growth = match samples.as_slice() {
        [_, second, .., last] => last.1 - second.1,
        _ => f64::NAN,
    };
    println!("resident memory after the second sample changed by {growth:+.1} MiB over {} frames; {:.1} s in all", args.frames.saturating_sub(2 * args.every), start.elapsed().as_secs_f64());
    let json = serde_json::json!({
        "frames": args.frames, "walk": walk.len(), "size": [width, height], "fusion": config.fusion.to_string(), "backend": backend.describe(),
        "samples": samples.iter().map(|(f, m, ms)| serde_json::json!({ "frames": f, "resident_mib": m, "ms_per_frame": ms })).collect::<Vec<_>>(),
        "growth_after_warm_up_mib": growth,
    });
    memocc_io::write_bytes(&args.out.join("soak.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
    let top = samples.iter().map(|s| s.1).fold(1.0, f64::max);
    let series = [("resident memory / peak".to_string(), samples.iter().map(|s| s.1 / top).collect::<Vec<_>>())];
    memocc_io::write_png(&args.out.join("soak.png"), &memocc_io::pictures::line_plot(&format!("memocc bench soak: resident memory (peak {top:.0} MiB), a sample per {} frames", args.every), "RSS / peak", &series))?;
    println!("wrote {} and soak.png", args.out.join("soak.json").display());
    Ok(())
}
