//! summary.json of `memocc run`, and the lines `run` prints from it. The field names
//! and nesting are the file's format: `memocc eval` and scripts read them back.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use memocc_core::GridSpec;
use serde::Serialize;

use crate::bank::BankSummary;

#[derive(Serialize)]
pub struct RunSummary {
    pub scene: PathBuf,
    pub source: String,
    pub frames: FrameCounts,
    pub backend: String,
    pub fusion: String,
    /// `tsdf` or `hits` (`--geometry`).
    pub geometry: String,
    pub labels: String,
    pub grid: GridBounds,
    /// The semantic layers' brick pool after the run.
    pub brick_pool: BrickPool,
    pub seconds: Seconds,
    /// Frames fused per second of this process's mapping (a resumed run: the frames
    /// after the checkpoint).
    pub frames_per_second: f64,
    /// Frames of the order behind the checkpoint this run resumed from (None: not
    /// resumed). `seconds.fusing` and `waiting_for_frames` cover every process of the
    /// run, the other seconds this one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed_after: Option<usize>,
    /// None: the scene has no ground truth on the grid mapped.
    pub metrics: Option<Metrics>,
    /// None: run without --bank.
    pub bank: Option<BankSummary>,
    pub outputs: Vec<PathBuf>,
}

#[derive(Serialize)]
pub struct BrickPool {
    /// Slots of 8^3 voxels (`--pool-bricks`).
    pub slots: u32,
    /// Slots taken by bricks some frame saw.
    pub used: u32,
    /// Bricks the grid has.
    pub grid_bricks: usize,
    /// Brick observations dropped because the pool was full (summed over frames).
    pub refused: u32,
}

impl From<&memocc_core::brick_slots::SlotTable> for BrickPool {
    fn from(t: &memocc_core::brick_slots::SlotTable) -> Self {
        BrickPool { slots: t.capacity(), used: t.count, grid_bricks: t.slot_of.len(), refused: t.refused }
    }
}

#[derive(Serialize)]
pub struct FrameCounts {
    pub read: usize,
    pub fused: usize,
    pub skipped: usize,
    /// Frame-list indices of the fused frames, in order: the rows of steps.npy.
    pub fused_indices: Vec<usize>,
    pub skipped_frames: Vec<SkippedFrame>,
    /// Skipped frames per problem, the file it happened in left out.
    pub skip_reasons: BTreeMap<String, usize>,
}

#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct SkippedFrame {
    pub frame: String,
    pub reason: String,
}

#[derive(Serialize)]
pub struct GridBounds {
    pub min: [f32; 3],
    pub voxel: f32,
    pub dims: [u32; 3],
}

impl From<GridSpec> for GridBounds {
    fn from(g: GridSpec) -> GridBounds {
        GridBounds { min: g.min, voxel: g.voxel, dims: g.dims }
    }
}

#[derive(Serialize)]
pub struct Seconds {
    pub waiting_for_frames: f64,
    pub fusing: f64,
    pub finishing_and_readback: f64,
    pub writing_outputs: f64,
    pub total: f64,
}

#[derive(Serialize)]
pub struct Metrics {
    pub miou: f64,
    /// Entry 0 of `per_class_iou`: None when neither side has an empty voxel.
    pub geometric_iou: Option<f64>,
    pub per_class_iou: Vec<Option<f64>>,
}

/// summary.json of `memocc tsdf` and `memocc export-volume`.
#[derive(Serialize)]
pub struct TsdfSummary {
    pub scene: PathBuf,
    pub source: String,
    pub frames: FrameCounts,
    pub backend: String,
    /// Metres.
    pub voxel: f32,
    pub trunc: f32,
    pub depth_max: f32,
    pub bricks: u32,
    /// GPU bytes (index and layers, at their current capacity) per allocated voxel.
    pub bytes_per_voxel: f64,
    pub table_growths: u32,
    pub pool_growths: u32,
    /// The bounding box of the allocated bricks at the TSDF voxel size (grid.json's).
    pub grid: GridBounds,
    pub mesh_vertices: usize,
    pub mesh_triangles: usize,
    pub seconds: TsdfSeconds,
    /// Frames fused per second of integration (waiting for frames included).
    pub frames_per_second: f64,
    /// `export-volume` only: the project-vote labelling pass.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub labels: Option<LabelPass>,
    pub outputs: Vec<PathBuf>,
}

#[derive(Serialize)]
pub struct TsdfSeconds {
    pub waiting_for_frames: f64,
    pub integrating: f64,
    pub meshing: f64,
    pub reading_back: f64,
    pub writing_outputs: f64,
    pub total: f64,
}

#[derive(Serialize)]
pub struct LabelPass {
    /// What labelled the voxels, or why labels.npy is absent.
    pub labels: String,
    pub fusion: String,
    pub backend: String,
    /// None: the pass did not run.
    pub frames: Option<FrameCounts>,
    pub seconds: f64,
}

/// Write `summary` to `path` as pretty JSON.
pub fn write_summary(path: &Path, summary: &impl Serialize) -> Result<()> {
    // Through a Value, as the file has always been written: its maps keep their keys in
    // alphabetical order and f32 fields print as the f64 they widen to (0.05 as
    // 0.05000000074505806), so the file stays byte-for-byte what readers already parse.
    let value = serde_json::to_value(summary)?;
    memocc_io::write_bytes(path, serde_json::to_string_pretty(&value)?.as_bytes())?;
    Ok(())
}

pub fn print_summary(s: &RunSummary) {
    let f = &s.frames;
    println!(
        "{}: fused {} of {} frames ({} skipped), {:.1} frames/s, {}",
        s.scene.display(),
        f.fused,
        f.read,
        f.skipped,
        finite(s.frames_per_second).unwrap_or(0.0),
        s.backend
    );
    if let Some(miou) = s.metrics.as_ref().and_then(|m| finite(m.miou)) {
        println!("  mIoU {miou:.3} against gt/");
    }
    if let Some(b) = &s.bank {
        let nearest = match b.nearest.as_ref().and_then(|n| Some((n, finite(n.similarity as f64)?))) {
            Some((n, sim)) => format!("nearest {} at similarity {sim:.3}", n.scene),
            None => "no entry to compare".into(),
        };
        let warm = b.warm_started_from.as_ref().map_or("no warm start".to_string(), |s| format!("warm-started from {s}"));
        let written = match &b.written {
            Some(w) => format!("written back as entry {} of {}", w.entry, w.entries),
            None => "not written back".into(),
        };
        println!("  bank {}: {nearest}, {warm}, {written}", b.file.display());
    }
}

/// JSON has no NaN or infinity: summary.json holds null there, and the printed lines
/// leave out what the file leaves out.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}
