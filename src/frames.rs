//! What `run`, `tsdf` and `export-volume` share about reading a scene: the frame and
//! layout flags, the label flags, the frame loop (prefetch, progress bar, skip or stop
//! on a bad frame) and the grid.json every output folder gets.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use memocc_core::{Frame, GridSpec, Pose};
use memocc_io::grid_file::GridFile;
use memocc_io::{FrameSource, LabelSpace, Layout, Prefetch};

use crate::progress::bar;
use crate::summary::{FrameCounts, SkippedFrame};

/// The frame and layout flags of every command that reads a scene folder.
#[derive(clap::Args, Clone, Debug)]
pub struct FrameArgs {
    /// `START:END:STEP` over the frame list (END exclusive; any part may be empty).
    #[arg(long)]
    pub frames: Option<String>,
    /// Stop at the first bad frame with a non-zero exit instead of skipping it.
    #[arg(long)]
    pub strict: bool,
    /// Force a layout: scannet, 7scenes, 3dmatch, replica.
    #[arg(long)]
    pub layout: Option<String>,
    /// Frames decoded ahead of the mapper, on worker threads.
    #[arg(long, default_value_t = 8)]
    pub prefetch: usize,
}

impl FrameArgs {
    pub fn layout(&self) -> Result<Option<Layout>> {
        Ok(self.layout.as_deref().map(str::parse::<Layout>).transpose()?)
    }
}

/// The label flags (`run`, `export-volume`).
#[derive(clap::Args, Clone, Debug)]
pub struct LabelArgs {
    /// Label images folder (relative to the scene or absolute). Default: ScanNet's
    /// label-filt/ when present.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Map only geometry, even where labels exist.
    #[arg(long, conflicts_with_all = ["labels", "probs", "features"])]
    pub no_labels: bool,
    /// Per-frame class probabilities instead of labels: FRAME.npy files, float32
    /// (H, W, K) or (K, H, W) over the classes of --label-space (no void channel).
    #[arg(long, conflicts_with_all = ["labels", "features"])]
    pub probs: Option<PathBuf>,
    /// Per-frame feature maps: FRAME.npy files, float32 (H, W, D) or (D, H, W). The
    /// mapper fuses the D channels; --weights must hold a head mapping them to classes.
    #[arg(long, conflicts_with = "labels")]
    pub features: Option<PathBuf>,
    /// ScanNet's scannetv2-labels.combined.tsv, to map raw label ids.
    #[arg(long)]
    pub label_map: Option<PathBuf>,
    /// Class space of the labels: embodiedscan (80 classes) or nyu40.
    #[arg(long, default_value = "embodiedscan")]
    pub label_space: String,
}

/// `START:END:STEP` applied to `0..len`.
pub fn frame_range(spec: Option<&str>, len: usize) -> Result<Vec<usize>> {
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

pub fn label_space(name: &str) -> Result<LabelSpace> {
    match name {
        "embodiedscan" => Ok(LabelSpace::EmbodiedScan),
        "nyu40" => Ok(LabelSpace::Nyu40),
        _ => bail!("--label-space {name}: expected embodiedscan or nyu40"),
    }
}

/// The scene's own `gt/grid.json` (memocc synth writes one), if it has one.
pub fn scene_grid_file(scene: &Path) -> Result<Option<GridFile>> {
    let path = scene.join("gt/grid.json");
    Ok(if path.exists() { Some(GridFile::read(&path)?) } else { None })
}

/// What a frame loop did: which frames were fused, which skipped and why, and how long
/// the consumer waited for decoded frames. `done` positions of the order are behind it
/// (fused or skipped; more than `read` only never).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct FrameLoop {
    pub read: usize,
    pub done: usize,
    pub fused_indices: Vec<usize>,
    pub skipped: Vec<SkippedFrame>,
    pub waited: Duration,
}

impl FrameLoop {
    pub fn new(read: usize) -> FrameLoop {
        FrameLoop { read, ..Default::default() }
    }

    pub fn fused(&self) -> usize {
        self.fused_indices.len()
    }

    pub fn counts(self) -> FrameCounts {
        let mut reasons = BTreeMap::<String, usize>::new();
        for s in &self.skipped {
            // Group by the problem, without the file it happened in.
            let problem = s.reason.split_once(": ").map_or(s.reason.as_str(), |(_, p)| p);
            *reasons.entry(problem.trim().to_string()).or_default() += 1;
        }
        FrameCounts {
            read: self.read,
            fused: self.fused_indices.len(),
            skipped: self.skipped.len(),
            fused_indices: self.fused_indices,
            skipped_frames: self.skipped,
            skip_reasons: reasons,
        }
    }
}

/// Where a frame loop's frames go: `fuse` each decoded frame (with the next one when it
/// is decoded and readable, for a sink that uploads one ahead), then `after` each
/// position of the order, fused or skipped (a resumable run checkpoints there). A
/// closure `FnMut(usize, Frame, Option<&Frame>) -> Result<()>` is a sink with nothing
/// to do after.
pub trait FrameSink {
    fn fuse(&mut self, index: usize, frame: Frame, next: Option<&Frame>) -> Result<()>;
    fn after(&mut self, _progress: &FrameLoop) -> Result<()> {
        Ok(())
    }
    /// Whether `fuse` uses `next`: the loop then waits for the next frame's decode
    /// before fusing this one, which a sink that ignores it should not pay for.
    fn wants_next(&self) -> bool {
        true
    }
}

impl<F: FnMut(usize, Frame, Option<&Frame>) -> Result<()>> FrameSink for F {
    fn fuse(&mut self, index: usize, frame: Frame, next: Option<&Frame>) -> Result<()> {
        self(index, frame, next)
    }
}

/// A closure that takes no next frame, as a sink.
struct WithoutNext<F>(F);

impl<F: FnMut(usize, Frame) -> Result<()>> FrameSink for WithoutNext<F> {
    fn fuse(&mut self, index: usize, frame: Frame, _next: Option<&Frame>) -> Result<()> {
        (self.0)(index, frame)
    }
    fn wants_next(&self) -> bool {
        false
    }
}

/// Decode `order` ahead on worker threads and hand each frame to `fuse`, with a
/// progress bar on stderr. A frame that fails to decode or that `fuse` refuses is
/// skipped with its reason, or, with `--strict`, stops the loop with an error naming it.
pub fn for_each_frame(source: Arc<dyn FrameSource>, order: &[usize], input: &FrameArgs, scene: &Path, what: &str, fuse: impl FnMut(usize, Frame) -> Result<()>) -> Result<FrameLoop> {
    frame_loop(source, order, input, scene, what, FrameLoop::new(order.len()), &mut WithoutNext(fuse))
}

/// [`for_each_frame`] from `progress.done` on (a resumed run's progress so far).
pub fn frame_loop(source: Arc<dyn FrameSource>, order: &[usize], input: &FrameArgs, scene: &Path, what: &str, progress: FrameLoop, sink: &mut dyn FrameSink) -> Result<FrameLoop> {
    let mut out = progress;
    let mut frames = Prefetch::new(source.clone(), order[out.done.min(order.len())..].to_vec(), 2, input.prefetch).peekable();
    let bar = bar(order.len(), what);
    bar.inc(out.done as u64);
    let mut clock = Instant::now();
    while let Some((index, frame)) = frames.next() {
        let next = if sink.wants_next() { frames.peek().and_then(|(_, f)| f.as_ref().ok()) } else { None };
        out.waited += clock.elapsed();
        match frame.map_err(anyhow::Error::from).and_then(|frame| sink.fuse(index, frame, next)) {
            Ok(()) => out.fused_indices.push(index),
            Err(e) if matches!(e.downcast_ref::<memocc_gpu::Error>(), Some(memocc_gpu::Error::DeviceLost(_))) => {
                // Not the frame's fault: no later frame can be fused either.
                bar.abandon();
                bail!("frame {} of {}: {e:#}; the run stops here and writes no output (outputs are written when a scene is finished; a checkpoint of --checkpoint-every stays for --resume)", source.frame_name(index), scene.display());
            }
            Err(e) => {
                let skip = SkippedFrame { frame: source.frame_name(index), reason: format!("{e:#}") };
                if input.strict {
                    bar.abandon();
                    bail!("frame {} of {}: {} (--strict stops at the first bad frame)", skip.frame, scene.display(), skip.reason);
                }
                bar.println(format!("skipped frame {}: {}", skip.frame, skip.reason));
                out.skipped.push(skip);
            }
        }
        out.done += 1;
        sink.after(&out)?;
        bar.inc(1);
        clock = Instant::now();
    }
    bar.finish_and_clear();
    Ok(out)
}

/// `grid.json` of an output folder: the grid the outputs index and the world-to-scene
/// transform they were made in, so that maps and meshes can be brought back into the
/// world frame of the poses (`world = scene_from_world^-1 * scene`). `generator` says
/// which command wrote it, from what.
pub fn write_output_grid(out: &Path, grid: &GridSpec, scene_from_world: &Pose, label_space: &str, frames: usize, generator: serde_json::Value) -> Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("grid.json");
    let mut file = GridFile::new(grid, scene_from_world, label_space, frames);
    file.generator = Some(generator);
    file.write(&path)?;
    Ok(path)
}
