//! `memocc eval-seg`: 2D segmentation metrics of a folder of predicted label PNGs
//! against ground truth with the same file names, as the seed pipeline reports them when
//! it benchmarks 2D models on ScanNet frames: counts summed over all images (not
//! averaged per image), void (0) in the ground truth ignored.

use std::path::PathBuf;

use anyhow::{bail, Context as _, Result};
use memocc_core::metrics::SegmentationCounts;
use memocc_core::ClassList;
use memocc_io::{read_label_png, LabelMap, LabelSpace};
use rayon::prelude::*;
use serde_json::json;

#[derive(clap::Args)]
pub struct Args {
    /// Predicted label PNGs (8- or 16-bit grey), class ids of --label-space.
    pred: PathBuf,
    /// Ground-truth label PNGs with the same file names.
    gt: PathBuf,
    /// ScanNet's scannetv2-labels.combined.tsv: the ground truth holds raw ids
    /// (label-filt/) to map into --label-space.
    #[arg(long)]
    label_map: Option<PathBuf>,
    /// With --label-map: the predictions hold raw ids too.
    #[arg(long, requires = "label_map")]
    map_pred: bool,
    /// embodiedscan (80 classes) or nyu40.
    #[arg(long, default_value = "embodiedscan")]
    label_space: String,
    /// Also write the numbers as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let space = crate::frames::label_space(&args.label_space)?;
    let classes = match space {
        LabelSpace::EmbodiedScan => ClassList::embodiedscan(),
        LabelSpace::Nyu40 => ClassList::nyu40(),
    };
    let map = args.label_map.as_deref().map(|tsv| LabelMap::read(tsv, space)).transpose()?;
    let entries = std::fs::read_dir(&args.gt).with_context(|| format!("reading {}", args.gt.display()))?;
    let mut names: Vec<String> =
        entries.filter_map(|e| e.ok()?.file_name().into_string().ok()).filter(|n| n.to_ascii_lowercase().ends_with(".png")).collect();
    names.sort();
    if names.is_empty() {
        bail!("{}: no .png label images", args.gt.display());
    }
    let per_image = names
        .par_iter()
        .map(|name| -> Result<SegmentationCounts> {
            let (gt_path, pred_path) = (args.gt.join(name), args.pred.join(name));
            if !pred_path.exists() {
                bail!("{}: missing: no prediction for ground truth {}", pred_path.display(), gt_path.display());
            }
            let (gw, gh, mut gt) = read_label_png(&gt_path)?;
            let (pw, ph, mut pred) = read_label_png(&pred_path)?;
            if (gw, gh) != (pw, ph) {
                bail!("{}: prediction is {pw}x{ph}, ground truth {} is {gw}x{gh}", pred_path.display(), gt_path.display());
            }
            if let Some(map) = &map {
                map.apply(&mut gt, &gt_path)?;
                if args.map_pred {
                    map.apply(&mut pred, &pred_path)?;
                }
            }
            let mut counts = SegmentationCounts::new(classes.classes());
            counts.add(&gt, &pred).with_context(|| format!("{}", gt_path.display()))?;
            Ok(counts)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut counts = SegmentationCounts::new(classes.classes());
    for c in &per_image {
        for j in 0..counts.tp.len() {
            counts.tp[j] += c.tp[j];
            counts.gt[j] += c.gt[j];
            counts.pred[j] += c.pred[j];
        }
        counts.correct += c.correct;
        counts.evaluated += c.evaluated;
    }

    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    println!("{} predictions in {} against {}, {} classes ({}), {} labelled pixels", names.len(), args.pred.display(), args.gt.display(), classes.classes(), args.label_space, counts.evaluated);
    println!("{:<24} {:>8} {:>8} {:>9} {:>8} {:>12}", "class", "IoU", "F1/Dice", "precision", "recall", "gt pixels");
    let scores = counts.scores();
    let mut rows = Vec::new();
    for (j, s) in scores.iter().enumerate().skip(1) {
        if s.iou.is_none() {
            continue; // neither side has the class
        }
        let name = classes.name(j as u32);
        println!("{name:<24} {:>8} {:>8} {:>9} {:>8} {:>12}", fmt(s.iou), fmt(s.f1), fmt(s.precision), fmt(s.recall), counts.gt[j]);
        rows.push(json!({ "id": j, "name": name, "iou": s.iou, "f1": s.f1, "dice": s.dice, "precision": s.precision, "recall": s.recall,
            "tp": counts.tp[j], "gt": counts.gt[j], "pred": counts.pred[j] }));
    }
    let (miou, mf1) = (counts.mean_iou(), counts.macro_average(|s| s.f1));
    let (mp, mr) = (counts.macro_average(|s| s.precision), counts.macro_average(|s| s.recall));
    println!("{:<24} {:>8} {:>8} {:>9} {:>8}", "mean (classes present)", fmt(miou), fmt(mf1), fmt(mp), fmt(mr));
    println!("pixel accuracy {}", fmt(counts.pixel_accuracy()));
    if let Some(path) = &args.json {
        let j = json!({
            "pred": args.pred, "gt": args.gt, "images": names.len(), "label_space": args.label_space, "classes": classes.classes(),
            "labelled_pixels": counts.evaluated, "mean_iou": miou, "mean_f1": mf1, "mean_dice": mf1, "mean_precision": mp, "mean_recall": mr,
            "pixel_accuracy": counts.pixel_accuracy(), "per_class": rows,
        });
        memocc_io::write_bytes(path, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    Ok(())
}
