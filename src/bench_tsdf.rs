//! `memocc bench tsdf`: milliseconds per frame of TSDF allocation, integration and the
//! whole step, and mesh milliseconds, for memocc's backends and, when it imports, for
//! Open3D's VoxelBlockGrid (../shared/bench/open3d_tsdf.py) on the same frames, in one
//! run, with ratios. Frames are decoded before any clock starts; both sides average
//! the frames after the first two (the script's "warm" frames). The systems take turns
//! for `--rounds` rounds, so a change in the machine's load (it is shared) falls on all
//! of them, and each system's best round is reported: what its code costs when nothing
//! else runs; every round's totals are printed too.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context as _, Result};
use memocc_core::tsdf::TsdfConfig;
use memocc_core::{Frame, Pose};
use memocc_io::{FrameFolder, FrameSource, SourceOptions};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::geometry::Tsdf;
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// A 7-Scenes / 3DMatch frame folder (the script reads that layout).
    #[arg(long, default_value = "../shared/data/7scenes-redkitchen")]
    data: PathBuf,
    /// The first N frames (as the script takes them).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Voxel sizes, metres, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0.048,0.02")]
    voxel: Vec<f32>,
    /// Truncation, metres (Open3D gets it as --trunc-voxels trunc / voxel).
    #[arg(long, default_value_t = 0.05)]
    trunc: f32,
    #[arg(long, default_value_t = 5.0)]
    depth_max: f32,
    /// memocc's allocation reads every Nth depth pixel in x and y (4, as Open3D's
    /// allocation does; 1 = every pixel).
    #[arg(long, default_value_t = 4)]
    alloc_stride: u32,
    /// The Python with Open3D; default /tmp/o3d/bin/python if it exists, else python3.
    #[arg(long)]
    python: Option<PathBuf>,
    #[arg(long, default_value = "../shared/bench/open3d_tsdf.py")]
    script: PathBuf,
    /// Rounds of all systems in turn; each system's best round is reported.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Write the numbers as JSON too.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One system's numbers at one voxel size (None: not measured).
#[derive(Clone, Debug, Default, serde::Serialize)]
struct Column {
    system: String,
    /// The backend or device in words.
    describe: String,
    allocate_ms: Option<f64>,
    integrate_ms: Option<f64>,
    total_ms: Option<f64>,
    /// Median of repeated extractions (the pipelines already built).
    mesh_ms: Option<f64>,
    /// The first extraction, which on the GPU also builds the mesh pipelines (once per
    /// device: a mapping session pays it once).
    first_mesh_ms: Option<f64>,
    bricks: Option<u64>,
    bytes_per_voxel: Option<f64>,
    triangles: Option<u64>,
}

fn mean_ms(v: &[f64]) -> f64 {
    let warm = if v.len() > 4 { &v[2..] } else { v };
    warm.iter().sum::<f64>() / warm.len().max(1) as f64
}

/// Mesh extractions timed after the first (their median is reported; a shared machine
/// makes single runs noisy).
const MESH_REPEATS: usize = 5;

/// Integrate every frame on `backend`, then mesh.
fn measure(backend: &str, config: &TsdfConfig, frames: &[Frame]) -> Result<Column> {
    let mut tsdf = Tsdf::open(Some(backend), config.clone())?;
    let progress = bar(frames.len(), &format!("{backend} {} m", config.voxel));
    let (mut alloc, mut integ, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for f in frames {
        // The bench's frames are in the world frame of the poses, as Open3D's are.
        let (_, t) = tsdf.integrate_timed(f, &Pose::IDENTITY)?;
        alloc.push(t.allocate.as_secs_f64() * 1e3);
        integ.push(t.integrate.as_secs_f64() * 1e3);
        total.push(t.total.as_secs_f64() * 1e3);
        progress.inc(1);
    }
    progress.finish_and_clear();
    if matches!(tsdf, Tsdf::Gpu { .. }) {
        // Timestamps make each frame wait for its queries: the whole step is timed on a
        // second volume without them, as `memocc tsdf` integrates: each call also uploads
        // the next frame while the GPU works on its own.
        let mut plain = Tsdf::open(Some(backend), config.clone())?;
        total.clear();
        for (i, f) in frames.iter().enumerate() {
            let start = Instant::now();
            plain.integrate_before(f, frames.get(i + 1), &Pose::IDENTITY)?;
            total.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let start = Instant::now();
    let mesh = tsdf.mesh()?;
    let first_mesh_ms = start.elapsed().as_secs_f64() * 1e3;
    let mut repeats: Vec<f64> = (0..MESH_REPEATS)
        .map(|_| {
            let start = Instant::now();
            tsdf.mesh().map(|_| start.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<Result<_>>()?;
    repeats.sort_by(f64::total_cmp);
    let mesh_ms = repeats[repeats.len() / 2];
    Ok(Column {
        system: format!("memocc {backend}"),
        describe: tsdf.describe(),
        allocate_ms: Some(mean_ms(&alloc)),
        integrate_ms: Some(mean_ms(&integ)),
        total_ms: Some(mean_ms(&total)),
        mesh_ms: Some(mesh_ms),
        first_mesh_ms: Some(first_mesh_ms),
        bricks: Some(tsdf.bricks() as u64),
        bytes_per_voxel: Some(tsdf.bytes_per_voxel()),
        triangles: Some(mesh.triangles.len() as u64),
    })
}

fn python(args: &Args) -> PathBuf {
    args.python.clone().unwrap_or_else(|| {
        let venv = PathBuf::from("/tmp/o3d/bin/python");
        if venv.exists() { venv } else { PathBuf::from("python3") }
    })
}

/// Open3D's numbers at one voxel size: the script's JSON line.
fn open3d(args: &Args, python: &Path, voxel: f32) -> Result<Column> {
    let out = Command::new(python)
        .arg(&args.script)
        .arg(&args.data)
        .args(["--frames", &args.frames.to_string(), "--voxel", &voxel.to_string(), "--color"])
        .args(["--trunc-voxels", &(args.trunc / voxel).to_string(), "--depth-max", &args.depth_max.to_string()])
        .output()
        .with_context(|| format!("running {} {}", python.display(), args.script.display()))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!("{} failed: {}", args.script.display(), err.lines().rev().take(3).collect::<Vec<_>>().join(" / "));
    }
    let line = String::from_utf8_lossy(&out.stdout).lines().rev().find(|l| l.trim_start().starts_with('{')).map(str::to_string);
    let v: Value = serde_json::from_str(&line.context("the script printed no JSON line")?)?;
    let ms = v["integrate_ms_mean"].as_f64();
    Ok(Column {
        system: v["system"].as_str().unwrap_or("open3d").to_string(),
        describe: format!("Open3D VoxelBlockGrid on {}", v["device"].as_str().unwrap_or("?")),
        allocate_ms: None,
        integrate_ms: None,
        total_ms: ms,
        // The script extracts once; Open3D builds nothing on its first call.
        mesh_ms: v["mesh_ms"].as_f64(),
        first_mesh_ms: v["mesh_ms"].as_f64(),
        bricks: v["blocks"].as_u64(),
        bytes_per_voxel: None,
        triangles: v["triangles"].as_u64(),
    })
}

pub fn run(args: Args) -> Result<()> {
    let source = FrameFolder::open(&args.data, &SourceOptions::default())
        .with_context(|| format!("bench tsdf needs RGB-D frames (--data {})", args.data.display()))?;
    if args.frames == 0 || args.rounds == 0 {
        bail!("--frames and --rounds must be at least 1");
    }
    let n = args.frames.min(source.len());
    let progress = bar(n, "decoding");
    let frames: Vec<Frame> = (0..n)
        .into_par_iter()
        .map(|i| {
            let f = source.load(i);
            progress.inc(1);
            f
        })
        .collect::<Result<_, _>>()?;
    progress.finish_and_clear();
    let python = python(&args);
    let probe = Command::new(&python).args(["-c", "import open3d"]).output();
    let open3d_ok = match &probe {
        Ok(o) if o.status.success() => true,
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            println!("Open3D: `{} -c \"import open3d\"` fails ({}); memocc's columns only", python.display(), err.lines().last().unwrap_or("").trim());
            false
        }
        Err(e) => {
            println!("Open3D: cannot run {} ({e}); memocc's columns only", python.display());
            false
        }
    };
    println!("memocc bench tsdf: first {n} frames of {} ({}x{}), trunc {} m, depth cut {} m, colour on, memocc allocation stride {}", args.data.display(), frames[0].width, frames[0].height, args.trunc, args.depth_max, args.alloc_stride);
    let mut report = Vec::new();
    for &voxel in &args.voxel {
        let config = TsdfConfig { voxel, trunc: args.trunc, depth_max: args.depth_max, alloc_stride: args.alloc_stride, ..TsdfConfig::default() };
        config.validate()?;
        // Round by round, each system in turn; a system that fails is left out.
        let mut rounds: Vec<Vec<Column>> = Vec::new();
        let (mut gpu_ok, mut o3d_ok) = (true, open3d_ok);
        for _ in 0..args.rounds {
            let mut round = Vec::new();
            if gpu_ok {
                match measure("gpu", &config, &frames) {
                    Ok(c) => round.push(c),
                    Err(e) => {
                        println!("memocc GPU at {voxel} m: {e:#}");
                        gpu_ok = false;
                    }
                }
            }
            round.push(measure("cpu", &config, &frames)?);
            if o3d_ok {
                match open3d(&args, &python, voxel) {
                    Ok(c) => round.push(c),
                    Err(e) => {
                        println!("Open3D at {voxel} m: {e:#}");
                        o3d_ok = false;
                    }
                }
            }
            rounds.push(round);
        }
        let columns = best_rounds(&rounds);
        print_table(voxel, &columns);
        print_rounds(&columns, &rounds);
        report.push(json!({ "voxel": voxel, "columns": columns, "rounds": rounds }));
    }
    println!("(each system's best of {} rounds, the systems in turn; ms per frame: mean over the frames after the first two;", args.rounds);
    println!("  Open3D's total is its compute_unique_block_coordinates + integrate; ratio = Open3D / memocc, above 1 = memocc faster)");
    println!("(mesh ms: memocc's median of {MESH_REPEATS} extractions after the first, whose time, with the GPU's one-off pipeline builds, is the next row; Open3D extracts once)");
    if let Some(path) = &args.json {
        let j = json!({ "data": args.data, "frames": n, "trunc": args.trunc, "depth_max": args.depth_max, "results": report });
        memocc_io::write_bytes(path, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    Ok(())
}

/// Each system's best round: per row, its smallest milliseconds over the rounds (counts
/// are the same every round).
fn best_rounds(rounds: &[Vec<Column>]) -> Vec<Column> {
    let mut best: Vec<Column> = Vec::new();
    let min = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    for c in rounds.iter().flatten() {
        match best.iter_mut().find(|b| b.system == c.system) {
            None => best.push(c.clone()),
            Some(b) => {
                b.allocate_ms = min(b.allocate_ms, c.allocate_ms);
                b.integrate_ms = min(b.integrate_ms, c.integrate_ms);
                b.total_ms = min(b.total_ms, c.total_ms);
                b.mesh_ms = min(b.mesh_ms, c.mesh_ms);
                b.first_mesh_ms = min(b.first_mesh_ms, c.first_mesh_ms);
            }
        }
    }
    best
}

fn print_rounds(systems: &[Column], rounds: &[Vec<Column>]) {
    if rounds.len() < 2 {
        return;
    }
    let per_system: Vec<String> = systems
        .iter()
        .map(|s| {
            let totals: Vec<String> = rounds.iter().flatten().filter(|c| c.system == s.system).map(|c| c.total_ms.map_or("-".into(), |t| format!("{t:.2}"))).collect();
            format!("{} {}", s.system, totals.join(" "))
        })
        .collect();
    println!("total ms/frame by round: {}", per_system.join("; "));
}

fn print_table(voxel: f32, columns: &[Column]) {
    let open3d = columns.iter().find(|c| c.system.starts_with("open3d"));
    let memocc: Vec<&Column> = columns.iter().filter(|c| c.system.starts_with("memocc")).collect();
    println!("\nvoxel {voxel} m");
    for c in columns {
        println!("  {}: {}", c.system, c.describe);
    }
    let mut header = format!("{:<22}", "");
    for c in columns {
        header += &format!(" {:>16}", c.system);
    }
    if open3d.is_some() {
        for c in &memocc {
            header += &format!(" {:>14}", format!("O3D/{}", c.system.trim_start_matches("memocc ")));
        }
    }
    println!("{header}");
    type Row = (&'static str, fn(&Column) -> Option<f64>);
    let rows: [Row; 8] = [
        ("allocation ms/frame", |c| c.allocate_ms),
        ("integration ms/frame", |c| c.integrate_ms),
        ("total ms/frame", |c| c.total_ms),
        ("mesh ms", |c| c.mesh_ms),
        ("mesh ms, first call", |c| c.first_mesh_ms),
        ("bricks", |c| c.bricks.map(|b| b as f64)),
        ("bytes per voxel", |c| c.bytes_per_voxel),
        ("triangles", |c| c.triangles.map(|b| b as f64)),
    ];
    for (name, get) in rows {
        let mut line = format!("{name:<22}");
        for c in columns {
            let whole = name == "bricks" || name == "triangles";
            line += &format!(" {:>16}", get(c).map_or("-".into(), |v| if whole || v >= 1000.0 { format!("{v:.0}") } else { format!("{v:.2}") }));
        }
        if let Some(o) = open3d {
            for c in &memocc {
                let ratio = match (get(o), get(c)) {
                    (Some(a), Some(b)) if b > 0.0 && name.contains("ms") => format!("{:.2}x", a / b),
                    _ => "-".into(),
                };
                line += &format!(" {ratio:>14}");
            }
        }
        println!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column(system: &str, total: f64, mesh: Option<f64>) -> Column {
        Column { system: system.into(), total_ms: Some(total), mesh_ms: mesh, bricks: Some(7), ..Column::default() }
    }

    #[test]
    fn each_system_keeps_its_own_best_round() {
        let rounds = vec![
            vec![column("memocc gpu", 5.0, Some(9.0)), column("open3d", 6.0, Some(20.0))],
            vec![column("memocc gpu", 4.0, Some(11.0)), column("open3d", 7.0, None)],
            vec![column("memocc gpu", 4.5, Some(10.0))],
        ];
        let best = best_rounds(&rounds);
        assert_eq!(best.iter().map(|c| c.system.as_str()).collect::<Vec<_>>(), ["memocc gpu", "open3d"]);
        assert_eq!((best[0].total_ms, best[0].mesh_ms, best[0].bricks), (Some(4.0), Some(9.0), Some(7)));
        assert_eq!((best[1].total_ms, best[1].mesh_ms), (Some(6.0), Some(20.0)));
    }
}
