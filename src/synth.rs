//! `memocc synth`: one procedural room as a ScanNet-style folder with ground truth.

use std::path::PathBuf;

use anyhow::Result;
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 60)]
    frames: usize,
    #[arg(long)]
    out: PathBuf,
    /// `embodiedscan`, or `MINX,MINY,MINZ,VOXEL,NX,NY,NZ`.
    #[arg(long, default_value = "embodiedscan")]
    grid: String,
    /// Share of labelled pixels the label-pred/ images get wrong.
    #[arg(long, default_value_t = 0.25)]
    seg_noise: f32,
    /// Noise on the written poses: `METRES,DEGREES` (sigma); rendering uses the true poses.
    #[arg(long)]
    pose_noise: Option<String>,
    /// Furniture groups carried to another free spot during the walk (0 = a static room).
    #[arg(long, default_value_t = 0)]
    moves: usize,
    /// The first frame that sees the moved room (default: half the walk).
    #[arg(long)]
    move_frame: Option<usize>,
}

pub fn run(args: Args) -> Result<()> {
    let pose_noise = match &args.pose_noise {
        None => None,
        Some(text) => {
            let v: Vec<f32> = text.split(',').map(|t| t.trim().parse()).collect::<Result<_, _>>()
                .map_err(|_| anyhow::anyhow!("--pose-noise '{text}': expected METRES,DEGREES"))?;
            anyhow::ensure!(v.len() == 2 && v.iter().all(|x| x.is_finite() && *x >= 0.0), "--pose-noise '{text}': expected METRES,DEGREES");
            Some((v[0], v[1]))
        }
    };
    anyhow::ensure!((0.0..=1.0).contains(&args.seg_noise), "--seg-noise must be in [0, 1]");
    if let Some(f) = args.move_frame {
        anyhow::ensure!(args.moves > 0, "--move-frame needs --moves N with N > 0");
        anyhow::ensure!(
            (1..args.frames).contains(&f),
            "--move-frame {f} is outside 1..{}: at least one frame must see the room before the move, and the move frame is one of the {} frames",
            args.frames,
            args.frames
        );
    }
    let opts = memocc_synth::SynthOptions {
        seed: args.seed,
        frames: args.frames,
        grid: args.grid.parse()?,
        seg_noise: args.seg_noise,
        pose_noise,
        moves: args.moves,
        move_frame: args.move_frame,
        ..Default::default()
    };
    let progress = bar(args.frames, "rendering");
    let info = memocc_synth::generate(&opts, &args.out, &|done, _| progress.set_position(done as u64))?;
    progress.finish_and_clear();
    if args.moves > 0 {
        println!("moved {} of {} requested furniture groups at frame {} (gt/moves.json)", info.moved, args.moves, opts.move_frame());
    }
    println!(
        "wrote {} frames to {}: {} occupied voxels, {} classes, label-pred wrong on {:.1} % of labelled pixels",
        info.frames,
        args.out.display(),
        info.occupied_voxels,
        info.classes_present.len(),
        100.0 * info.label_pixel_disagreement
    );
    Ok(())
}
