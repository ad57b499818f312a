/// Everything memocc-gpu can refuse.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    #[error("could not open the GPU device {adapter}: {source}")]
    RequestDevice {
        adapter: String,
        #[source]
        source: wgpu::RequestDeviceError,
    },
    #[error("the GPU device cannot hold {what}: {needed} bytes, its limit is {limit} bytes per storage binding")]
    TooLarge { what: &'static str, needed: u64, limit: u64 },
    #[error("GPU wait failed: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("GPU readback of {what} failed: {detail}")]
    Readback { what: &'static str, detail: String },
    #[error("the TSDF needs {needed} bricks; this engine holds at most {limit} (each layer one 128 MiB storage binding): use a larger --voxel than {voxel} m or fewer frames")]
    BrickCapacity { needed: u32, limit: u32, voxel: f32 },
    #[error(transparent)]
    Core(#[from] memocc_core::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
