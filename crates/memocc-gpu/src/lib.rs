//! memocc-gpu: the wgpu engine. A [`Context`] (its own headless device or a host
//! application's), pipelines built from `shaders/`, and the [`Mapper`] whose grids stay
//! on the GPU between frames. Every pass has a CPU twin in `memocc_core::cpu`.

pub mod bank_passes;
mod buffers;
mod context;
mod error;
mod mapper;
mod pipelines;

pub use context::{adapters, Context, POLL_TIMEOUT};
pub use error::{Error, Result};
pub use mapper::{Element, GridLayout, Mapper, MAX_FRAMES_IN_FLIGHT};
