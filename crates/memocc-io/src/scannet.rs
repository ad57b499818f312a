//! The ScanNet SensReader export layout: `depth/N.png` (16-bit millimetres),
//! `pose/N.txt` (4x4 camera-to-world; `-inf` where tracking was lost),
//! `intrinsic/intrinsic_depth.txt` (4x4), and label folders such as `label-filt/N.png`
//! (16-bit ids). memocc-synth writes the same layout with EmbodiedScan ids in its labels.

use std::path::{Path, PathBuf};

use memocc_core::{Frame, Intrinsics, Pose, Semantics};

use crate::seven_scenes::read_numbers;
use crate::{read_depth_png, Error, Result};

pub struct ScanNetFolder {
    pub dir: PathBuf,
    /// Frame numbers present in `depth/`, ascending.
    pub frames: Vec<u32>,
    pub depth_intrinsics: Intrinsics,
}

impl ScanNetFolder {
    pub fn open(dir: &Path) -> Result<ScanNetFolder> {
        let depth_dir = dir.join("depth");
        let entries = std::fs::read_dir(&depth_dir).map_err(|source| Error::Io { path: depth_dir.clone(), source })?;
        let mut frames: Vec<u32> = entries
            .filter_map(|e| e.ok()?.file_name().into_string().ok()?.strip_suffix(".png")?.parse().ok())
            .collect();
        frames.sort_unstable();
        if frames.is_empty() {
            return Err(Error::invalid(&depth_dir, "no N.png depth frames"));
        }
        let k = read_numbers(&dir.join("intrinsic/intrinsic_depth.txt"), 16)?;
        let depth_intrinsics = Intrinsics { fx: k[0] as f32, fy: k[5] as f32, cx: k[2] as f32, cy: k[6] as f32 };
        Ok(ScanNetFolder { dir: dir.into(), frames, depth_intrinsics })
    }

    /// Depth, pose and (when `labels` names a folder, e.g. "label-filt") the label image
    /// of one frame. Labels are taken as they are stored; ScanNet's raw ids need mapping.
    pub fn load(&self, frame: u32, labels: Option<&str>) -> Result<Frame> {
        let (width, height, depth) = read_depth_png(&self.dir.join(format!("depth/{frame}.png")), 1000.0)?;
        let v = read_numbers(&self.dir.join(format!("pose/{frame}.txt")), 16)?;
        let semantics = match labels {
            None => Semantics::None,
            Some(folder) => {
                let path = self.dir.join(format!("{folder}/{frame}.png"));
                let (w, h, ids) = read_label_png(&path)?;
                if (w, h) != (width, height) {
                    return Err(Error::invalid(&path, format!("labels are {w}x{h}, depth is {width}x{height}")));
                }
                Semantics::Labels(ids)
            }
        };
        Ok(Frame {
            width,
            height,
            intrinsics: self.depth_intrinsics,
            camera_to_world: Pose(std::array::from_fn(|r| std::array::from_fn(|c| v[r * 4 + c]))),
            depth: Some(depth),
            semantics,
        })
    }
}

/// A 16-bit (or 8-bit) grey label PNG: (width, height, ids).
pub fn read_label_png(path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let image = image::ImageReader::open(path)
        .map_err(|source| Error::Io { path: path.into(), source })?
        .decode()
        .map_err(|source| Error::Image { path: path.into(), source })?;
    let (w, h) = (image.width(), image.height());
    let ids = match image {
        image::DynamicImage::ImageLuma16(img) => img.into_raw(),
        image::DynamicImage::ImageLuma8(img) => img.into_raw().into_iter().map(u16::from).collect(),
        other => return Err(Error::invalid(path, format!("labels must be a grey PNG, found {:?}", other.color()))),
    };
    Ok((w, h, ids))
}
