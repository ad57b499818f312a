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
    #[error("the GPU device cannot hold {what}: {needed} bytes, its limit is {limit} bytes per binding ({})", fix_for(what))]
    TooLarge { what: &'static str, needed: u64, limit: u64 },
    #[error("GPU wait failed: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("GPU readback of {what} failed: {detail}")]
    Readback { what: &'static str, detail: String },
    #[error("the TSDF needs {needed} bricks; this engine holds at most {limit} (a layer is at most 8,192 texture rows of 8 bricks): use a larger --voxel than {voxel} m or fewer frames")]
    BrickCapacity { needed: u32, limit: u32, voxel: f32 },
    #[error("the GPU device binds {limit} storage textures per shader stage; {pass} needs {needed}")]
    TooFewStorageTextures { pass: &'static str, needed: u32, limit: u32 },
    #[error("the GPU device stopped working: {0}")]
    DeviceLost(String),
    #[error(transparent)]
    Core(#[from] memocc_core::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The setting that makes a buffer smaller, for [`Error::TooLarge`].
fn fix_for(what: &str) -> &'static str {
    if what.starts_with("tsdf") || what.starts_with("marching cubes") || what.starts_with("mesh") {
        "use a larger --voxel (memocc tsdf) or --tsdf-voxel (memocc run), or fewer frames"
    } else if what.starts_with("visible voxels") || what.starts_with("offscreen") {
        "draw a smaller map or a smaller --size"
    } else {
        "use fewer --pool-bricks, a coarser --grid voxel, or a smaller window; `memocc info` prints the device's limits"
    }
}
