use std::path::PathBuf;

/// Everything memocc-core can refuse. Messages name the file (where there is one)
/// and the problem, so a user can fix the input without reading the code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A weights file that cannot be used; `problem` says why.
    #[error("weights {origin}: {problem}")]
    Weights { origin: String, problem: String },
    /// Weights that are well-formed but do not fit the mapper's configuration.
    #[error("weights {origin} do not fit the configuration: {problem}")]
    WeightsMismatch { origin: String, problem: String },
    /// A frame that must not be fused; the caller skips and counts it.
    #[error("frame rejected: {0}")]
    InvalidFrame(String),
    /// A long-term memory bank file that cannot be used (unreadable, wrong shapes, a
    /// non-finite key, ...); `problem` says why. The file is left as it was.
    #[error("memory bank {origin}: {problem}")]
    Bank { origin: String, problem: String },
    /// A well-formed bank made for another grid, channel count, key or token layout.
    #[error("memory bank {origin} does not fit this mapper: {problem}")]
    BankMismatch { origin: String, problem: String },
    /// A configuration that cannot work (grid too large, unknown fusion mode, ...).
    #[error("invalid configuration: {0}")]
    Config(String),
    /// A brick coordinate that the 10-bit brick key cannot hold. Never wrapped: a wrapped
    /// key would fuse a far-away surface into a brick near the origin.
    #[error("brick {brick:?} lies more than {limit} bricks ({span_m} m) from the origin brick {origin:?}: use a larger voxel or move the origin brick")]
    BrickOutOfRange { brick: [i32; 3], origin: [i32; 3], limit: i32, span_m: f32 },
    /// A run checkpoint that cannot be resumed from (unreadable, made by another
    /// mapper or other settings); `problem` says why.
    #[error("checkpoint {origin}: {problem}")]
    Checkpoint { origin: String, problem: String },
    /// A brick hash table or pool that cannot grow any further.
    #[error("brick capacity: {0}")]
    Capacity(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
