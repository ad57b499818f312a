//! The backend a command maps with: the GPU engine when wgpu finds an adapter, else the
//! CPU twins, with a notice saying so.

use std::time::{Duration, Instant};

use anyhow::Result;
use memocc_core::{CpuMapper, Frame, MapperConfig};

pub enum Backend {
    Gpu(memocc_gpu::Context),
    Cpu,
}

/// The map a run leaves: labels, confidence, and how it went.
pub struct MapResult {
    pub labels: Vec<u8>,
    pub confidence: Vec<f32>,
    pub fused: usize,
    /// Frames refused (lost tracking, wrong sizes), with the reason.
    pub skipped: Vec<(usize, String)>,
    pub elapsed: Duration,
}

impl Backend {
    /// `prefer_cpu` forces the CPU; otherwise the GPU, falling back with a notice.
    pub fn pick(prefer_cpu: bool) -> Backend {
        if prefer_cpu {
            return Backend::Cpu;
        }
        match memocc_gpu::Context::headless() {
            Ok(ctx) => Backend::Gpu(ctx),
            Err(e) => {
                eprintln!("notice: {e}; mapping on the CPU backend instead (same results, slower)");
                Backend::Cpu
            }
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Backend::Gpu(ctx) => format!("gpu: {}", ctx.describe()),
            Backend::Cpu => "cpu".into(),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Backend::Gpu(_) => "gpu",
            Backend::Cpu => "cpu",
        }
    }

    /// Fuse every frame in order and read the map back once at the end.
    pub fn map(&self, config: &MapperConfig, frames: &[Frame], mut tick: impl FnMut()) -> Result<MapResult> {
        let start = Instant::now();
        let mut skipped = Vec::new();
        let mut note = |i: usize, e: String| skipped.push((i, e));
        let (labels, confidence) = match self {
            Backend::Gpu(ctx) => {
                let mut mapper = memocc_gpu::Mapper::new(ctx, config.clone())?;
                for (i, f) in frames.iter().enumerate() {
                    if let Err(e) = mapper.integrate(f) {
                        note(i, e.to_string());
                    }
                    tick();
                }
                (mapper.read_labels()?, mapper.read_confidence()?)
            }
            Backend::Cpu => {
                let mut mapper = CpuMapper::new(config.clone())?;
                for (i, f) in frames.iter().enumerate() {
                    if let Err(e) = mapper.integrate(f) {
                        note(i, e.to_string());
                    }
                    tick();
                }
                (mapper.read_labels(), mapper.read_confidence())
            }
        };
        Ok(MapResult { labels, confidence, fused: frames.len() - skipped.len(), skipped, elapsed: start.elapsed() })
    }
}
