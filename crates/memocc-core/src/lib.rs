//! memocc-core: the pure half of memocc. No wgpu here: the grid and camera conventions,
//! frames, the weights file, and the CPU twin of every GPU pass (`cpu::NAME` mirrors
//! `shaders/NAME.wgsl`), plus a CPU [`CpuMapper`] with the same API as the GPU one.
//!
//! # Files
//!
//! Everything that touches a file by its path sits behind the default feature `fs`:
//! `Weights::load`/`save`, `train::Checkpoint::load`/`save`, and `Bank::load`/`save`,
//! `open_or_new`, the lock and `bank::file::update*` (positioned reads, flock, atomic
//! replace). Without it the crate builds for `wasm32-unknown-unknown` (memocc-gpu
//! depends on it that way), where a browser hands over bytes instead: every file
//! format keeps its `from_bytes`/`to_bytes`, and the in-memory bank and the CPU twins
//! are all there. Gating only what fails to compile there (fs4's flock) would have been
//! enough for the build, but `std::fs` on that target compiles and fails every call at
//! run time; without the feature a caller that reaches for a path fails to build
//! instead of failing in the browser.

// `!(a > b)` is deliberate throughout: it reads NaN as "no", as the shaders do.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bank;
#[cfg(feature = "fs")]
pub mod atomic;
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
pub mod render;
pub mod schedule;
pub mod snapshot;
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
