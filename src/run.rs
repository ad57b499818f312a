//! `memocc run`: map frame folders into the outputs of docs/ARCHITECTURE.md section 7.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context as _, Result};
use memocc_core::{ClassList, Frame, FusionMode, GridSpec, MapperConfig, Semantics};
use memocc_io::npy::write_npy;
use memocc_io::grid_file::GridFile;
use memocc_io::{write_map_outputs, FrameFolder, FrameSource, LabelMap, LabelSpace, Layout, PixelValues, SourceOptions};

use crate::engine::Backend;
use crate::checkpoint::{Checkpoints, RunProgress};
use crate::frames::{frame_loop, frame_range, label_space, scene_grid_file, write_output_grid, FrameArgs, FrameLoop, FrameSink, LabelArgs};
use crate::summary::{print_summary, write_summary, Metrics, RunSummary, Seconds};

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
    /// A weights file (safetensors), or `prior` for the hand-set prior; default: the
    /// shipped trained weights for the modes with learned gates on the EmbodiedScan
    /// classes, else the prior (the baselines decode by the evidence argmax).
    #[arg(long)]
    weights: Option<String>,
    /// gpu or cpu; default: the GPU, else the CPU with a notice.
    #[arg(long)]
    backend: Option<String>,
    /// Also write steps.npy: the labels after every fused frame (T, nx, ny, nz).
    #[arg(long)]
    record_steps: bool,
    #[command(flatten)]
    geometry: crate::engine::GeometryArgs,
    #[command(flatten)]
    pub labels: LabelArgs,
    #[command(flatten)]
    pub input: FrameArgs,
    #[command(flatten)]
    bank: crate::bank::RunBankArgs,
    /// Save OUT/checkpoint.safetensors every N frames, for --resume (README, "Resumable runs").
    #[arg(long, value_name = "N")]
    checkpoint_every: Option<usize>,
    /// Continue from OUT/checkpoint.safetensors where there is one (made with the same
    /// settings); start afresh where there is none. With --scenes, a scene with its
    /// summary.json and no checkpoint is finished and is not run again.
    #[arg(long)]
    resume: bool,
}

/// What a checkpoint must have been made with to be resumed by this run: the readable
/// settings, and a digest of the whole mapper configuration (weights included).
fn checkpoint_settings(scene: &Path, args: &Args, backend: &Backend, config: &MapperConfig, order: &[usize]) -> serde_json::Value {
    use std::hash::{Hash, Hasher};
    let digest = |text: String| {
        let mut h = std::hash::DefaultHasher::new();
        text.hash(&mut h);
        format!("{:016x}", h.finish())
    };
    serde_json::json!({
        "scene": scene,
        "backend": backend.describe(),
        "fusion": config.fusion.to_string(),
        "grid": format!("{:?}", config.grid),
        "frames": format!("{} frames, {:?}..{:?}, order {}", order.len(), order.first(), order.last(), digest(format!("{order:?}"))),
        "record_steps": args.record_steps,
        "bank": args.bank.bank,
        "labels": format!("{:?}", args.labels),
        "mapper configuration": digest(format!("{config:?}")),
    })
}

/// Test hook: destroy the GPU device (what a driver reset does) before the frame after
/// this many fused frames (tests/resume_cli.rs: the run stops, the checkpoint stays).
const LOSE_DEVICE_ENV: &str = "MEMOCC_TEST_LOSE_DEVICE_AFTER";

/// The per-frame work of `run_scene`: fuse, keep the trajectory and steps, checkpoint.
struct SceneSink<'a> {
    mapper: &'a mut dyn memocc_gpu::Mapper,
    config: &'a MapperConfig,
    geometry_only: bool,
    record_steps: bool,
    progress: RunProgress,
    checkpoints: &'a Checkpoints,
    lose_device: Option<(usize, &'a memocc_gpu::Context)>,
}

impl FrameSink for SceneSink<'_> {
    fn fuse(&mut self, _index: usize, mut frame: Frame, _: Option<&Frame>) -> Result<()> {
        if let Some((after, ctx)) = self.lose_device {
            if self.mapper.frames_integrated() as usize == after {
                ctx.device.destroy();
            }
        }
        if self.geometry_only {
            frame.semantics = Semantics::Labels(vec![1; frame.pixel_count()]);
        }
        let fuse_start = Instant::now();
        let r = self.mapper.integrate(&frame);
        self.progress.fusing += fuse_start.elapsed();
        r?;
        self.progress.trajectory.push(self.config.scene_from_world.mul(&frame.camera_to_world).translation().map(|x| x as f32));
        if self.record_steps {
            // Read back while later frames run (see the drain after the loop).
            self.mapper.request_labels();
            while let Some(labels) = self.mapper.next_labels(false)? {
                self.progress.steps.extend(labels);
            }
        }
        Ok(())
    }

    fn after(&mut self, frames: &FrameLoop) -> Result<()> {
        self.checkpoints.after_frame(self.mapper, frames, &mut self.progress);
        Ok(())
    }

    fn wants_next(&self) -> bool {
        false
    }
}

/// What the scene's labels are, once the options and the folder are combined.
pub struct Labelling {
    pub options: SourceOptions,
    /// K of the mapper; 1 ("occupied") when mapping geometry only.
    pub classes: ClassList,
    pub description: String,
    /// How grid.json names the class ids' space: `embodiedscan-80`, `nyu40-40`,
    /// `geometry-1`.
    pub label_space: String,
}

const GEOMETRY_ONLY: &str = "0\tempty\n1\toccupied\n";

pub fn labelling(scene: &Path, args: &LabelArgs, layout: Option<Layout>, grid_file: Option<&GridFile>) -> Result<Labelling> {
    let mut options = SourceOptions { layout, ..Default::default() };
    let space = label_space(&args.label_space)?;
    let space_name = format!("{}-{}", args.label_space, space.classes());
    let classes = match space {
        LabelSpace::EmbodiedScan => ClassList::embodiedscan(),
        LabelSpace::Nyu40 => ClassList::nyu40(),
    };
    let geometry = || Ok(Labelling {
        options: SourceOptions { layout: options.layout, ..Default::default() },
        classes: ClassList::parse(GEOMETRY_ONLY, "geometry").expect("valid"),
        description: "none: geometry only (one class, occupied)".into(),
        label_space: "geometry-1".into(),
    });
    if args.no_labels {
        return geometry();
    }
    if let Some(dir) = &args.probs {
        options.values = Some((dir.clone(), PixelValues::Probs));
        return Ok(Labelling { options, classes, description: format!("probabilities from {}, {} classes", dir.display(), space.classes()), label_space: space_name });
    }
    if let Some(dir) = &args.features {
        options.values = Some((dir.clone(), PixelValues::Features));
        return Ok(Labelling { options, classes, description: format!("features from {}, mapped to {} classes by the head", dir.display(), space.classes()), label_space: space_name });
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
    Ok(Labelling { options, classes, description: format!("{}{mapped}, {} classes", folder.display(), space.classes()), label_space: space_name })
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

/// The mesh of `mesh.ply`: the geometry layer's marching-cubes mesh (scene frame, as
/// `map.ply`), each vertex in the class colour of the label of the voxel it lies in;
/// vertices in free, unobserved or off-grid voxels keep the fused colour of the frames.
fn label_mesh(mut mesh: memocc_core::tsdf::Mesh, grid: &GridSpec, labels: &[u8]) -> memocc_core::tsdf::Mesh {
    for (p, colour) in mesh.positions.iter().zip(mesh.colors.iter_mut()) {
        if let Some(v) = grid.voxel_of_point(*p) {
            let label = labels[grid.voxel_index(v[0], v[1], v[2])];
            if label != 0 && label != memocc_core::params::UNOBSERVED {
                *colour = memocc_core::class_colour(label as u32);
            }
        }
    }
    mesh
}

/// Map one scene into `out`. Returns the summary written to `out/summary.json`.
fn run_scene(scene: &Path, out: &Path, args: &Args, backend: &Backend) -> Result<RunSummary> {
    let start = Instant::now();
    let grid_file = scene_grid_file(scene)?;
    let labelling = labelling(scene, &args.labels, args.input.layout()?, grid_file.as_ref())?;
    let source = FrameFolder::open(scene, &labelling.options)?;
    let order = frame_range(args.input.frames.as_deref(), source.len())?;
    if order.is_empty() {
        bail!("{}: --frames selects no frame of {}", scene.display(), source.len());
    }
    let classes = labelling.classes.classes();
    let fusion = args.fusion.parse::<FusionMode>()?;
    let weights = crate::weights::choose(args.weights.as_deref(), fusion, classes, args.labels.features.is_some())?;
    let mut config = match &grid_file {
        Some(g) => g.mapper_config(classes, weights),
        None => MapperConfig { scene_from_world: source.scene_from_world(), ..MapperConfig::new(GridSpec::EMBODIEDSCAN, classes, weights) },
    };
    config.fusion = fusion;
    match args.grid.as_deref() {
        Some("auto") => config.grid = auto_grid(&source, &order, args.voxel, &config)?,
        Some(text) => config.grid = text.parse::<GridSpec>()?,
        None => {} // the scene's grid file's, else EmbodiedScan's
    }
    config.truncation = config.grid.half_diagonal();
    args.geometry.apply(&mut config)?;
    if args.labels.features.is_some() {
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
    let checkpoints = Checkpoints::new(out, args.checkpoint_every, checkpoint_settings(scene, args, backend, &config, &order))?;
    let resumed = if args.resume { checkpoints.resume(mapper.as_mut())? } else { None };
    if !args.resume && checkpoints.path.exists() {
        eprintln!("note: {} is left from an earlier run; this run starts afresh (--resume continues from it)", checkpoints.path.display());
    }
    let resumed_at = resumed.as_ref().map(|(frames, _)| frames.done);
    let fused_before = resumed.as_ref().map_or(0, |(frames, _)| frames.fused());
    if let Some(done) = resumed_at {
        eprintln!("resuming {} from {} after {done} of {} frames", scene.display(), checkpoints.path.display(), order.len());
    }
    let (done_so_far, progress) = resumed.unwrap_or_else(|| (FrameLoop::new(order.len()), RunProgress::default()));
    let source: Arc<dyn FrameSource> = Arc::new(source);
    let lose_device = std::env::var(LOSE_DEVICE_ENV).ok().and_then(|n| n.parse().ok()).zip(backend.context());
    let mut sink = SceneSink { mapper: mapper.as_mut(), config: &config, geometry_only, record_steps: args.record_steps, progress, checkpoints: &checkpoints, lose_device };
    let frames = frame_loop(source.clone(), &order, &args.input, scene, "mapping", done_so_far, &mut sink)?;
    let RunProgress { trajectory, mut steps, fusing } = sink.progress;
    while let Some(labels) = mapper.next_labels(true)? {
        steps.extend(labels);
    }
    let scene_id = scene.file_name().unwrap_or(scene.as_os_str()).to_string_lossy().into_owned();
    let bank_summary = scene_bank.map(|b| b.finish(mapper.as_mut(), &scene_id)).transpose()?;
    let fused = frames.fused();
    let finish_start = Instant::now();
    let (labels, confidence) = (mapper.read_labels()?, mapper.read_confidence()?);
    let pool = mapper.brick_pool()?;
    crate::engine::warn_if_pool_full(&pool, &scene.display().to_string());
    let finishing = finish_start.elapsed();
    let map_seconds = start.elapsed();

    let write_start = Instant::now();
    let title = format!("{} ({}, {fused} frames)", scene.file_name().unwrap_or_default().to_string_lossy(), config.fusion);
    let mut outputs = write_map_outputs(out, &config.grid, &labels, &confidence, &labelling.classes, &title)?;
    // Geometry only: the mesh keeps the frames' colours (every occupied voxel is "occupied").
    let mesh = mapper.geometry_mesh()?.map(|mesh| if geometry_only { mesh } else { label_mesh(mesh, &config.grid, &labels) });
    if let Some(mesh) = &mesh {
        let path = out.join("mesh.ply");
        let colours = if geometry_only { "in the fused colour of the frames" } else { "coloured by label" };
        memocc_io::mesh_ply::write_mesh_ply(&path, mesh, &format!("memocc run: {title}, the TSDF's mesh {colours}"))?;
        outputs.push(path);
    }
    let view = crate::render::MapView {
        grid: config.grid,
        labels: &labels,
        classes: (!geometry_only).then_some(&labelling.classes),
        mesh: mesh.as_ref(),
        trajectory: &trajectory,
        title: format!("memocc run: {title}"),
    };
    outputs.push(crate::render::write_render_png(out, backend.context(), &view)?);
    if args.record_steps {
        let path = out.join("steps.npy");
        let d = config.grid.dims;
        write_npy(&path, &[fused as u64, d[0] as u64, d[1] as u64, d[2] as u64], &steps)?;
        outputs.push(path);
    }
    let generator = serde_json::json!({ "command": "memocc run", "scene": scene, "fusion": config.fusion.to_string(), "frames_fused": fused });
    outputs.push(write_output_grid(out, &config.grid, &config.scene_from_world, &labelling.label_space, order.len(), generator)?);
    let metrics = match &grid_file {
        Some(g) if scene.join("gt/occupancy.npy").exists() && g.grid() == config.grid => {
            let truth = memocc_io::ground_truth::scene_ground_truth(scene, g)?;
            let mut counts = memocc_core::metrics::OccupancyCounts::new(classes);
            counts.add(&truth, &labels)?;
            Some(Metrics { miou: counts.mean_iou(), geometric_iou: counts.iou()[0], per_class_iou: counts.iou() })
        }
        _ => None,
    };
    let waited = frames.waited;
    let summary = RunSummary {
        scene: scene.to_path_buf(),
        source: source.describe(),
        frames: frames.counts(),
        backend: backend.describe(),
        fusion: config.fusion.to_string(),
        geometry: config.geometry.name().to_string(),
        labels: labelling.description,
        grid: config.grid.into(),
        brick_pool: (&pool).into(),
        seconds: Seconds {
            waiting_for_frames: waited.as_secs_f64(),
            fusing: fusing.as_secs_f64(),
            finishing_and_readback: finishing.as_secs_f64(),
            writing_outputs: write_start.elapsed().as_secs_f64(),
            total: start.elapsed().as_secs_f64(),
        },
        frames_per_second: (fused - fused_before) as f64 / map_seconds.as_secs_f64(),
        resumed_after: resumed_at,
        metrics,
        bank: bank_summary,
        outputs,
    };
    write_summary(&out.join("summary.json"), &summary)?;
    checkpoints.finish()?;
    Ok(summary)
}

/// Under --resume, a scene whose outputs were all written (summary.json, and no
/// checkpoint left) is not run again.
fn finished_earlier(args: &Args, out: &Path) -> bool {
    let done = args.resume && out.join("summary.json").exists() && !out.join(crate::checkpoint::FILE).exists();
    if done {
        eprintln!("{}: finished earlier (summary.json, no checkpoint); --resume leaves it", out.display());
    }
    done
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
        if finished_earlier(&args, &args.out) {
            return Ok(());
        }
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
        if finished_earlier(&args, &args.out.join(&name)) {
            continue;
        }
        match run_scene(scene, &args.out.join(&name), &args, &backend) {
            Ok(summary) => print_summary(&summary),
            Err(e) if !args.input.strict => {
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
