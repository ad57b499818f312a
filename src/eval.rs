//! `memocc eval PRED GT`: the EmbodiedScan occupancy metric and its per-class friends,
//! over one scene or many (counts summed, as EmbodiedScan sums them), plus continuous
//! evaluation when the run recorded its steps.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _, Result};
use memocc_core::metrics::{ContinuousEval, OccupancyCounts};
use memocc_core::{ClassList, GridSpec};
use memocc_io::ground_truth::GroundTruth;
use memocc_io::npy::read_npy;
use serde_json::json;

#[derive(clap::Args)]
pub struct Args {
    /// A `memocc run` output folder (semantic.npy, summary.json).
    pred: Option<PathBuf>,
    /// A scene folder with gt/, or an EmbodiedScan occupancy.npy (with
    /// visible_occupancy.npy and grid.json beside it when there are).
    gt: Option<PathBuf>,
    /// Many scenes: a file of `PRED GT` lines; counts are summed over all of them.
    #[arg(long, conflicts_with_all = ["pred", "gt"])]
    list: Option<PathBuf>,
    /// Write the numbers as JSON (default: PRED/eval.json for one scene).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Draw mIoU over the steps (needs steps.npy from `run --record-steps`).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// A run's dense labels and grid.
pub struct Prediction {
    pub grid: GridSpec,
    pub labels: Vec<u8>,
    pub summary: serde_json::Value,
    pub dir: PathBuf,
}

pub fn read_prediction(dir: &Path) -> Result<Prediction> {
    let summary_path = dir.join("summary.json");
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(&summary_path).with_context(|| format!("reading {}", summary_path.display()))?)
        .with_context(|| format!("{}: not JSON", summary_path.display()))?;
    let g = &summary["grid"];
    let grid = (|| {
        let num = |v: &serde_json::Value| v.as_f64();
        let min: Vec<f64> = g["min"].as_array()?.iter().filter_map(num).collect();
        let dims: Vec<u64> = g["dims"].as_array()?.iter().filter_map(|v| v.as_u64()).collect();
        (min.len() == 3 && dims.len() == 3).then(|| GridSpec {
            min: [min[0] as f32, min[1] as f32, min[2] as f32],
            voxel: g["voxel"].as_f64().unwrap_or(0.0) as f32,
            dims: [dims[0] as u32, dims[1] as u32, dims[2] as u32],
        })
    })()
    .with_context(|| format!("{}: no grid (min, voxel, dims)", summary_path.display()))?;
    let (shape, labels): (_, Vec<u8>) = read_npy(&dir.join("semantic.npy"))?;
    if shape[..] != grid.dims.map(|d| d as u64) {
        bail!("{}: shape {shape:?} is not the grid {:?} of summary.json", dir.join("semantic.npy").display(), grid.dims);
    }
    Ok(Prediction { grid, labels, summary, dir: dir.into() })
}

/// Refuse to score a prediction on another grid: the voxels would not be the same.
pub fn check_same_grid(pred: &GridSpec, truth: &GroundTruth) -> Result<()> {
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-4 * (1.0 + b.abs());
    if pred.dims != truth.grid.dims || !close(pred.voxel, truth.grid.voxel) || !(0..3).all(|a| close(pred.min[a], truth.grid.min[a])) {
        bail!("the prediction's grid {pred:?} differs from the ground truth's {:?} ({}): run with the ground truth's grid", truth.grid, truth.source.display());
    }
    Ok(())
}

/// The table and JSON of a set of counts.
pub fn report(counts: &OccupancyCounts, classes: &ClassList) -> (String, serde_json::Value) {
    let scores = counts.scores();
    let mut table = format!("{:<22} {:>7} {:>7} {:>7} {:>7} {:>7} {:>9}\n", "class", "IoU", "prec", "recall", "F1", "Dice", "gt voxels");
    let mut per_class = Vec::new();
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    for (j, s) in scores.iter().enumerate() {
        if s.iou.is_none() {
            continue; // EmbodiedScan skips entries whose union is empty
        }
        let name = if j == 0 { "empty (geometry)".to_string() } else { classes.name(j as u32).to_string() };
        table += &format!("{:<22} {:>7} {:>7} {:>7} {:>7} {:>7} {:>9}\n", name, fmt(s.iou), fmt(s.precision), fmt(s.recall), fmt(s.f1), fmt(s.dice), counts.gt[j]);
        per_class.push(json!({ "id": j, "name": name, "iou": s.iou, "precision": s.precision, "recall": s.recall, "f1": s.f1, "dice": s.dice, "gt_voxels": counts.gt[j], "pred_voxels": counts.pred[j] }));
    }
    let macro_of = |f: fn(&memocc_core::metrics::EntryScores) -> Option<f64>| counts.macro_average(f);
    let (p, r, f1) = (macro_of(|s| s.precision), macro_of(|s| s.recall), macro_of(|s| s.f1));
    table += &format!("{:<22} {:>7.4} {:>7.4} {:>7.4} {:>7.4} {:>7.4}\n", "mean (macro)", counts.mean_iou(), p, r, f1, f1);
    table += &format!("voxel accuracy {:.4} over {} evaluated voxels\n", counts.accuracy(), counts.evaluated);
    let json = json!({
        "miou": counts.mean_iou(), "geometric_iou": scores[0].iou, "macro_precision": p, "macro_recall": r, "macro_f1": f1, "macro_dice": f1,
        "accuracy": counts.accuracy(), "evaluated_voxels": counts.evaluated, "per_class": per_class,
        "metric": "EmbodiedScan OccupancyMetric: counts summed over scenes, entry 0 geometry, empty unions skipped, mean includes entry 0",
    });
    (table, json)
}

/// Continuous evaluation of a run that recorded its steps: None without steps or masks.
pub fn continuous(pred: &Prediction, truth: &GroundTruth, classes: u32) -> Result<Option<ContinuousEval>> {
    let steps_path = pred.dir.join("steps.npy");
    if !steps_path.exists() || truth.masks.is_none() {
        return Ok(None);
    }
    let (shape, steps): (_, Vec<u8>) = read_npy(&steps_path)?;
    let n = truth.dense.len();
    let indices: Vec<usize> = pred.summary["frames"]["fused_indices"].as_array().map(|a| a.iter().filter_map(|v| v.as_u64().map(|v| v as usize)).collect()).unwrap_or_default();
    if shape.len() != 4 || indices.len() != shape[0] as usize {
        bail!("{}: {} steps but summary.json lists {} fused frames", steps_path.display(), shape.first().copied().unwrap_or(0), indices.len());
    }
    // A scene whose objects move is scored against its state at each frame.
    let mut eval = ContinuousEval::new(classes, truth.initial().to_vec());
    let mut moved = false;
    for (step, &frame) in steps.chunks_exact(n).zip(&indices) {
        if !moved && truth.move_frame().is_some_and(|m| frame >= m) {
            eval.change_truth(truth.dense.clone())?;
            moved = true;
        }
        let mask = truth.mask(frame).with_context(|| format!("the ground truth has no mask for frame {frame}"))?;
        eval.step(step, mask)?;
    }
    Ok(Some(eval))
}

pub fn run(args: Args) -> Result<()> {
    let classes = ClassList::embodiedscan();
    let pairs: Vec<(PathBuf, PathBuf)> = match (&args.list, &args.pred, &args.gt) {
        (Some(list), _, _) => {
            // Paths relative to the working directory, not the list (unlike scene lists).
            memocc_io::scene_list::read_list_lines(list)?
                .iter()
                .map(|l| match l.split_whitespace().collect::<Vec<_>>()[..] {
                    [p, g] => Ok((PathBuf::from(p), PathBuf::from(g))),
                    _ => bail!("{}: expected `PRED GT` per line, found '{l}'", list.display()),
                })
                .collect::<Result<_>>()?
        }
        (None, Some(p), Some(g)) => vec![(p.clone(), g.clone())],
        _ => bail!("give PRED GT, or --list FILE"),
    };
    let mut total = OccupancyCounts::new(classes.classes());
    let mut continuous_json = Vec::new();
    let mut plot_series = Vec::new();
    for (pred_dir, gt_path) in &pairs {
        let pred = read_prediction(pred_dir)?;
        let truth = GroundTruth::read(gt_path)?;
        check_same_grid(&pred.grid, &truth)?;
        total.add(&truth.masked(None), &pred.labels)?;
        if let Some(c) = continuous(&pred, &truth, classes.classes())? {
            continuous_json.push(json!({ "pred": pred_dir, "miou_per_step": c.miou_per_step, "error_propagation_rate": c.error_propagation_rate(), "flicker": c.flicker() }));
            let name = pred.summary["fusion"].as_str().unwrap_or("run").to_string();
            plot_series.push((name, c.miou_per_step.clone()));
        }
    }
    let (table, mut json) = report(&total, &classes);
    println!("{} scene(s)\n{table}", pairs.len());
    for c in &continuous_json {
        println!("continuous ({}): final mIoU {:.4}, error propagation rate {:.4}, flicker {:.4}",
            c["pred"].as_str().unwrap_or("?"), c["miou_per_step"].as_array().and_then(|a| a.last()).and_then(|v| v.as_f64()).unwrap_or(f64::NAN),
            c["error_propagation_rate"].as_f64().unwrap_or(f64::NAN), c["flicker"].as_f64().unwrap_or(f64::NAN));
    }
    json["scenes"] = json!(pairs.iter().map(|(p, g)| json!({ "pred": p, "gt": g })).collect::<Vec<_>>());
    json["continuous"] = json!(continuous_json);
    let json_path = args.json.clone().or_else(|| (pairs.len() == 1).then(|| pairs[0].0.join("eval.json")));
    if let Some(path) = json_path {
        memocc_io::write_bytes(&path, serde_json::to_string_pretty(&json)?.as_bytes())?;
    }
    if let Some(path) = &args.plot {
        if plot_series.is_empty() {
            bail!("--plot needs steps.npy (run --record-steps) and per-frame masks in the ground truth");
        }
        memocc_io::write_png(path, &memocc_io::pictures::line_plot("mIoU over steps", "mIoU", &plot_series))?;
    }
    Ok(())
}
