//! What a mapper is asked to do: grid, classes, lift, fusion mode, weights, thresholds.

use std::fmt;
use std::str::FromStr;

use crate::{Error, GridSpec, Pose, Result, Weights};

/// How a frame becomes a per-voxel observation (docs/ARCHITECTURE.md section 4, pass 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LiftMode {
    /// Project each voxel into the depth image: surface, observed free, or unseen.
    Depth,
    /// RGB only (ImVoxelNet-style): every voxel in the frustum sees the pixel it projects to.
    Ray,
}

/// Where the depth lift takes surfaces from (docs/ARCHITECTURE.md section 4, pass 2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Geometry {
    /// A voxel that this frame's depth points fall in is a surface observation.
    Hits,
    /// A TSDF fused from all frames so far, on sparse bricks of `voxel` metres with
    /// truncation `trunc`: a voxel is a surface where the TSDF's zero level set passes
    /// through it and the frame sees it (`cpu::tsdf_surface`).
    Tsdf { voxel: f32, trunc: f32 },
}

impl Geometry {
    /// TSDF voxels per semantic voxel edge by default.
    pub const TSDF_PER_VOXEL: u32 = 4;
    /// Default TSDF truncation in TSDF voxels (nvblox's default).
    pub const TRUNC_VOXELS: f32 = 4.0;

    /// The TSDF for semantic voxels of `voxel` metres: a quarter of the voxel.
    pub fn tsdf_for(voxel: f32) -> Geometry {
        Self::tsdf_of(voxel / Self::TSDF_PER_VOXEL as f32)
    }

    /// A TSDF of `voxel` metres with the default truncation, four TSDF voxels.
    pub fn tsdf_of(voxel: f32) -> Geometry {
        Geometry::Tsdf { voxel, trunc: Self::TRUNC_VOXELS * voxel }
    }

    /// The pass-parameter code (`PassParams::geometry`, GEOMETRY_* in the shaders).
    pub fn code(self) -> u32 {
        match self {
            Geometry::Hits => crate::cpu::GEOMETRY_HITS,
            Geometry::Tsdf { .. } => crate::cpu::GEOMETRY_TSDF,
        }
    }

    /// Zero crossings that make a semantic voxel of `voxel` metres a surface
    /// (`cpu::tsdf_surface`): half of the (voxel / TSDF voxel)^2 a plane through it makes,
    /// at least 1.
    pub fn min_crossings(self, voxel: f32) -> u32 {
        match self {
            Geometry::Hits => 0,
            Geometry::Tsdf { voxel: tsdf, .. } => ((voxel / tsdf).powi(2) / 2.0).round().max(1.0) as u32,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Geometry::Hits => "hits",
            Geometry::Tsdf { .. } => "tsdf",
        }
    }
}

/// The fusion modes (docs/ARCHITECTURE.md section 4). `Smec*` use the learned gates; the rest are
/// the classic baselines users compare against on the same frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FusionMode {
    Smec,
    SmecNoMemory,
    SmecNoConfidence,
    SmecWriteOnly,
    SmecFixedBeta,
    Mean,
    Window(u32),
    Last,
    Vote,
    Bayes,
    LogOdds,
    /// The seed pipeline's labelling: voxel centres projected into each frame's labels,
    /// counted where the depth agrees within `mu`; vote's histogram and argmax.
    ProjectVote,
}

impl FusionMode {
    pub const ALL_NAMES: &'static str =
        "smec, smec-no-memory, smec-no-confidence, smec-write-only, smec-fixed-beta, mean, window:N, last, vote, bayes, logodds, project-vote";

    /// Whether the write/read gate networks run in this mode.
    pub fn uses_gates(self) -> bool {
        matches!(self, Self::Smec | Self::SmecNoConfidence | Self::SmecWriteOnly | Self::SmecFixedBeta)
    }

    /// Whether a voxel's memory stays on the channels it was seen with, so fuse keeps
    /// and walks their support (`cpu::fuse::MemoryState::support`): not `bayes` (every
    /// frame moves every channel), `window:N` and `smec-no-memory` (no running memory),
    /// nor `project-vote` (its observation pass keeps no support).
    pub fn sparse_support(self) -> bool {
        !matches!(self, Self::Bayes | Self::Window(_) | Self::SmecNoMemory | Self::ProjectVote)
    }

    /// The code fuse and decode switch on (`MODE_*` in shaders/prelude.wgsl).
    /// `project-vote` differs from `vote` in its observation pass only, so it runs
    /// vote's fuse and decode.
    pub fn code(self) -> u32 {
        match self {
            Self::Smec => 0,
            Self::SmecNoMemory => 1,
            Self::SmecNoConfidence => 2,
            Self::SmecWriteOnly => 3,
            Self::SmecFixedBeta => 4,
            Self::Mean => 5,
            Self::Window(_) => 6,
            Self::Last => 7,
            Self::Vote | Self::ProjectVote => 8,
            Self::Bayes => 9,
            Self::LogOdds => 10,
        }
    }

    pub fn window_len(self) -> u32 {
        if let Self::Window(n) = self { n } else { 0 }
    }
}

impl FromStr for FusionMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "smec" => Self::Smec,
            "smec-no-memory" => Self::SmecNoMemory,
            "smec-no-confidence" => Self::SmecNoConfidence,
            "smec-write-only" => Self::SmecWriteOnly,
            "smec-fixed-beta" => Self::SmecFixedBeta,
            "mean" => Self::Mean,
            "last" => Self::Last,
            "vote" => Self::Vote,
            "bayes" => Self::Bayes,
            "logodds" => Self::LogOdds,
            "project-vote" => Self::ProjectVote,
            _ => match s.strip_prefix("window:").map(str::parse::<u32>) {
                Some(Ok(n)) if (1..=64).contains(&n) => Self::Window(n),
                _ => {
                    return Err(Error::Config(format!(
                        "unknown fusion mode '{s}' (expected one of {}; window:N takes N in 1..=64)",
                        Self::ALL_NAMES
                    )))
                }
            },
        })
    }
}

impl fmt::Display for FusionMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Self::Smec => "smec",
            Self::SmecNoMemory => "smec-no-memory",
            Self::SmecNoConfidence => "smec-no-confidence",
            Self::SmecWriteOnly => "smec-write-only",
            Self::SmecFixedBeta => "smec-fixed-beta",
            Self::Mean => "mean",
            Self::Window(n) => return write!(f, "window:{n}"),
            Self::Last => "last",
            Self::Vote => "vote",
            Self::Bayes => "bayes",
            Self::LogOdds => "logodds",
            Self::ProjectVote => "project-vote",
        };
        f.write_str(s)
    }
}

/// The largest per-voxel buffer the default pool allows: WebGPU's default
/// `maxStorageBufferBindingSize`, which lavapipe also has (a GPU mapper uses its
/// device's own limit).
pub const BINDING_BUDGET: usize = 128 << 20;

/// The CPU twins' default per buffer: no binding limit, but host memory.
pub const CPU_BUFFER_BUDGET: usize = 2 << 30;

#[derive(Clone, Debug)]
pub struct MapperConfig {
    pub grid: GridSpec,
    /// K: semantic classes (EmbodiedScan: 80). Evidence channels C = K + 2:
    /// 0 = free, 1..=K = classes, K+1 = occupied with unknown class.
    pub classes: u32,
    pub lift: LiftMode,
    pub fusion: FusionMode,
    pub weights: Weights,
    /// World to the z-up scene frame the grid lives in (ScanNet `axisAlignment`).
    pub scene_from_world: Pose,
    /// Depth beyond this is invalid (metres).
    pub depth_max: f32,
    /// Voxels nearer to the camera than this are not seen (metres).
    pub depth_min: f32,
    /// Truncation `mu`: a voxel is observed free when it lies more than `mu` in front
    /// of the measured surface. Default: half a voxel diagonal.
    pub truncation: f32,
    /// Read-gate value of `smec-fixed-beta`.
    pub fixed_beta: f32,
    /// Fuse D external feature channels instead of class evidence (frames then carry
    /// `Semantics::Features` of width D, and the weights need a head: C = D).
    pub features: Option<u32>,
    /// Surfaces from this frame's depth points, or from the fused TSDF.
    pub geometry: Geometry,
    /// Run lift, gates, fuse and decode over every brick of the grid each frame, and
    /// over every channel (the dense schedule), instead of the bricks the frame can see
    /// (`cpu::active_bricks`) and the channels a voxel holds (`MemoryState::support`).
    /// The map comes out the same (a test holds the two equal); for checks only.
    pub dense_passes: bool,
    /// Brick slots of the semantic layers (`brick_slots`); None: as many as the mapper's
    /// buffers hold, up to every brick of the grid ([`Self::with_pool_for`]).
    pub pool_bricks: Option<u32>,
}

impl MapperConfig {
    /// beta of `smec-fixed-beta` (MemOcc's ablation).
    pub const DEFAULT_FIXED_BETA: f32 = 0.3;

    /// Defaults (docs/ARCHITECTURE.md): depth lift, smec, depth in [0.1, 5] m, mu = half a voxel
    /// diagonal, tau and c_max from the weights' metadata.
    pub fn new(grid: GridSpec, classes: u32, weights: Weights) -> Self {
        MapperConfig {
            grid,
            classes,
            lift: LiftMode::Depth,
            fusion: FusionMode::Smec,
            weights,
            scene_from_world: Pose::IDENTITY,
            depth_max: 5.0,
            depth_min: 0.1,
            truncation: grid.half_diagonal(),
            fixed_beta: Self::DEFAULT_FIXED_BETA,
            features: None,
            geometry: Geometry::Hits,
            dense_passes: false,
            pool_bricks: None,
        }
    }

    /// Bytes per voxel of the largest per-voxel buffer the mappers bind: memory (C),
    /// observation (C + 2), splat counters (C + 1), the window ring (W (C + 1)), the
    /// gates' hidden units (2 P), supports (2 ceil(C / 32)), 4 bytes each.
    pub fn largest_bytes_per_voxel(&self) -> usize {
        let c = self.channels() as usize;
        let ring = self.fusion.window_len() as usize * (c + 1);
        let hidden = if self.fusion.uses_gates() { 2 * self.weights.padded_hidden() } else { 0 };
        4 * [c + 2, ring, hidden, 2 * crate::cpu::fuse::support_words(c)].into_iter().max().unwrap_or(0)
    }

    /// Every brick of the grid when each per-voxel buffer then fits `budget` bytes, else
    /// as many bricks as fit.
    pub fn pool_bricks_within(&self, budget: usize) -> u32 {
        let fit = budget / (self.largest_bytes_per_voxel() * crate::bricks::BRICK_VOXELS);
        fit.min(crate::cpu::active_bricks::brick_count(&self.grid)) as u32
    }

    /// The brick slots of the semantic layers: `pool_bricks`, else what fits WebGPU's
    /// default binding limit ([`BINDING_BUDGET`]); the mappers set it from their own
    /// limit first ([`Self::with_pool_for`]).
    pub fn pool_bricks(&self) -> u32 {
        self.pool_bricks.unwrap_or_else(|| self.pool_bricks_within(BINDING_BUDGET))
    }

    /// This configuration with `pool_bricks` set, when it is not, to what fits `budget`
    /// bytes a buffer (the GPU mapper: the device's largest storage binding; the CPU
    /// mapper: [`CPU_BUFFER_BUDGET`]).
    pub fn with_pool_for(mut self, budget: usize) -> Self {
        self.pool_bricks = Some(self.pool_bricks.unwrap_or_else(|| self.pool_bricks_within(budget)));
        self
    }

    /// N, the length of every semantic buffer's plane: the pool's voxels.
    pub fn pool_voxels(&self) -> usize {
        self.pool_bricks() as usize * crate::bricks::BRICK_VOXELS
    }

    /// Whether every brick is active in every frame: with `dense_passes`, and in the modes
    /// that change voxels a frame does not see (`cpu::fuse::skips_unseen`).
    pub fn every_brick(&self) -> bool {
        self.dense_passes || !crate::cpu::fuse::skips_unseen(self.fusion.code())
    }

    /// Whether fuse keeps and walks each voxel's channel support: the mode's
    /// `FusionMode::sparse_support`, unless `dense_passes`.
    pub fn sparse_support(&self) -> bool {
        self.fusion.sparse_support() && !self.dense_passes
    }

    /// The geometry layer's configuration for `Geometry::Tsdf { voxel, trunc }`: this
    /// mapper's depth range, its TSDF lattice on the grid's corner (a semantic voxel
    /// then holds whole TSDF voxels: the crossings of a surface near one of its faces
    /// are counted in the voxel that holds the surface, not split by the face), the
    /// layer's other defaults.
    pub fn tsdf_config(&self, voxel: f32, trunc: f32) -> crate::tsdf::TsdfConfig {
        crate::tsdf::TsdfConfig {
            voxel,
            trunc,
            depth_min: self.depth_min,
            depth_max: self.depth_max,
            lattice_origin: self.grid.min,
            ..Default::default()
        }
    }

    /// Channels C: K + 2 of class evidence, or the feature width D.
    pub fn channels(&self) -> u32 {
        self.features.unwrap_or(self.classes + 2)
    }

    /// Refuse a frame whose semantics do not fit this mapper (K probabilities per
    /// pixel, D features, or class evidence vs feature channels).
    pub fn check_frame(&self, frame: &crate::Frame) -> Result<()> {
        frame.validate(self.lift)?;
        let per_pixel = frame.semantics.values_per_pixel(frame.pixel_count());
        let bad = |what: String| Err(Error::InvalidFrame(what));
        match (&frame.semantics, self.features) {
            (crate::Semantics::Features { dim, .. }, Some(d)) if *dim != d => bad(format!("features are {dim} wide, the mapper fuses {d}")),
            (crate::Semantics::Features { .. }, Some(_)) => Ok(()),
            (_, Some(d)) => bad(format!("this mapper fuses {d} feature channels: frames must carry features")),
            (crate::Semantics::Features { .. }, None) => bad("features need a mapper configured for them (MapperConfig::features)".into()),
            (crate::Semantics::Probs(_), None) if per_pixel != self.classes as usize => {
                bad(format!("{per_pixel} probabilities per pixel, the mapper has K = {} classes", self.classes))
            }
            _ => Ok(()),
        }
    }

    pub fn validate(&self) -> Result<()> {
        self.grid.validate()?;
        let edge = crate::cpu::active_bricks::MAX_GRID_EDGE;
        if self.grid.dims.iter().any(|&d| d > edge) {
            return Err(Error::Config(format!("grid {:?}: at most {edge} voxels per axis (the brick lists address 1024 bricks of 8)", self.grid.dims)));
        }
        if self.classes == 0 || self.classes > 253 {
            return Err(Error::Config(format!(
                "{} classes: expected 1..=253 (labels are u8: K + 1 marks an unknown class, 255 unobserved)",
                self.classes
            )));
        }
        if let Some(d) = self.features {
            if d == 0 || self.weights.head.is_none() {
                return Err(Error::Config(format!("fusing {d} feature channels needs a head in the weights to map them to classes")));
            }
            if matches!(self.fusion, FusionMode::Vote | FusionMode::Bayes | FusionMode::LogOdds | FusionMode::ProjectVote) {
                return Err(Error::Config(format!("{} counts class evidence; it cannot fuse feature channels", self.fusion)));
            }
        }
        if self.fusion == FusionMode::ProjectVote && self.lift == LiftMode::Ray {
            return Err(Error::Config("project-vote projects voxels into the depth image; it cannot run with the ray lift".into()));
        }
        if !(0.0..=1.0).contains(&self.fixed_beta) {
            return Err(Error::Config(format!("fixed beta {} must be in [0, 1]", self.fixed_beta)));
        }
        if !(self.depth_min >= 0.0 && self.depth_max > self.depth_min) {
            return Err(Error::Config(format!("depth range [{}, {}] is empty", self.depth_min, self.depth_max)));
        }
        if !(self.truncation.is_finite() && self.truncation >= 0.0) {
            return Err(Error::Config(format!("truncation {} must be finite and >= 0", self.truncation)));
        }
        if let Geometry::Tsdf { voxel, trunc } = self.geometry {
            if self.lift == LiftMode::Ray || self.fusion == FusionMode::ProjectVote {
                return Err(Error::Config("the TSDF geometry is for the depth lift; the ray lift and project-vote take none".into()));
            }
            // The surface word counts crossings per axis in CROSSING_BITS each.
            let finest = self.grid.voxel / crate::cpu::tsdf_surface::MAX_TSDF_PER_VOXEL;
            if !(voxel >= finest && voxel <= self.grid.voxel) {
                return Err(Error::Config(format!(
                    "TSDF voxel {voxel} m must be in [{finest}, {}] (a ninth of the semantic voxel up to all of it)",
                    self.grid.voxel
                )));
            }
            self.tsdf_config(voxel, trunc).validate()?;
        }
        let c = self.channels() as usize;
        let (bricks, grid_bricks) = (self.pool_bricks() as usize, crate::cpu::active_bricks::brick_count(&self.grid));
        if bricks == 0 || bricks > grid_bricks {
            return Err(Error::Config(format!("a pool of {bricks} brick slots: expected 1..={grid_bricks} (the bricks of the grid)")));
        }
        if self.largest_bytes_per_voxel() * self.pool_voxels() > u32::MAX as usize {
            return Err(Error::Config(format!("{bricks} brick slots x {c} channels: a buffer would pass 4 GiB; use fewer --pool-bricks")));
        }
        if self.every_brick() && bricks < grid_bricks {
            return Err(Error::Config(format!(
                "fusion mode {}{} works on every brick each frame, so it needs a slot for each of the grid's {grid_bricks} bricks; the pool holds {bricks}",
                self.fusion,
                if self.dense_passes { " with dense passes" } else { "" }
            )));
        }
        self.weights.check_fits(c, self.classes as usize)
    }
}
