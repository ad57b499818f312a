//! `memocc eval-traj` and `memocc eval-depth`: the trajectory and depth-map metrics of
//! docs/ARCHITECTURE.md section 8, on files, so a tracker's or a depth network's output can be
//! scored against a dataset's ground truth. Trajectory errors follow the TUM RGB-D
//! benchmark (`evaluate_ate.py`, `evaluate_rpe.py`, `associate.py`).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _, Result};
use memocc_core::{trajectory_errors, DepthAccumulator};
use memocc_io::{associate, read_depth_png, read_trajectory};
use rayon::prelude::*;
use serde_json::json;

#[derive(clap::Args)]
pub struct TrajArgs {
    /// Estimated trajectory: a pose folder (ScanNet pose/N.txt or 7-Scenes
    /// frame-NNNNNN.pose.txt, camera-to-world) or a TUM file (timestamp tx ty tz qx qy qz qw).
    est: PathBuf,
    /// Ground-truth trajectory, in either form.
    gt: PathBuf,
    /// RPE over pose pairs (i, i + delta), counted in associated poses.
    #[arg(long, default_value_t = 1)]
    rpe_delta: usize,
    /// TUM files: largest timestamp difference, in seconds, of an associated pair.
    #[arg(long, default_value_t = 0.02)]
    max_dt: f64,
    /// Also write the numbers as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run_traj(args: TrajArgs) -> Result<()> {
    let est = read_trajectory(&args.est)?;
    let gt = read_trajectory(&args.gt)?;
    let pairs = associate(&est, &gt, args.max_dt);
    let associated = pairs.len();
    // ScanNet marks lost tracking with -inf poses: those frames have no pose to score.
    let (est_poses, gt_poses): (Vec<_>, Vec<_>) = pairs.into_iter().filter(|(e, g)| e.is_finite() && g.is_finite()).unzip();
    let lost = associated - est_poses.len();
    if est_poses.len() < 3 {
        bail!(
            "{} of {} estimated and {} ground-truth poses associate with finite poses on both sides ({lost} lost-tracking pairs dropped); at least 3 are needed{}",
            est_poses.len(),
            est.len(),
            gt.len(),
            if associated == 0 { " (do the frame numbers or timestamps match? see --max-dt)" } else { "" }
        );
    }
    let e = trajectory_errors(&est_poses, &gt_poses, args.rpe_delta)?;
    println!("trajectory {} against {}", args.est.display(), args.gt.display());
    println!("  poses: {} estimated, {} ground truth, {associated} associated, {lost} dropped (non-finite)", est.len(), gt.len());
    println!("  pairs                    {}", e.pairs);
    println!("  ATE RMSE                 {:.6} m", e.ate_rmse);
    println!("  ATE mean                 {:.6} m", e.ate_mean);
    println!("  ATE median               {:.6} m", e.ate_median);
    println!("  ATE max                  {:.6} m", e.ate_max);
    println!("  RPE translation RMSE     {:.6} m (delta {})", e.rpe_translation_rmse, args.rpe_delta);
    println!("  RPE rotation RMSE        {:.6} deg", e.rpe_rotation_rmse_deg);
    println!("  mean translation error   {:.6} m", e.mean_translation_error);
    println!("  mean rotation error      {:.6} deg", e.mean_rotation_error_deg);
    if let Some(path) = &args.json {
        let value = json!({
            "est": args.est.display().to_string(),
            "gt": args.gt.display().to_string(),
            "est_poses": est.len(),
            "gt_poses": gt.len(),
            "associated": associated,
            "dropped_non_finite": lost,
            "rpe_delta": args.rpe_delta,
            "max_dt": args.max_dt,
            "pairs": e.pairs,
            "ate_rmse": e.ate_rmse,
            "ate_mean": e.ate_mean,
            "ate_median": e.ate_median,
            "ate_max": e.ate_max,
            "rpe_translation_rmse": e.rpe_translation_rmse,
            "rpe_rotation_rmse_deg": e.rpe_rotation_rmse_deg,
            "mean_translation_error": e.mean_translation_error,
            "mean_rotation_error_deg": e.mean_rotation_error_deg,
            "alignment": e.alignment.0,
        });
        write_json(path, &value)?;
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct DepthArgs {
    /// Folder of estimated 16-bit depth PNGs.
    est_dir: PathBuf,
    /// Folder of ground-truth 16-bit depth PNGs with the same file names.
    gt_dir: PathBuf,
    /// Raw units per metre of the estimates (ScanNet, 7-Scenes: 1000; Replica: 6553.5).
    #[arg(long, default_value_t = 1000.0)]
    est_scale: f32,
    /// Raw units per metre of the ground truth.
    #[arg(long, default_value_t = 1000.0)]
    gt_scale: f32,
    /// Also write the numbers as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run_depth(args: DepthArgs) -> Result<()> {
    for (name, scale) in [("--est-scale", args.est_scale), ("--gt-scale", args.gt_scale)] {
        if !(scale.is_finite() && scale > 0.0) {
            bail!("{name} must be a positive number of raw units per metre, got {scale}");
        }
    }
    let (est_names, gt_names) = (png_names(&args.est_dir)?, png_names(&args.gt_dir)?);
    let common: Vec<&String> = est_names.intersection(&gt_names).collect();
    let (only_est, only_gt) = (est_names.len() - common.len(), gt_names.len() - common.len());
    if common.is_empty() {
        bail!(
            "no PNG name is in both {} ({} PNGs) and {} ({} PNGs): depth maps are compared by file name",
            args.est_dir.display(),
            est_names.len(),
            args.gt_dir.display(),
            gt_names.len()
        );
    }
    // Decoding dominates: images decode on all cores, each into its own partial sums,
    // merged in name order so the result does not depend on the thread schedule.
    let parts: Vec<DepthAccumulator> = common
        .par_iter()
        .map(|name| -> Result<DepthAccumulator> {
            let (est_path, gt_path) = (args.est_dir.join(name), args.gt_dir.join(name));
            let (ew, eh, est) = read_depth_png(&est_path, args.est_scale)?;
            let (gw, gh, gt) = read_depth_png(&gt_path, args.gt_scale)?;
            if (ew, eh) != (gw, gh) {
                bail!("{name}: the estimate is {ew}x{eh}, the ground truth {gw}x{gh}");
            }
            let mut part = DepthAccumulator::new();
            part.add(&est, &gt).with_context(|| name.to_string())?;
            Ok(part)
        })
        .collect::<Result<_>>()?;
    let mut total = DepthAccumulator::new();
    parts.iter().for_each(|p| total.merge(p));
    let e = total.finish()?;
    println!("depth {} against {}", args.est_dir.display(), args.gt_dir.display());
    println!("  images: {} compared (names in both), {only_est} only in the estimate, {only_gt} only in the ground truth", common.len());
    println!("  pixels valid in both     {}", e.pixels);
    println!("  RMSE                     {:.6} m", e.rmse);
    println!("  MAE                      {:.6} m", e.mae);
    println!("  REL                      {:.6}", e.rel);
    if let Some(path) = &args.json {
        let value = json!({
            "est_dir": args.est_dir.display().to_string(),
            "gt_dir": args.gt_dir.display().to_string(),
            "est_scale": args.est_scale,
            "gt_scale": args.gt_scale,
            "images": common.len(),
            "only_in_est": only_est,
            "only_in_gt": only_gt,
            "pixels": e.pixels,
            "rmse": e.rmse,
            "mae": e.mae,
            "rel": e.rel,
        });
        write_json(path, &value)?;
    }
    Ok(())
}

/// Names of the `.png` files in a folder (any case of the extension); only the
/// `*.depth.png` ones where there are such (a 7-Scenes folder keeps its colour frames,
/// `*.color.png`, beside the depth).
fn png_names(dir: &Path) -> Result<BTreeSet<String>> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("reading the folder {}", dir.display()))?;
    let mut names = BTreeSet::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("reading the folder {}", dir.display()))?;
        let Ok(name) = entry.file_name().into_string() else { continue };
        if name.to_ascii_lowercase().ends_with(".png") && entry.path().is_file() {
            names.insert(name);
        }
    }
    if names.iter().any(|n| n.to_ascii_lowercase().ends_with(".depth.png")) {
        names.retain(|n| n.to_ascii_lowercase().ends_with(".depth.png"));
    }
    Ok(names)
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    memocc_io::write_bytes(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    println!("  wrote {}", path.display());
    Ok(())
}
