//! memocc-io: frame-folder readers and writers. So far the 7-Scenes / 3DMatch layout;
//! ScanNet, Replica and the output writers come with `memocc run`.

mod atomic;
mod error;
mod image_files;
pub mod npy;
pub mod seven_scenes;

pub use atomic::{write_atomic, write_bytes};
pub use error::{Error, Result};
pub use image_files::read_depth_png;
pub use seven_scenes::SevenScenes;
