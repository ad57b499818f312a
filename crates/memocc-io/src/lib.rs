//! memocc-io: frame-folder readers and the writers of every output file (npy, PLY, PNG).

mod atomic;
mod error;
pub mod fuzzing;
pub mod grid_file;
pub mod ground_truth;
mod image_files;
pub mod label_map;
mod layouts;
mod map_outputs;
pub mod mesh_ply;
pub mod npy;
pub mod pictures;
pub mod ply;
mod prefetch;
pub mod scene_list;
mod source;
pub mod trajectory_files;

pub use atomic::{write_atomic, write_bytes};
pub use error::{Error, Result};
pub use image_files::{decode_color, decode_depth_png, decode_label_png, read_color, read_depth_png, read_label_png, MAX_IMAGE_SIDE};
pub use label_map::{LabelMap, LabelSpace};
pub use map_outputs::{occupancy_rows, write_map_outputs, write_png};
pub use prefetch::Prefetch;
pub use source::{FrameFiles, FrameFolder, FrameSource, Layout, PixelValues, PoseFile, SourceOptions};
pub use trajectory_files::{associate, read_trajectory};
