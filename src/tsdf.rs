//! `memocc tsdf`: the seed pipeline's geometry (docs/ARCHITECTURE.md section 4b). Every frame integrated
//! into a TSDF with colour on sparse bricks, then `mesh.ply`, the brick file, grid.json
//! and summary.json.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::tsdf::{Mesh, TsdfConfig};
use memocc_core::{GridSpec, Pose};
use memocc_io::mesh_ply::write_mesh_ply;
use memocc_io::{FrameFolder, FrameSource, SourceOptions};

use crate::frames::{frame_loop, frame_range, scene_grid_file, write_output_grid, FrameArgs, FrameLoop};
use crate::geometry::{Bricks, Tsdf};
use crate::summary::{write_summary, LabelPass, TsdfSeconds, TsdfSummary};

#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// A scene folder (ScanNet, 7-Scenes/3DMatch or Replica layout; detected).
    pub scene: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Voxel edge, metres (0.001..1).
    #[arg(long, default_value_t = 0.048)]
    pub voxel: f32,
    /// Truncation, metres (one voxel..2 m).
    #[arg(long, default_value_t = 0.05)]
    pub trunc: f32,
    /// Depth beyond this is invalid, metres.
    #[arg(long, default_value_t = 5.0)]
    pub depth_max: f32,
    /// Allocation reads every Nth depth pixel in x and y (4 as Open3D; 1 = every pixel).
    #[arg(long, default_value_t = 4)]
    pub alloc_stride: u32,
    /// gpu or cpu; default: the GPU, else the CPU with a notice.
    #[arg(long)]
    pub backend: Option<String>,
    #[command(flatten)]
    pub input: FrameArgs,
}

impl Args {
    pub fn config(&self) -> TsdfConfig {
        TsdfConfig { voxel: self.voxel, trunc: self.trunc, depth_max: self.depth_max, alloc_stride: self.alloc_stride, ..TsdfConfig::default() }
    }
}

/// A scene integrated: the volume, its mesh and bricks, and how it went.
pub struct Integrated {
    pub tsdf: Tsdf,
    pub source: FrameFolder,
    pub scene_from_world: Pose,
    pub frames: FrameLoop,
    pub bricks: Bricks,
    pub grid: GridSpec,
    pub mesh: Mesh,
    pub table_growths: u32,
    pub pool_growths: u32,
    pub integrating: Duration,
    pub meshing: Duration,
    pub reading_back: Duration,
    pub order: Vec<usize>,
}

/// Integrate the frames `args` selects, extract the mesh, read the bricks back.
pub fn integrate_scene(args: &Args) -> Result<Integrated> {
    // Refuse bad settings before touching a frame or a GPU.
    args.config().validate()?;
    let grid_file = scene_grid_file(&args.scene)?;
    let source = FrameFolder::open(&args.scene, &SourceOptions { layout: args.input.layout()?, ..Default::default() })?;
    let order = frame_range(args.input.frames.as_deref(), source.len())?;
    if order.is_empty() {
        bail!("{}: --frames selects no frame of {}", args.scene.display(), source.len());
    }
    // The scene frame the outputs live in: the scene's own grid file's (memocc synth),
    // else the layout's alignment (ScanNet axisAlignment, 7-Scenes gravity).
    let scene_from_world = grid_file.as_ref().map_or(source.scene_from_world(), |g| g.scene_from_world());
    let mut tsdf = Tsdf::open(args.backend.as_deref(), args.config())?;
    let (mut integrating, mut table_growths, mut pool_growths) = (Duration::ZERO, 0, 0);
    let shared: Arc<dyn FrameSource> = Arc::new(source.clone());
    let integrate = |_, frame: memocc_core::Frame, next: Option<&memocc_core::Frame>| {
        let t = Instant::now();
        let stats = tsdf.integrate_before(&frame, next, &scene_from_world);
        integrating += t.elapsed();
        let stats = stats?;
        table_growths += stats.table_growths;
        pool_growths += stats.pool_growths;
        Ok(())
    };
    let frames = frame_loop(shared, &order, &args.input, &args.scene, "integrating", FrameLoop::new(order.len()), &mut { integrate })?;
    if tsdf.bricks() == 0 {
        bail!(
            "{}: no brick was allocated ({} of {} frames fused): no valid depth within --depth-max {} m",
            args.scene.display(),
            frames.fused(),
            frames.read,
            args.depth_max
        );
    }
    let t = Instant::now();
    let mesh = tsdf.mesh()?;
    let meshing = t.elapsed();
    let t = Instant::now();
    let bricks = tsdf.read_bricks()?;
    let reading_back = t.elapsed();
    let grid = bricks.grid().expect("bricks were allocated");
    Ok(Integrated { tsdf, source, scene_from_world, frames, bricks, grid, mesh, table_growths, pool_growths, integrating, meshing, reading_back, order })
}

impl Integrated {
    /// mesh.ply and grid.json (the frame of both), returned as the paths written.
    pub fn write_mesh_and_grid(&self, out: &Path, command: &str, label_space: &str) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let mesh_path = out.join("mesh.ply");
        let comment = format!("TSDF voxel {} m, trunc {} m, scene frame of grid.json", self.tsdf.config().voxel, self.tsdf.config().trunc);
        write_mesh_ply(&mesh_path, &self.mesh, &comment)?;
        let generator = serde_json::json!({
            "command": command, "scene": self.source.dir, "voxel": self.tsdf.config().voxel, "trunc": self.tsdf.config().trunc,
            "frames_fused": self.frames.fused(), "grid": "bounding box of the allocated TSDF bricks",
        });
        let grid_path = write_output_grid(out, &self.grid, &self.scene_from_world, label_space, self.order.len(), generator)?;
        Ok(vec![mesh_path, grid_path])
    }

    pub fn summary(self, started: Instant, written: Duration, labels: Option<LabelPass>, outputs: Vec<PathBuf>) -> TsdfSummary {
        let config = self.tsdf.config().clone();
        let fused = self.frames.fused();
        let integration = self.integrating + self.frames.waited;
        TsdfSummary {
            scene: self.source.dir.clone(),
            source: self.source.describe(),
            backend: self.tsdf.describe(),
            voxel: config.voxel,
            trunc: config.trunc,
            depth_max: config.depth_max,
            bricks: self.tsdf.bricks(),
            bytes_per_voxel: self.tsdf.bytes_per_voxel(),
            table_growths: self.table_growths,
            pool_growths: self.pool_growths,
            grid: self.grid.into(),
            mesh_vertices: self.mesh.positions.len(),
            mesh_triangles: self.mesh.triangles.len(),
            seconds: TsdfSeconds {
                waiting_for_frames: self.frames.waited.as_secs_f64(),
                integrating: self.integrating.as_secs_f64(),
                meshing: self.meshing.as_secs_f64(),
                reading_back: self.reading_back.as_secs_f64(),
                writing_outputs: written.as_secs_f64(),
                total: started.elapsed().as_secs_f64(),
            },
            frames_per_second: fused as f64 / integration.as_secs_f64().max(1e-9),
            frames: self.frames.counts(),
            labels,
            outputs,
        }
    }
}

pub fn print_tsdf_summary(s: &TsdfSummary) {
    println!(
        "{}: fused {} of {} frames ({} skipped), {:.1} frames/s, {} bricks of {} m voxels, mesh {} vertices, {} triangles, {}",
        s.scene.display(),
        s.frames.fused,
        s.frames.read,
        s.frames.skipped,
        s.frames_per_second,
        s.bricks,
        s.voxel,
        s.mesh_vertices,
        s.mesh_triangles,
        s.backend
    );
}

pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let done = integrate_scene(&args)?;
    let t = Instant::now();
    let mut outputs = done.write_mesh_and_grid(&args.out, "memocc tsdf", "geometry")?;
    outputs.extend(done.bricks.write(&args.out)?);
    let summary = done.summary(started, t.elapsed(), None, outputs);
    write_summary(&args.out.join("summary.json"), &summary)?;
    print_tsdf_summary(&summary);
    Ok(())
}
