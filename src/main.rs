//! memocc: semantic voxel occupancy mapping with hierarchical memory (MemOcc) on the GPU.

mod bank;
mod bench;
mod bench_soak;
mod bench_tsdf;
mod checkpoint;
mod demo;
mod compare;
mod engine;
mod eval;
mod eval_motion;
mod eval_seg;
mod frames;
mod geometry;
mod info;
mod progress;
mod render;
mod run;
mod summary;
mod synth;
mod table7;
mod train;
mod tsdf;
mod volume;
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
    /// Draw a finished run's map (its output folder) as a PNG: a perspective view of the
    /// labelled voxels or of mesh.ply, with the class legend; every run also writes
    /// render.png this way.
    Render(render::Args),
    /// Score a run against EmbodiedScan-style ground truth: per-class and macro IoU,
    /// precision, recall, F1, Dice, accuracy; continuous metrics with --record-steps.
    Eval(eval::Args),
    /// Run every fusion mode over the same decoded frames of synthetic scenes and print
    /// one table per input: mIoU, geometric IoU, error propagation rate, flicker, speed.
    Compare(compare::Args),
    /// Integrate a scene into a TSDF with colour on sparse bricks and write mesh.ply,
    /// the bricks (tsdf.npy, weight.npy, color.npy, brick_coords.npy), grid.json and
    /// summary.json: the seed pipeline's geometry.
    Tsdf(tsdf::Args),
    /// The seed pipeline's input and target for a 3D U-Net: the TSDF's mean colour and
    /// the mesh sampled into its grid as volume.npy (4, nx, ny, nz) = R, G, B, O, and
    /// the project-vote labels as labels.npy (nx, ny, nz).
    ExportVolume(volume::Args),
    /// 2D segmentation metrics of predicted label PNGs against ground truth (counts
    /// summed over the images): per-class and mean IoU, F1/Dice, precision, recall,
    /// pixel accuracy.
    EvalSeg(eval_seg::Args),
    /// Print the GPU adapters, the one memocc picks, and the limits that matter.
    Info,
    /// Milliseconds per frame of each pass and of the whole step, GPU against the CPU
    /// twins, on real RGB-D frames, in one run; `bench tsdf`: the TSDF passes and the
    /// mesh beside Open3D's.
    Bench(bench::BenchCli),
    /// Trajectory errors against ground truth, as the TUM RGB-D benchmark defines them:
    /// ATE after rigid alignment, RPE, mean translation and rotation errors.
    EvalTraj(eval_motion::TrajArgs),
    /// Depth-map errors (RMSE, MAE, REL) of a folder of 16-bit depth PNGs against
    /// ground truth with the same file names, over pixels valid in both.
    EvalDepth(eval_motion::DepthArgs),
    /// Train the gates (and optionally a head) by backpropagation through time on
    /// scenes with ground truth, or on synthetic rooms it renders from seeds; writes the
    /// weights, a checkpoint per epoch, a loss curve and training.json.
    Train(train::Args),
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
        Command::Render(args) => render::run(args),
        Command::Tsdf(args) => tsdf::run(args),
        Command::ExportVolume(args) => volume::run(args),
        Command::EvalSeg(args) => eval_seg::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Compare(args) => compare::run(args),
        Command::EvalTraj(args) => eval_motion::run_traj(args),
        Command::EvalDepth(args) => eval_motion::run_depth(args),
        Command::Train(args) => train::run(args),
        Command::Info => info::run(),
        Command::Bench(args) => bench::run_cli(args),
        Command::Bank(command) => bank::run(command),
        Command::Weights(WeightsCommand::Prior { classes, out }) => {
            weights::prior(classes).save(&out)?;
            println!("wrote the hand-set prior for {classes} classes to {}", out.display());
            Ok(())
        }
    }
}
