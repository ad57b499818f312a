//! memocc-gpu: the wgpu engine. A [`Context`] (its own headless device or a host
//! application's, with the pipelines built on it), the pass registry
//! ([`passes::PASSES`]: shader, bindings generated from it, CPU twin), and the
//! [`GpuMapper`] whose grids stay on the GPU between frames. [`Mapper`] is the one
//! interface over it and the CPU twins' `CpuMapper`.

mod backend;
pub mod bank_passes;
mod buffers;
mod context;
mod error;
mod mapper;
pub mod passes;
mod readback;
pub mod render;
mod timer;
mod frame_upload;
mod tsdf;
mod tsdf_layers;
mod tsdf_mesh;

pub use backend::{Backend, Mapper};
pub use context::{adapters, Context, POLL_TIMEOUT};
pub use error::{Error, Result};
pub use mapper::{Element, GpuMapper, GridLayout, MAX_FRAMES_IN_FLIGHT};
pub use readback::PendingRead;
pub use tsdf::{DeviceMesh, GpuTsdf, TsdfTiming, MAX_BRICKS};
