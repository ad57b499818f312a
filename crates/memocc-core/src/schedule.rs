//! The one order of a frame's passes. Both mappers walk [`schedule`] and run each
//! [`Stage`]: the GPU mapper records the stage's shader pass(es), the CPU mapper calls
//! the stage's twin (`cpu::NAME`), so the two cannot disagree about what runs when.

use std::time::Duration;

use crate::{FusionMode, Geometry, LiftMode, MapperConfig};

/// One step of a frame. Every stage but `Tsdf` and `Bank` is one pass
/// (`shaders/NAME.wgsl`, entry point as named) with one twin; `Tsdf` is the geometry
/// layer's frame (allocation and integration, `tsdf::TsdfVolume` / `GpuTsdf`), `Bank`
/// the long-term memory hook (key pool, and at a scene's first frame retrieval and the
/// warm start), see `bank::session`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// The geometry layer fuses the frame (`Geometry::Tsdf` only).
    Tsdf,
    /// `active_bricks.wgsl` / `cpu::active_bricks`: reset what the previous frame left,
    /// then the bricks this frame can see, which lift, gates, fuse and decode run over,
    /// and their slots in the brick pool (`brick_slots`).
    Bricks,
    /// `tsdf_surface.wgsl` / `cpu::tsdf_surface::tsdf_surface`: the semantic voxels the
    /// TSDF's zero level set passes through (after Bricks: it writes by voxel id).
    Surface,
    /// `splat.wgsl` / `cpu::splat::splat`: depth points into per-voxel counters.
    Splat,
    /// `lift.wgsl` / `cpu::lift::lift`: the observation x and visibility v.
    Lift,
    /// `project_vote.wgsl` / `cpu::project_vote::project_vote`: mode project-vote's
    /// observation, in place of splat and lift.
    ProjectVote,
    /// `pool.wgsl` (+ `upsample.wgsl` on a hit) / `cpu::pool`, `cpu::upsample`.
    Bank,
    /// `gates.wgsl::hidden` / `cpu::gates::hidden`: the gates' 1x1x1 layer.
    GatesHidden,
    /// `gates.wgsl::conv` / `cpu::gates::conv`: the gates' 3x3x3 layer, alpha and beta.
    GatesConv,
    /// `fuse.wgsl` / `cpu::fuse::fuse`: memory, confidence and readout.
    Fuse,
    /// `decode.wgsl` / `cpu::decode::decode`: labels.
    Decode,
}

impl Stage {
    pub const ALL: [Stage; 11] =
        [Stage::Tsdf, Stage::Bricks, Stage::Surface, Stage::Splat, Stage::Lift, Stage::ProjectVote, Stage::Bank, Stage::GatesHidden, Stage::GatesConv, Stage::Fuse, Stage::Decode];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Tsdf => "tsdf",
            Stage::Surface => "tsdf_surface",
            Stage::Bricks => "active_bricks",
            Stage::Splat => "splat",
            Stage::Lift => "lift",
            Stage::ProjectVote => "project_vote",
            Stage::Bank => "bank",
            Stage::GatesHidden => "gates.hidden",
            Stage::GatesConv => "gates.conv",
            Stage::Fuse => "fuse",
            Stage::Decode => "decode",
        }
    }
}

/// The stages of one frame, in order: the TSDF geometry fuses the frame into the
/// geometry layer and marks its surfaces first; ray lift has no splat, project-vote replaces
/// splat and lift with its own pass, modes without gates skip them, and the bank hook
/// sits between lift and the gates (it may warm-start the memory the gates read).
pub fn schedule(config: &MapperConfig, with_bank: bool) -> Vec<Stage> {
    let project = config.fusion == FusionMode::ProjectVote;
    Stage::ALL
        .into_iter()
        .filter(|&stage| match stage {
            Stage::Tsdf | Stage::Surface => matches!(config.geometry, Geometry::Tsdf { .. }),
            Stage::Splat => config.lift != LiftMode::Ray && !project,
            Stage::Lift => !project,
            Stage::ProjectVote => project,
            Stage::Bank => with_bank,
            Stage::GatesHidden | Stage::GatesConv => config.fusion.uses_gates(),
            _ => true,
        })
        .collect()
}

/// How stage times were taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Timing {
    /// Wall time on the host around each twin.
    #[default]
    HostClock,
    /// GPU timestamp queries around each pass, in one submission.
    GpuTimestamps,
    /// Each stage submitted alone and waited for (adapters without timestamp queries).
    SubmitAndWait,
}

/// Time of each stage of one frame (or a sum over frames).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Host-side preparation: validation, depth sanitising, (GPU: the upload).
    pub upload: Duration,
    pub stages: Vec<(Stage, Duration)>,
    pub timing: Timing,
}

impl StageTimes {
    /// The time of `stage` (zero when it did not run).
    pub fn get(&self, stage: Stage) -> Duration {
        self.stages.iter().filter(|(s, _)| *s == stage).map(|(_, d)| *d).sum()
    }

    pub fn record(&mut self, stage: Stage, elapsed: Duration) {
        match self.stages.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, d)) => *d += elapsed,
            None => self.stages.push((stage, elapsed)),
        }
    }

    /// Add another frame's times.
    pub fn add(&mut self, other: &StageTimes) {
        self.upload += other.upload;
        for &(stage, d) in &other.stages {
            self.record(stage, d);
        }
        self.timing = other.timing;
    }

    pub fn total(&self) -> Duration {
        self.upload + self.stages.iter().map(|(_, d)| *d).sum::<Duration>()
    }
}
