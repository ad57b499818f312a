//! The backend a command maps with: the GPU engine when wgpu finds an adapter, else the
//! CPU twins, with a notice saying so. Mappers of either come as `Box<dyn Mapper>`.

use anyhow::{bail, Result};
use memocc_core::{Frame, Geometry, MapperConfig};
pub use memocc_gpu::Mapper;

/// `memocc_gpu::Backend`, picked from the command line.
pub struct Backend(pub memocc_gpu::Backend);

impl Backend {
    /// `--backend`: "gpu" insists on an adapter, "cpu" uses the twins, None tries the
    /// GPU and falls back to the CPU with a notice.
    pub fn pick(choice: Option<&str>) -> Result<Backend> {
        use memocc_gpu::{Backend as B, Context};
        Ok(Backend(match choice {
            Some("cpu") => B::Cpu,
            Some("gpu") => B::Gpu(Box::new(Context::headless()?)),
            Some(other) => bail!("--backend {other}: expected gpu or cpu"),
            None => match Context::headless() {
                Ok(ctx) => B::Gpu(Box::new(ctx)),
                Err(e) => {
                    eprintln!("notice: {e}; mapping on the CPU backend instead (same results, slower)");
                    B::Cpu
                }
            },
        }))
    }

    pub fn describe(&self) -> String {
        self.0.describe()
    }

    /// The device of the GPU backend (None on the CPU twins).
    pub fn context(&self) -> Option<&memocc_gpu::Context> {
        match &self.0 {
            memocc_gpu::Backend::Gpu(ctx) => Some(ctx),
            memocc_gpu::Backend::Cpu => None,
        }
    }

    pub fn mapper(&self, config: &MapperConfig) -> Result<Box<dyn Mapper>> {
        Ok(self.0.mapper(config)?)
    }
}

/// `--geometry` and `--tsdf-voxel` (run, demo; compare takes a list).
#[derive(clap::Args, Clone, Debug)]
pub struct GeometryArgs {
    /// Where the depth lift takes surfaces from: `tsdf`, the zero level set of a TSDF
    /// fused from every frame so far, or `hits`, any depth point in a voxel (the old rule).
    #[arg(long, default_value = "tsdf")]
    pub geometry: String,
    /// The TSDF's voxel, metres (default: a quarter of the semantic voxel; truncation
    /// four TSDF voxels).
    #[arg(long)]
    pub tsdf_voxel: Option<f32>,
    /// Brick slots (8^3 voxels each) of the semantic layers; bricks no frame sees take
    /// none. Default: every brick of the grid when each per-voxel buffer then fits the
    /// device's largest storage binding (128 MiB on lavapipe; 2 GiB for --backend cpu),
    /// else as many as fit.
    #[arg(long)]
    pub pool_bricks: Option<u32>,
}

impl GeometryArgs {
    /// Set `config.geometry` for its grid (call once the grid and mode are final). The
    /// ray lift and project-vote take no surfaces, so they keep `hits` whatever is asked.
    pub fn apply(&self, config: &mut MapperConfig) -> Result<()> {
        config.geometry = geometry(&self.geometry, self.tsdf_voxel, config.grid.voxel)?;
        config.pool_bricks = self.pool_bricks;
        if config.lift == memocc_core::LiftMode::Ray || config.fusion == memocc_core::FusionMode::ProjectVote {
            config.geometry = Geometry::Hits;
        }
        Ok(())
    }
}

/// A `--geometry` name for semantic voxels of `voxel` metres.
pub fn geometry(name: &str, tsdf_voxel: Option<f32>, voxel: f32) -> Result<Geometry> {
    Ok(match (name, tsdf_voxel) {
        ("hits", _) => Geometry::Hits,
        ("tsdf", None) => Geometry::tsdf_for(voxel),
        ("tsdf", Some(v)) => Geometry::tsdf_of(v),
        (other, _) => bail!("--geometry {other}: expected tsdf or hits"),
    })
}

/// The map after a sequence: labels, confidence, and what was skipped.
pub struct MapResult {
    pub labels: Vec<u8>,
    pub confidence: Vec<f32>,
    pub fused: usize,
    pub skipped: Vec<(usize, String)>,
    pub elapsed: std::time::Duration,
}

/// Say on stderr when the brick pool was full: the map then lacks what those bricks saw.
pub fn warn_if_pool_full(pool: &memocc_core::brick_slots::SlotTable, what: &str) {
    if pool.refused > 0 {
        eprintln!(
            "warning: {what}: the semantic brick pool ({} slots) was full; {} brick observations were dropped (raise --pool-bricks)",
            pool.capacity(),
            pool.refused
        );
    }
}

/// Fuse already decoded frames in order (decode once, fuse many: the demo and compare).
pub fn map_frames(backend: &Backend, config: &MapperConfig, frames: &[Frame], mut tick: impl FnMut()) -> Result<MapResult> {
    let start = std::time::Instant::now();
    let mut mapper = backend.mapper(config)?;
    let mut skipped = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if let Err(e) = mapper.integrate(f) {
            skipped.push((i, e.to_string()));
        }
        tick();
    }
    let (labels, confidence) = (mapper.read_labels()?, mapper.read_confidence()?);
    warn_if_pool_full(&mapper.brick_pool()?, "map");
    Ok(MapResult { labels, confidence, fused: frames.len() - skipped.len(), skipped, elapsed: start.elapsed() })
}

/// Decode every frame of a folder on all cores, in order (decode once, fuse many).
pub fn decode_frames(folder: &memocc_io::FrameFolder) -> Result<Vec<Frame>> {
    use memocc_io::FrameSource;
    use rayon::prelude::*;
    let progress = crate::progress::bar(folder.len(), "decoding");
    let frames = (0..folder.len())
        .into_par_iter()
        .map(|i| {
            let frame = folder.load(i);
            progress.inc(1);
            frame
        })
        .collect::<Result<Vec<_>, _>>()?;
    progress.finish_and_clear();
    Ok(frames)
}
