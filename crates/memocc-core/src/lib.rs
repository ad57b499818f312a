//! memocc-core: the pure half of memocc. No wgpu here: the grid and camera conventions,
//! frames, the weights file, and the CPU twin of every GPU pass (`cpu::NAME` mirrors
//! `shaders/NAME.wgsl`), plus a CPU [`CpuMapper`] with the same API as the GPU one.

// `!(a > b)` is deliberate throughout: it reads NaN as "no", as the shaders do.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bank;
mod atomic;
pub mod brick_slots;
pub mod bricks;
pub mod camera;
pub mod classes;
pub mod config;
pub mod cpu;
pub mod depth_metrics;
mod error;
pub mod frame;
pub mod grid;
mod mapper;
pub mod metrics;
pub mod params;
pub mod schedule;
pub mod train;
pub mod trajectory;
pub mod tsdf;
pub mod weights;

pub use camera::{Intrinsics, Pose};
pub use classes::{class_colour, ClassList};
pub use config::{FusionMode, Geometry, LiftMode, MapperConfig};
pub use depth_metrics::{depth_errors, DepthAccumulator, DepthErrors};
pub use error::{Error, Result};
pub use frame::{ColorImage, Frame, Semantics};
pub use grid::GridSpec;
pub use mapper::{check_bank, check_state, dense_state, pool_too_small, pooled_state, CpuMapper, Intermediates};
pub use schedule::{schedule, Stage, StageTimes, Timing};
pub use trajectory::{align_rigid, trajectory_errors, TrajectoryErrors};
pub use weights::{GateWeights, Head, KeyWeights, Weights, WeightsKind, WeightsMeta};
