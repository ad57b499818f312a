//! `memocc run`: map frame folders into the outputs of DESIGN.md section 7.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::{ClassList, Frame, FusionMode, GridSpec, MapperConfig, Semantics, Weights};
use memocc_io::npy::write_npy;
use memocc_io::{write_map_outputs, FrameFolder, FrameSource, LabelMap, LabelSpace, Layout, PixelValues, Prefetch, SourceOptions};

use crate::engine::Backend;
use crate::progress::bar;
use crate::summary::{print_summary, write_summary, FrameCounts, Metrics, RunSummary, Seconds, SkippedFrame};

#[derive(clap::Args)]
pub struct Args {
    /// A scene folder (ScanNet, 7-Scenes/3DMatch or Replica layout; detected).
    scene: Option<PathBuf>,
    /// A file listing scene folders, one per line (`#` comments); each gets OUT/<name>/.
    #[arg(long, conflicts_with = "scene")]
    scenes: Option<PathBuf>,
    /// With --scenes: run only scenes i, i+n, i+2n, ... (`i/n`, e.g. a SLURM array index).
    #[arg(long, requires = "scenes")]
    shard: Option<String>,
    #[arg(long)]
    out: PathBuf,
    /// `embodiedscan`, `auto` (bounds from the frames, see --voxel), or
    /// `MINX,MINY,MINZ,VOXEL,NX,NY,NZ`. Default: the scene's gt/grid.json if it has one,
    /// else embodiedscan.
    #[arg(long)]
    grid: Option<String>,
    /// Voxel size of `--grid auto`, metres.
    #[arg(long, default_value_t = 0.05)]
    voxel: f32,
    #[arg(long, default_value = "smec")]
    fusion: String,
    /// A weights file (safetensors); default: the shipped hand-set prior.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// gpu or cpu; default: the GPU, else the CPU with a notice.
    #[arg(long)]
    backend: Option<String>,
    /// `START:END:STEP` over the frame list (END exclusive; any part may be empty).
    #[arg(long)]
    frames: Option<String>,
    /// Stop at the first bad frame with a non-zero exit instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Also write steps.npy: the labels after every fused frame (T, nx, ny, nz).
    #[arg(long)]
    record_steps: bool,
    /// Force a layout: scannet, 7scenes, 3dmatch, replica.
    #[arg(long)]
    layout: Option<String>,
    /// Label images folder (relative to the scene or absolute). Default: ScanNet's
    /// label-filt/ when present.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// Map only geometry, even where labels exist.
    #[arg(long, conflicts_with_all = ["labels", "probs", "features"])]
    no_labels: bool,
    /// Per-frame class probabilities instead of labels: FRAME.npy files, float32
    /// (H, W, K) or (K, H, W) over the classes of --label-space (no void channel).
    #[arg(long, conflicts_with_all = ["labels", "features"])]
    probs: Option<PathBuf>,
    /// Per-frame feature maps: FRAME.npy files, float32 (H, W, D) or (D, H, W). The
    /// mapper fuses the D channels; --weights must hold a head mapping them to classes.
    #[arg(long, conflicts_with = "labels")]
    features: Option<PathBuf>,
    /// ScanNet's scannetv2-labels.combined.tsv, to map raw label ids.
    #[arg(long)]
    label_map: Option<PathBuf>,
    /// Class space of the labels: embodiedscan (80 classes) or nyu40.
    #[arg(long, default_value = "embodiedscan")]
    label_space: String,
    /// Frames decoded ahead of the mapper, on worker threads.
    #[arg(long, default_value_t = 8)]
    prefetch: usize,
    #[command(flatten)]
    bank: crate::bank::RunBankArgs,
    /// Set by `memocc export-volume`: also write volume.npy and labels.npy.
    #[arg(skip)]
    pub export_volume: bool,
}

/// Mean colour of the depth points in each voxel: each point looked up in the colour
/// image through the colour camera's intrinsics (same pose: ScanNet registers the two,
/// 7-Scenes users assume it).
struct ColorVolume {
    sums: Vec<[f64; 4]>,
}

impl ColorVolume {
    fn add(&mut self, config: &MapperConfig, frame: &Frame) {
        let (Some(depth), Some(color)) = (&frame.depth, &frame.color) else { return };
        let rows = config.scene_from_world.mul(&frame.camera_to_world).rows_f32();
        let (k, kc) = (frame.intrinsics, color.intrinsics);
        for (p, &d) in depth.iter().enumerate() {
            if !(d > 0.0 && d <= config.depth_max) {
                continue;
            }
            let (x, y) = ((p as u32 % frame.width) as f32, (p as u32 / frame.width) as f32);
            let camera = k.back_project(x, y, d);
            let (u, v) = ((kc.fx * camera[0] / d + kc.cx + 0.5).floor(), (kc.fy * camera[1] / d + kc.cy + 0.5).floor());
            if !(u >= 0.0 && v >= 0.0 && u < color.width as f32 && v < color.height as f32) {
                continue;
            }
            let Some(c) = config.grid.voxel_of_point(memocc_core::Pose::apply_rows(&rows, camera)) else { continue };
            let at = (v as usize * color.width as usize + u as usize) * 3;
            let s = &mut self.sums[config.grid.voxel_index(c[0], c[1], c[2])];
            for (sum, &value) in s.iter_mut().zip(&color.rgb[at..at + 3]) {
                *sum += value as f64 / 255.0;
            }
            s[3] += 1.0;
        }
    }

    /// (R, G, B, occupancy) x (nx, ny, nz), channel-first as PyTorch's Conv3d takes it.
    fn volume(&self, labels: &[u8]) -> Vec<f32> {
        let n = labels.len();
        let mut out = vec![0.0f32; 4 * n];
        for (i, s) in self.sums.iter().enumerate() {
            if s[3] > 0.0 {
                for ch in 0..3 {
                    out[ch * n + i] = (s[ch] / s[3]) as f32;
                }
            }
            out[3 * n + i] = (labels[i] != 0 && labels[i] != 255) as u8 as f32;
        }
        out
    }
}

/// `START:END:STEP` applied to `0..len`.
fn frame_range(spec: Option<&str>, len: usize) -> Result<Vec<usize>> {
    let Some(spec) = spec else { return Ok((0..len).collect()) };
    let parts: Vec<&str> = spec.split(':').collect();
    let num = |i: usize, default: usize| -> Result<usize> {
        match parts.get(i).map(|p| p.trim()).filter(|p| !p.is_empty()) {
            None => Ok(default),
            Some(p) => p.parse().with_context(|| format!("--frames {spec}: '{p}' is not a whole number")),
        }
    };
    if parts.len() > 3 {
        bail!("--frames {spec}: expected START:END:STEP");
    }
    let (start, end, step) = (num(0, 0)?, num(1, len)?.min(len), num(2, 1)?);
    if step == 0 {
        bail!("--frames {spec}: STEP must be at least 1");
    }
    Ok((start..end).step_by(step).collect())
}

fn label_space(name: &str) -> Result<LabelSpace> {
    match name {
        "embodiedscan" => Ok(LabelSpace::EmbodiedScan),
        "nyu40" => Ok(LabelSpace::Nyu40),
        _ => bail!("--label-space {name}: expected embodiedscan or nyu40"),
    }
}

/// What the scene's labels are, once the options and the folder are combined.
struct Labelling {
    options: SourceOptions,
    /// K of the mapper; 1 ("occupied") when mapping geometry only.
    classes: ClassList,
    description: String,
}

const GEOMETRY_ONLY: &str = "0\tempty\n1\toccupied\n";

fn labelling(scene: &Path, args: &Args, grid_file: Option<&memocc_io::grid_file::GridFile>) -> Result<Labelling> {
    let mut options = SourceOptions { layout: args.layout.as_deref().map(str::parse::<Layout>).transpose()?, ..Default::default() };
    let space = label_space(&args.label_space)?;
    let classes = match space {
        LabelSpace::EmbodiedScan => ClassList::embodiedscan(),
        LabelSpace::Nyu40 => ClassList::nyu40(),
    };
    let geometry = || Ok(Labelling {
        options: SourceOptions { layout: options.layout, ..Default::default() },
        classes: ClassList::parse(GEOMETRY_ONLY, "geometry").expect("valid"),
        description: "none: geometry only (one class, occupied)".into(),
    });
    if args.no_labels {
        return geometry();
    }
    if let Some(dir) = &args.probs {
        options.values = Some((dir.clone(), PixelValues::Probs));
        return Ok(Labelling { options, classes, description: format!("probabilities from {}, {} classes", dir.display(), space.classes()) });
    }
    if let Some(dir) = &args.features {
        options.values = Some((dir.clone(), PixelValues::Features));
        return Ok(Labelling { options, classes, description: format!("features from {}, mapped to {} classes by the head", dir.display(), space.classes()) });
    }
    // memocc-synth scenes store class ids directly; real ScanNet stores raw ids.
    let direct = grid_file.is_some_and(|g| g.label_space == "embodiedscan-80") && space == LabelSpace::EmbodiedScan;
    let folder = match &args.labels {
        Some(folder) => folder.clone(),
        None if scene.join("label-filt").is_dir() => PathBuf::from("label-filt"),
        None => return geometry(),
    };
    options.labels = Some(folder.clone());
    if let Some(tsv) = &args.label_map {
        options.label_map = Some(LabelMap::read(tsv, space)?);
    } else if !direct && folder.ends_with("label-filt") {
        bail!(
            "{}: label-filt/ holds raw ScanNet ids; pass --label-map scannetv2-labels.combined.tsv (or --no-labels, or --labels DIR with class ids)",
            scene.display()
        );
    }
    let mapped = if options.label_map.is_some() { " through the label table" } else { "" };
    Ok(Labelling { options, classes, description: format!("{}{mapped}, {} classes", folder.display(), space.classes()) })
}

/// `--grid auto`: the bounds of the depth points of every 10th selected frame
/// (every 8th pixel), trimmed of the outer 0.5 % on each axis, plus one voxel.
fn auto_grid(source: &FrameFolder, order: &[usize], voxel: f32, config: &MapperConfig) -> Result<GridSpec> {
    let mut points: [Vec<f32>; 3] = Default::default();
    for &i in order.iter().step_by(10) {
        let Ok(frame) = source.load(i) else { continue };
        let Some(depth) = &frame.depth else { continue };
        let scene_from_camera = config.scene_from_world.mul(&frame.camera_to_world).rows_f32();
        let k = frame.intrinsics;
        for (p, &d) in depth.iter().enumerate().step_by(8) {
            if d > 0.0 && d <= config.depth_max {
                let (x, y) = ((p as u32 % frame.width) as f32, (p as u32 / frame.width) as f32);
                let s = memocc_core::Pose::apply_rows(&scene_from_camera, k.back_project(x, y, d));
                for a in 0..3 {
                    points[a].push(s[a]);
                }
            }
        }
    }
    if points[0].is_empty() {
        bail!("--grid auto: no valid depth in the frames to take bounds from");
    }
    let mut min = [0f32; 3];
    let mut dims = [0u32; 3];
    for a in 0..3 {
        let v = &mut points[a];
        v.sort_by(f32::total_cmp);
        let (lo, hi) = (v[v.len() / 200], v[v.len() - 1 - v.len() / 200]);
        min[a] = lo - voxel;
        dims[a] = (((hi - lo) / voxel).ceil() as u32 + 2).max(1);
    }
    let grid = GridSpec { min, voxel, dims };
    grid.validate()?;
    Ok(grid)
}

/// Map one scene into `out`. Returns the summary written to `out/summary.json`.
fn run_scene(scene: &Path, out: &Path, args: &Args, backend: &Backend) -> Result<RunSummary> {
    let start = Instant::now();
    let grid_path = scene.join("gt/grid.json");
    let grid_file = if grid_path.exists() { Some(memocc_io::grid_file::GridFile::read(&grid_path)?) } else { None };
    let labelling = labelling(scene, args, grid_file.as_ref())?;
    let source = FrameFolder::open(scene, &labelling.options)?;
    let order = frame_range(args.frames.as_deref(), source.len())?;
    if order.is_empty() {
        bail!("{}: --frames selects no frame of {}", scene.display(), source.len());
    }
    let classes = labelling.classes.classes();
    let weights = match &args.weights {
        Some(path) => Weights::load(path)?,
        None => crate::weights::prior(classes),
    };
    let mut config = match &grid_file {
        Some(g) => g.mapper_config(classes, weights),
        None => MapperConfig { scene_from_world: source.scene_from_world(), ..MapperConfig::new(GridSpec::EMBODIEDSCAN, classes, weights) },
    };
    config.fusion = args.fusion.parse::<FusionMode>()?;
    match args.grid.as_deref() {
        Some("auto") => config.grid = auto_grid(&source, &order, args.voxel, &config)?,
        Some(text) => config.grid = text.parse::<GridSpec>()?,
        None => {} // the scene's grid file's, else EmbodiedScan's
    }
    config.truncation = config.grid.half_diagonal();
    if args.features.is_some() {
        // The feature width comes from the first frame whose features load.
        let dim = order.iter().find_map(|&i| match source.load(i) {
            Ok(Frame { semantics: Semantics::Features { dim, .. }, .. }) => Some(dim),
            _ => None,
        });
        config.features = Some(dim.with_context(|| format!("{}: no frame's features could be read", scene.display()))?);
    }
    let mut mapper = backend.mapper(&config)?;
    let scene_bank = crate::bank::SceneBank::open(&args.bank, &config)?;
    if let Some(b) = &scene_bank {
        mapper.attach_bank(b.session()?)?;
    }

    let geometry_only = labelling.options.labels.is_none() && labelling.options.values.is_none();
    let source: Arc<dyn FrameSource> = Arc::new(source);
    let frames = Prefetch::new(source.clone(), order.clone(), 2, args.prefetch);
    let progress = bar(order.len(), "mapping");
    let (mut waited, mut fusing) = (Duration::ZERO, Duration::ZERO);
    let mut skipped: Vec<SkippedFrame> = Vec::new();
    let mut steps: Vec<u8> = Vec::new();
    let mut fused_indices: Vec<usize> = Vec::new();
    let mut colors = args.export_volume.then(|| ColorVolume { sums: vec![[0.0; 4]; config.grid.voxel_count()] });
    let mut clock = Instant::now();
    for (index, frame) in frames {
        waited += clock.elapsed();
        let result = frame.map_err(anyhow::Error::from).and_then(|mut frame: Frame| {
            if geometry_only {
                frame.semantics = Semantics::Labels(vec![1; frame.pixel_count()]);
            }
            let fuse_start = Instant::now();
            let r = mapper.integrate(&frame).map_err(anyhow::Error::from);
            fusing += fuse_start.elapsed();
            if let (Ok(()), Some(colors)) = (&r, colors.as_mut()) {
                colors.add(&config, &frame);
            }
            r
        });
        if let Err(e) = result {
            let skip = SkippedFrame { frame: source.frame_name(index), reason: format!("{e:#}") };
            if args.strict {
                progress.abandon();
                bail!("frame {} of {}: {} (--strict stops at the first bad frame)", skip.frame, scene.display(), skip.reason);
            }
            progress.println(format!("skipped frame {}: {}", skip.frame, skip.reason));
            skipped.push(skip);
        } else {
            fused_indices.push(index);
            if args.record_steps {
                // Read back while later frames run (see the drain after the loop).
                mapper.request_labels();
                while let Some(labels) = mapper.next_labels(false)? {
                    steps.extend(labels);
                }
            }
        }
        progress.inc(1);
        clock = Instant::now();
    }
    progress.finish_and_clear();
    while let Some(labels) = mapper.next_labels(true)? {
        steps.extend(labels);
    }
    let scene_id = scene.file_name().unwrap_or(scene.as_os_str()).to_string_lossy().into_owned();
    let bank_summary = scene_bank.map(|b| b.finish(mapper.as_mut(), &scene_id)).transpose()?;
    let fused = order.len() - skipped.len();
    let finish_start = Instant::now();
    let (labels, confidence) = (mapper.read_labels()?, mapper.read_confidence()?);
    let finishing = finish_start.elapsed();
    let map_seconds = start.elapsed();

    let write_start = Instant::now();
    let title = format!("{} ({}, {fused} frames)", scene.file_name().unwrap_or_default().to_string_lossy(), config.fusion);
    let mut outputs = write_map_outputs(out, &config.grid, &labels, &confidence, &labelling.classes, &title)?;
    if let Some(colors) = &colors {
        let d = config.grid.dims.map(|d| d as u64);
        let (volume, labels_path) = (out.join("volume.npy"), out.join("labels.npy"));
        write_npy(&volume, &[4, d[0], d[1], d[2]], &colors.volume(&labels))?;
        write_npy(&labels_path, &d, &labels)?;
        outputs.extend([volume, labels_path]);
    }
    if args.record_steps {
        let path = out.join("steps.npy");
        let d = config.grid.dims;
        write_npy(&path, &[fused as u64, d[0] as u64, d[1] as u64, d[2] as u64], &steps)?;
        outputs.push(path);
    }
    let metrics = match &grid_file {
        Some(g) if scene.join("gt/occupancy.npy").exists() && g.grid() == config.grid => {
            let truth = memocc_io::ground_truth::scene_ground_truth(scene, g)?;
            let mut counts = memocc_core::metrics::OccupancyCounts::new(classes);
            counts.add(&truth, &labels)?;
            Some(Metrics { miou: counts.mean_iou(), geometric_iou: counts.iou()[0], per_class_iou: counts.iou() })
        }
        _ => None,
    };
    let mut reasons = std::collections::BTreeMap::<String, usize>::new();
    for s in &skipped {
        // Group by the problem, without the file it happened in.
        let problem = s.reason.split_once(": ").map_or(s.reason.as_str(), |(_, p)| p);
        *reasons.entry(problem.trim().to_string()).or_default() += 1;
    }
    let summary = RunSummary {
        scene: scene.to_path_buf(),
        source: source.describe(),
        frames: FrameCounts {
            read: order.len(),
            fused,
            skipped: skipped.len(),
            fused_indices,
            skipped_frames: skipped,
            skip_reasons: reasons,
        },
        backend: backend.describe(),
        fusion: config.fusion.to_string(),
        labels: labelling.description,
        grid: config.grid.into(),
        seconds: Seconds {
            waiting_for_frames: waited.as_secs_f64(),
            fusing: fusing.as_secs_f64(),
            finishing_and_readback: finishing.as_secs_f64(),
            writing_outputs: write_start.elapsed().as_secs_f64(),
            total: start.elapsed().as_secs_f64(),
        },
        frames_per_second: fused as f64 / map_seconds.as_secs_f64(),
        metrics,
        bank: bank_summary,
        outputs,
    };
    write_summary(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// `i/n` with i < n.
fn parse_shard(text: &str) -> Result<(usize, usize)> {
    let parsed = text.split_once('/').and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
    match parsed {
        Some((i, n)) if n > 0 && i < n => Ok((i, n)),
        _ => bail!("--shard {text}: expected i/n with 0 <= i < n"),
    }
}

pub fn run(args: Args) -> Result<()> {
    let backend = Backend::pick(args.backend.as_deref())?;
    let Some(list) = &args.scenes else {
        let scene = args.scene.as_deref().context("give a SCENE folder or --scenes LIST")?;
        let summary = run_scene(scene, &args.out, &args, &backend)?;
        print_summary(&summary);
        return Ok(());
    };
    let scenes = memocc_io::scene_list::read_scene_list(list)?;
    let (shard, shards) = args.shard.as_deref().map(parse_shard).transpose()?.unwrap_or((0, 1));
    let mine: Vec<&PathBuf> = scenes.iter().enumerate().filter(|(i, _)| i % shards == shard).map(|(_, s)| s).collect();
    eprintln!("{} of {} scenes in shard {shard}/{shards}", mine.len(), scenes.len());
    let mut failed = 0;
    for scene in mine {
        let name = scene.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        match run_scene(scene, &args.out.join(&name), &args, &backend) {
            Ok(summary) => print_summary(&summary),
            Err(e) if !args.strict => {
                eprintln!("error: {}: {e:#}", scene.display());
                failed += 1;
            }
            Err(e) => return Err(e.context(format!("scene {}", scene.display()))),
        }
    }
    if failed > 0 {
        bail!("{failed} scene(s) failed");
    }
    Ok(())
}
