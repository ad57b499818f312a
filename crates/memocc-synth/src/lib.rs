//! memocc-synth: procedural indoor rooms rendered to ScanNet-style frame folders with
//! EmbodiedScan-style ground truth, so that tests and first-time users have scenes whose
//! truth is known exactly.
//!
//! One seed decides everything: the room ([`Room::generate`]: size, door and windows,
//! furniture from a palette of EmbodiedScan classes), the camera's walk
//! ([`trajectory()`]), and every noise draw. Random draws are keyed by (seed, stream,
//! frame, pixel or item) rather than drawn from one shared generator, so rayon's
//! scheduling never changes a byte: the same [`SynthOptions`] give identical folders.
//!
//! Per frame: noiseless CPU ray casting ([`render()`]), then a Kinect-like depth model,
//! shaded colour, and a segmentation-noise model for `label-pred/` ([`noise`]).
//! Ground truth ([`truth`]): occupancy from dense surface samples (as EmbodiedScan
//! derives it from points) and one visibility mask per frame.
//!
//! Folder ([`generate`]): `color/N.jpg depth/N.png pose/N.txt label-filt/N.png
//! label-pred/N.png intrinsic/{intrinsic,extrinsic}_{depth,color}.txt
//! gt/{occupancy.npy,visible_occupancy.npy,grid.json}`, N = 0, 1, 2, ...
//!
//! Moving objects ([`moves`], `SynthOptions::moves` > 0): at frame `move_frame` (default
//! half the walk) that many furniture groups, ones the walk sees before and after, are
//! carried to free spots on the floor. Each frame (images, label-pred noise, visibility
//! mask) shows the room as it is at that frame; `gt/occupancy.npy` is the final state,
//! `gt/occupancy_before.npy` the state before the move, and `gt/moves.json` says what
//! moved where and which voxels changed. With no moves the folder is exactly the static
//! one (no extra files, no extra grid.json keys).

// `!(a >= b)` is deliberate, as in memocc-core: it reads NaN as "no".
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod error;
pub mod furniture;
pub mod geometry;
pub mod layout;
pub mod moves;
pub mod noise;
pub mod path;
pub mod render;
pub mod rng;
pub mod room;
mod scene;
pub mod trajectory;
pub mod truth;

pub use error::{Error, Result};
pub use render::{render, scannet_intrinsics, Rendered};
pub use room::{Object, Opening, OpeningKind, Role, Room};
pub use scene::{generate, SceneInfo, SynthOptions, GENERATOR_NAME};
pub use trajectory::{look_at, trajectory};
