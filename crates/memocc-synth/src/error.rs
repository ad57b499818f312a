use std::path::PathBuf;

/// Everything memocc-synth can refuse or fail at; each names the file or the option.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A write through memocc-io (it names the file).
    #[error(transparent)]
    Io(#[from] memocc_io::Error),
    #[error("{path}: {source}")]
    Fs {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot encode image: {source}")]
    Encode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// The output folder is not one this crate may write into.
    #[error("{path}: {problem}")]
    Refused { path: PathBuf, problem: String },
    #[error("synth options: {0}")]
    Options(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
