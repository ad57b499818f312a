//! memocc-io: frame-folder readers and the writers of every output file (npy, PLY, PNG).

mod atomic;
mod error;
mod image_files;
mod map_outputs;
pub mod npy;
pub mod pictures;
pub mod ply;
pub mod scannet;
pub mod seven_scenes;

pub use atomic::{write_atomic, write_bytes};
pub use error::{Error, Result};
pub use image_files::read_depth_png;
pub use map_outputs::{occupancy_rows, write_map_outputs, write_png};
pub use scannet::ScanNetFolder;
pub use seven_scenes::SevenScenes;
