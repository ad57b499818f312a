//! memocc: semantic voxel occupancy mapping with hierarchical memory (MemOcc) on the GPU.

mod bank;
mod bench;
mod demo;
mod compare;
mod engine;
mod eval;
mod eval_motion;
mod info;
mod progress;
mod run;
mod summary;
mod synth;
mod table7;
mod weights;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "memocc", version, about = "Semantic voxel occupancy mapping with hierarchical memory, on the GPU")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once
enum Command {
    /// Generate a synthetic room, map it with SmeC and with the mean baseline on noisy
    /// labels, score both against the ground truth, and write maps, pictures and
    /// summary.json.
    Demo(demo::Args),
    /// Write one procedural room as a ScanNet-style frame folder with EmbodiedScan
    /// ground truth.
    Synth(synth::Args),
    /// Map a scene folder (or a list of them) into occupancy, labels, confidence, a PLY
    /// map, pictures and summary.json.
    Run(run::Args),
    /// Score a run against EmbodiedScan-style ground truth: per-class and macro IoU,
    /// precision, recall, F1, Dice, accuracy; continuous metrics with --record-steps.
    Eval(eval::Args),
    /// Run every fusion mode over the same decoded frames of synthetic scenes and print
    /// one table per input: mIoU, geometric IoU, error propagation rate, flicker, speed.
    Compare(compare::Args),
    /// `run`, plus the fused (R, G, B, occupancy) volume (4, nx, ny, nz) and the label
    /// volume as .npy: the input and target of a 3D U-Net trained on fused RGB-D.
    ExportVolume(run::Args),
    /// Print the GPU adapters, the one memocc picks, and the limits that matter.
    Info,
    /// Milliseconds per frame of each pass and of the whole step, GPU against the CPU
    /// twins, on real RGB-D frames, in one run.
    Bench(bench::Args),
    /// Trajectory errors against ground truth, as the TUM RGB-D benchmark defines them:
    /// ATE after rigid alignment, RPE, mean translation and rotation errors.
    EvalTraj(eval_motion::TrajArgs),
    /// Depth-map errors (RMSE, MAE, REL) of a folder of 16-bit depth PNGs against
    /// ground truth with the same file names, over pixels valid in both.
    EvalDepth(eval_motion::DepthArgs),
    /// Weights files: write the hand-set prior.
    #[command(subcommand)]
    Weights(WeightsCommand),
    /// Long-term memory bank files: list, show, remove, compact; the lookup benchmark
    /// and the Table VII experiment (TGI, w/o TGI, Neg-TGI) on synthetic rooms.
    #[command(subcommand)]
    Bank(bank::BankCommand),
}

#[derive(Subcommand)]
enum WeightsCommand {
    /// Write the hand-set prior for K classes (C = K + 2 channels) as a safetensors file.
    Prior {
        #[arg(long, default_value_t = 80)]
        classes: u32,
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> Result<()> {
    // lavapipe warns on stderr without it; nothing here needs a display.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    match Cli::parse().command {
        Command::Demo(args) => demo::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Run(args) => run::run(args),
        Command::ExportVolume(mut args) => {
            args.export_volume = true;
            run::run(args)
        }
        Command::Eval(args) => eval::run(args),
        Command::Compare(args) => compare::run(args),
        Command::EvalTraj(args) => eval_motion::run_traj(args),
        Command::EvalDepth(args) => eval_motion::run_depth(args),
        Command::Info => info::run(),
        Command::Bench(args) => bench::run(args),
        Command::Bank(command) => bank::run(command),
        Command::Weights(WeightsCommand::Prior { classes, out }) => {
            weights::prior(classes).save(&out)?;
            println!("wrote the hand-set prior for {classes} classes to {}", out.display());
            Ok(())
        }
    }
}
