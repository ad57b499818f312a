//! `memocc compare`: every fusion mode over the same decoded frames (decode once, fuse
//! many), scored with the EmbodiedScan metric and the continuous measures, one table per
//! input, as text, Markdown and JSON.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::metrics::{ContinuousEval, OccupancyCounts};
use memocc_core::{ClassList, FusionMode};
use memocc_io::grid_file::GridFile;
use memocc_io::ground_truth::GroundTruth;
use memocc_io::{FrameFolder, SourceOptions};
use serde_json::json;

use crate::engine::{decode_frames, Backend};
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Inputs: scene folders with gt/ (memocc synth), or files listing such folders (one
    /// per line); each input gets one table, its scenes' counts summed.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    #[arg(long, default_value = "smec,mean,window:10,vote,bayes,logodds,smec-no-memory,smec-no-confidence,smec-write-only,smec-fixed-beta")]
    fusion: String,
    /// Geometry rules, comma-separated (`tsdf`, `hits`): each fusion mode runs with each,
    /// one row apiece.
    #[arg(long, default_value = "tsdf")]
    geometry: String,
    /// The label folder the mappers see.
    #[arg(long, default_value = "label-pred")]
    labels: String,
    #[arg(long)]
    backend: Option<String>,
    /// Weights of the modes with learned gates, comma-separated: `trained` (the shipped
    /// default), `prior` (the hand-set prior) or safetensors files; with more than one,
    /// each such mode gets a row per weights, named `MODE [NAME]` (NAME: trained,
    /// prior, or the file's stem).
    #[arg(long, default_value = "trained")]
    weights: String,
    /// Write the tables as JSON and Markdown (FILE.json, FILE.md).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn scenes_of(input: &Path) -> Result<Vec<PathBuf>> {
    if input.is_dir() {
        return Ok(vec![input.to_path_buf()]);
    }
    Ok(memocc_io::scene_list::read_scene_list(input)?)
}

/// One mode's results over an input.
struct Row {
    geometry: String,
    fusion: FusionMode,
    /// Index into the weights list (0 for modes without learned gates).
    weights: usize,
    counts: OccupancyCounts,
    epr: (u64, u64),
    flicker: (u64, u64),
    /// Voxels the moves changed that the final map labels right, of those seen after.
    moved: (u64, u64),
    fusing: Duration,
    frames: usize,
}

pub fn run(args: Args) -> Result<()> {
    let modes: Vec<FusionMode> = args.fusion.split(',').map(|m| m.trim().parse()).collect::<Result<_, _>>()?;
    let geometries: Vec<String> = args.geometry.split(',').map(|g| g.trim().to_string()).collect();
    for g in &geometries {
        crate::engine::geometry(g, None, 1.0)?; // refuse a bad name before decoding anything
    }
    let backend = Backend::pick(args.backend.as_deref())?;
    let classes = ClassList::embodiedscan();
    let weights: Vec<(String, memocc_core::Weights)> = args
        .weights
        .split(',')
        .map(|w| match w.trim() {
            "prior" => Ok(("prior".to_string(), crate::weights::prior(classes.classes()))),
            "trained" => Ok(("trained".to_string(), crate::weights::default_weights(FusionMode::Smec, classes.classes()))),
            path => {
                let path = Path::new(path);
                let name = path.file_stem().map_or(path.display().to_string(), |s| s.to_string_lossy().into_owned());
                Ok((name, memocc_core::Weights::load(path)?))
            }
        })
        .collect::<Result<_>>()?;
    let weight_sets = weights.len();
    let prior = crate::weights::prior(classes.classes());
    let name_of = |r: &Row| if r.fusion.uses_gates() && weights.len() > 1 { format!("{} [{}]", r.fusion, weights[r.weights].0) } else { r.fusion.to_string() };
    let mut tables = Vec::new();
    let mut markdown = String::new();
    for input in &args.inputs {
        let scenes = scenes_of(input)?;
        if scenes.is_empty() {
            bail!("{}: no scenes", input.display());
        }
        let mut rows: Vec<Row> = geometries
            .iter()
            .flat_map(|g| modes.iter().flat_map(move |&fusion| (0..if fusion.uses_gates() { weight_sets } else { 1 }).map(move |w| (g, fusion, w))))
            .map(|(g, fusion, w)| Row {
                geometry: g.clone(),
                fusion,
                weights: w,
                counts: OccupancyCounts::new(classes.classes()),
                epr: (0, 0),
                flicker: (0, 0),
                moved: (0, 0),
                fusing: Duration::ZERO,
                frames: 0,
            })
            .collect();
        let mut any_moves = false;
        for scene in &scenes {
            let grid_file = GridFile::read(&scene.join("gt/grid.json"))?;
            let truth = GroundTruth::read(scene)?;
            let source = FrameFolder::open(scene, &SourceOptions { labels: Some(args.labels.clone().into()), ..Default::default() })?;
            let frames = decode_frames(&source)?;
            let mut config = grid_file.mapper_config(classes.classes(), crate::weights::prior(classes.classes()));
            let masked = truth.masked(None);
            let moved = truth.moved();
            any_moves |= moved.is_some();
            for row in rows.iter_mut() {
                config.fusion = row.fusion;
                // Weights are the learned modes' alone: the others decode as they are defined.
                config.weights = if row.fusion.uses_gates() { weights[row.weights].1.clone() } else { prior.clone() };
                let rule = crate::engine::GeometryArgs { geometry: row.geometry.clone(), tsdf_voxel: None, pool_bricks: None };
                rule.apply(&mut config)?;
                let mut mapper = backend.mapper(&config)?;
                // A scene whose objects move is scored against its state at each frame.
                let mut continuous = ContinuousEval::new(classes.classes(), truth.initial().to_vec());
                let progress = bar(frames.len(), &format!("{} {}", row.geometry, name_of(row)));
                // Each frame's labels come back asynchronously while later frames run;
                // steps are scored in frame order as they arrive.
                let start = Instant::now();
                let mut scored = 0;
                for (t, frame) in frames.iter().enumerate() {
                    mapper.integrate(frame)?;
                    mapper.request_labels();
                    let last = t + 1 == frames.len();
                    while let Some(labels) = mapper.next_labels(last)? {
                        if truth.move_frame() == Some(scored) {
                            continuous.change_truth(truth.dense.clone())?;
                        }
                        let mask = truth.mask(scored).with_context(|| format!("{}: no visibility mask for frame {scored}", scene.display()))?;
                        continuous.step(&labels, mask)?;
                        scored += 1;
                        progress.inc(1);
                    }
                }
                row.fusing += start.elapsed();
                progress.finish_and_clear();
                let labels = mapper.read_labels()?;
                row.counts.add(&masked, &labels)?;
                if let Some(moved) = &moved {
                    // An unobserved voxel reads as empty, as the continuous scores read it.
                    let as_pred = |l: u8| if l == memocc_core::metrics::IGNORED { 0 } else { l };
                    let right = (0..labels.len()).filter(|&i| moved[i] && as_pred(labels[i]) == truth.dense[i]).count();
                    row.moved = (row.moved.0 + right as u64, row.moved.1 + moved.iter().filter(|&&m| m).count() as u64);
                }
                row.epr = (row.epr.0 + continuous.still_wrong, row.epr.1 + continuous.wrong_before);
                row.flicker = (row.flicker.0 + continuous.changed, row.flicker.1 + continuous.observed_pairs);
                row.frames += frames.len();
            }
        }
        let title = format!("{} ({} scene{}, labels {}, {})", input.display(), scenes.len(), if scenes.len() == 1 { "" } else { "s" }, args.labels, backend.describe());
        let ratio = |(a, b): (u64, u64)| a as f64 / b.max(1) as f64;
        println!("\n{title}");
        let (moved_head, moved_md, moved_rule) = if any_moves { (format!(" {:>9}", "moved acc"), " moved voxels right |", "---|") } else { (String::new(), "", "") };
        println!("{:<8} {:<28} {:>7} {:>9} {:>7} {:>8} {:>9}{moved_head}", "geometry", "fusion", "mIoU", "geom IoU", "EPR", "flicker", "ms/frame");
        markdown += &format!("\n### {title}\n\n| geometry | fusion | mIoU | geometric IoU | error propagation rate | flicker | ms / frame |{moved_md}\n|---|---|---|---|---|---|---|{moved_rule}\n");
        let mut json_rows = Vec::new();
        for r in &rows {
            let (miou, geom, epr, flicker) = (r.counts.mean_iou(), r.counts.iou()[0].unwrap_or(f64::NAN), ratio(r.epr), ratio(r.flicker));
            let ms = r.fusing.as_secs_f64() * 1e3 / r.frames.max(1) as f64;
            let moved = any_moves.then(|| ratio(r.moved));
            let (moved_text, moved_cell) = moved.map_or((String::new(), String::new()), |m| (format!(" {m:>9.4}"), format!(" {m:.4} |")));
            println!("{:<8} {:<28} {miou:>7.4} {geom:>9.4} {epr:>7.4} {flicker:>8.4} {ms:>9.1}{moved_text}", r.geometry, name_of(r));
            markdown += &format!("| {} | {} | {miou:.4} | {geom:.4} | {epr:.4} | {flicker:.4} | {ms:.1} |{moved_cell}\n", r.geometry, name_of(r));
            json_rows.push(json!({ "geometry": r.geometry, "fusion": r.fusion.to_string(), "weights": weights[r.weights].0, "miou": miou, "geometric_iou": geom, "error_propagation_rate": epr, "flicker": flicker, "moved_voxels_right": moved, "ms_per_frame": ms }));
        }
        tables.push(json!({ "input": input, "scenes": scenes, "labels": args.labels, "backend": backend.describe(), "rows": json_rows }));
    }
    println!("\n(ms/frame includes the per-frame label readback and scoring that continuous evaluation needs)");
    if let Some(built) = backend.0.pipelines_built() {
        println!("GPU pipelines built: {built} (each pass once, shared by every mode and scene)");
    }
    if let Some(out) = &args.out {
        memocc_io::write_bytes(&out.with_extension("json"), serde_json::to_string_pretty(&json!({ "tables": tables, "pipelines_built": backend.0.pipelines_built() }))?.as_bytes())?;
        memocc_io::write_bytes(&out.with_extension("md"), markdown.as_bytes())?;
    }
    Ok(())
}
