//! The backend a command maps with: the GPU engine when wgpu finds an adapter, else the
//! CPU twins, with a notice saying so. Both sit behind [`AnyMapper`].

use anyhow::{bail, Result};
use memocc_core::{CpuMapper, Frame, MapperConfig};

pub enum Backend {
    Gpu(Box<memocc_gpu::Context>),
    Cpu,
}

impl Backend {
    /// `--backend`: "gpu" insists on an adapter, "cpu" uses the twins, None tries the
    /// GPU and falls back to the CPU with a notice.
    pub fn pick(choice: Option<&str>) -> Result<Backend> {
        match choice {
            Some("cpu") => Ok(Backend::Cpu),
            Some("gpu") => Ok(Backend::Gpu(Box::new(memocc_gpu::Context::headless()?))),
            Some(other) => bail!("--backend {other}: expected gpu or cpu"),
            None => match memocc_gpu::Context::headless() {
                Ok(ctx) => Ok(Backend::Gpu(Box::new(ctx))),
                Err(e) => {
                    eprintln!("notice: {e}; mapping on the CPU backend instead (same results, slower)");
                    Ok(Backend::Cpu)
                }
            },
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Backend::Gpu(ctx) => format!("gpu: {}", ctx.describe()),
            Backend::Cpu => "cpu (CPU twins)".into(),
        }
    }

    pub fn mapper(&self, config: &MapperConfig) -> Result<AnyMapper> {
        Ok(match self {
            Backend::Gpu(ctx) => AnyMapper::Gpu(Box::new(memocc_gpu::Mapper::new(ctx, config.clone())?)),
            Backend::Cpu => AnyMapper::Cpu(Box::new(CpuMapper::new(config.clone())?)),
        })
    }
}

pub enum AnyMapper {
    Gpu(Box<memocc_gpu::Mapper>),
    Cpu(Box<CpuMapper>),
}

impl AnyMapper {
    /// Err carries the reason a frame was refused (the map is untouched).
    pub fn integrate(&mut self, frame: &Frame) -> Result<()> {
        match self {
            AnyMapper::Gpu(m) => m.integrate(frame)?,
            AnyMapper::Cpu(m) => m.integrate(frame)?,
        }
        Ok(())
    }

    pub fn read_labels(&self) -> Result<Vec<u8>> {
        Ok(match self {
            AnyMapper::Gpu(m) => m.read_labels()?,
            AnyMapper::Cpu(m) => m.read_labels(),
        })
    }

    pub fn read_confidence(&self) -> Result<Vec<f32>> {
        Ok(match self {
            AnyMapper::Gpu(m) => m.read_confidence()?,
            AnyMapper::Cpu(m) => m.read_confidence(),
        })
    }

    /// Use a long-term memory bank for this scene (before its first frame).
    pub fn attach_bank(&mut self, session: memocc_core::bank::BankSession) -> Result<()> {
        match self {
            AnyMapper::Gpu(m) => m.attach_bank(session)?,
            AnyMapper::Cpu(m) => m.attach_bank(session)?,
        }
        Ok(())
    }

    /// What the scene's first frame retrieved.
    pub fn bank_recall(&self) -> Option<&memocc_core::bank::Recall> {
        match self {
            AnyMapper::Gpu(m) => m.bank_recall(),
            AnyMapper::Cpu(m) => m.bank_recall(),
        }
    }

    /// End of the scene: the entry it contributes to the bank.
    pub fn finish_scene(&mut self) -> Result<Option<memocc_core::bank::SceneMemory>> {
        Ok(match self {
            AnyMapper::Gpu(m) => m.finish_scene()?,
            AnyMapper::Cpu(m) => m.finish_scene(),
        })
    }
}

/// The map after a sequence: labels, confidence, and what was skipped.
pub struct MapResult {
    pub labels: Vec<u8>,
    pub confidence: Vec<f32>,
    pub fused: usize,
    pub skipped: Vec<(usize, String)>,
    pub elapsed: std::time::Duration,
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
