//! memocc-io: frame-folder readers and writers. So far the 7-Scenes / 3DMatch layout;
//! ScanNet, Replica and the output writers come with `memocc run`.

mod error;
mod image_files;
pub mod seven_scenes;

pub use error::{Error, Result};
pub use image_files::read_depth_png;
pub use seven_scenes::SevenScenes;
