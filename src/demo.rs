//! `memocc demo`: a synthetic room with known truth, mapped with SmeC and with the
//! mean-over-views baseline on the same noisy labels, scored as EmbodiedScan scores
//! occupancy, with pictures. The first thing a new user runs.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context as _, Result};
use memocc_core::metrics::OccupancyCounts;
use memocc_core::{ClassList, FusionMode};
use memocc_io::grid_file::GridFile;
use memocc_io::ground_truth::scene_ground_truth;
use memocc_io::{pictures, write_map_outputs, write_png, FrameFolder, SourceOptions};
use serde_json::json;

use crate::engine::{decode_frames, map_frames, Backend, MapResult};
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Output folder: the scene goes to OUT/scene, the maps and summary.json to OUT.
    #[arg(long, default_value = "memocc-demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Strength of the segmentation noise in the labels the mapper sees.
    #[arg(long, default_value_t = 0.25)]
    seg_noise: f32,
    /// Map on the CPU twins even when there is a GPU.
    #[arg(long)]
    cpu: bool,
    #[command(flatten)]
    geometry: crate::engine::GeometryArgs,
}

fn score(result: &MapResult, truth: &[u8], classes: &ClassList) -> Result<serde_json::Value> {
    let mut counts = OccupancyCounts::new(classes.classes());
    counts.add(truth, &result.labels)?;
    let per_class: serde_json::Map<String, serde_json::Value> = counts
        .iou()
        .into_iter()
        .enumerate()
        .filter_map(|(j, iou)| iou.map(|v| (if j == 0 { "empty (geometry)".to_string() } else { classes.name(j as u32).to_string() }, json!(v))))
        .collect();
    Ok(json!({
        "miou": counts.mean_iou(),
        "geometric_iou": counts.iou()[0],
        "per_class_iou": per_class,
        "frames_fused": result.fused,
        "frames_skipped": result.skipped.iter().map(|(i, why)| json!({ "frame": i, "reason": why })).collect::<Vec<_>>(),
        "ms_per_frame": result.elapsed.as_secs_f64() * 1e3 / result.fused.max(1) as f64,
    }))
}

pub fn run(args: Args) -> Result<()> {
    let start = Instant::now();
    let scene = args.out.join("scene");
    let opts = memocc_synth::SynthOptions { seed: args.seed, frames: args.frames, seg_noise: args.seg_noise, ..Default::default() };
    let progress = bar(args.frames, "rendering");
    let info = memocc_synth::generate(&opts, &scene, &|done, _| progress.set_position(done as u64))?;
    progress.finish_and_clear();
    let generated = start.elapsed();

    let grid_file = GridFile::read(&scene.join("gt/grid.json"))?;
    let folder = FrameFolder::open(&scene, &SourceOptions { labels: Some("label-pred".into()), ..Default::default() })?;
    let frames = decode_frames(&folder)?;
    let truth = scene_ground_truth(&scene, &grid_file)?;
    let classes = ClassList::embodiedscan();
    let backend = Backend::pick(args.cpu.then_some("cpu"))?;

    let mut config = grid_file.mapper_config(classes.classes(), crate::weights::prior(classes.classes()));
    args.geometry.apply(&mut config)?;
    let mut results = Vec::new();
    for fusion in [FusionMode::Smec, FusionMode::Mean] {
        config.fusion = fusion;
        config.weights = crate::weights::default_weights(fusion, classes.classes());
        let progress = bar(frames.len(), &format!("mapping {fusion}"));
        let result = map_frames(&backend, &config, &frames, || progress.inc(1))?;
        progress.finish_and_clear();
        results.push((fusion, result));
    }

    let grid = config.grid;
    let (smec, mean) = (&results[0].1, &results[1].1);
    let outputs = write_map_outputs(&args.out, &grid, &smec.labels, &smec.confidence, &classes, "memocc demo: smec")?;
    let extra = [
        (args.out.join("topdown-mean.png"), pictures::topdown(&grid, &mean.labels, &classes, "memocc demo: mean over views")),
        (args.out.join("topdown-truth.png"), pictures::topdown(&grid, &truth, &classes, "ground truth (visible voxels)")),
    ];
    for (path, img) in &extra {
        write_png(path, img)?;
    }
    let trajectory: Vec<[f32; 3]> = frames.iter().map(|f| config.scene_from_world.mul(&f.camera_to_world).translation().map(|x| x as f32)).collect();
    let view = crate::render::MapView { grid, labels: &smec.labels, classes: Some(&classes), mesh: None, trajectory: &trajectory, title: "memocc demo: smec".into() };
    let render_png = crate::render::write_render_png(&args.out, backend.context(), &view)?;
    let generator = json!({ "command": "memocc demo", "seed": args.seed, "fusion": "smec" });
    let grid_json = crate::frames::write_output_grid(&args.out, &grid, &config.scene_from_world, &grid_file.label_space, frames.len(), generator)?;
    let mut fusion_json = serde_json::Map::new();
    for (fusion, result) in &results {
        fusion_json.insert(fusion.to_string(), score(result, &truth, &classes)?);
    }
    let summary = json!({
        "scene": scene,
        "seed": args.seed,
        "frames": frames.len(),
        "labels": "label-pred",
        "seg_noise": args.seg_noise,
        "label_pixel_disagreement": info.label_pixel_disagreement,
        "backend": backend.describe(),
        "grid": { "min": grid.min, "voxel": grid.voxel, "dims": grid.dims },
        "weights": "assets/weights/trained-embodiedscan80.safetensors (trained by `memocc train`, README \"Training\")",
        "metric": "EmbodiedScan OccupancyMetric: IoU per class over voxels visible in any frame; mean includes geometry (entry 0)",
        "geometry": config.geometry.name(),
        "fusion": fusion_json,
        "seconds": { "generate": generated.as_secs_f64(), "total": start.elapsed().as_secs_f64() },
        "outputs": outputs.iter().chain(extra.iter().map(|(p, _)| p)).chain([&render_png, &grid_json]).collect::<Vec<_>>(),
    });
    let summary_path = args.out.join("summary.json");
    memocc_io::write_bytes(&summary_path, serde_json::to_string_pretty(&summary)?.as_bytes()).context("writing summary.json")?;

    println!("memocc demo: a synthetic room (seed {}), {} frames, {} classes present", args.seed, frames.len(), info.classes_present.len());
    println!("labels seen by the mapper: label-pred, {:.0} % of pixels wrong", 100.0 * info.label_pixel_disagreement);
    println!("backend: {}, geometry: {}", backend.describe(), config.geometry.name());
    for (fusion, result) in &results {
        let mut counts = OccupancyCounts::new(classes.classes());
        counts.add(&truth, &result.labels)?;
        println!(
            "  {:<5} mIoU {:.3}  geometric IoU {:.3}  {:.1} ms/frame",
            fusion.to_string(),
            counts.mean_iou(),
            counts.iou()[0].unwrap_or(f64::NAN),
            result.elapsed.as_secs_f64() * 1e3 / result.fused.max(1) as f64
        );
    }
    println!("wrote {} (maps, render.png, topdown.png, summary.json) in {:.1} s", args.out.display(), start.elapsed().as_secs_f64());
    Ok(())
}
