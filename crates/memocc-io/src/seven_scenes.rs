//! The 7-Scenes / 3DMatch layout: `frame-NNNNNN.depth.png` (millimetres),
//! `frame-NNNNNN.pose.txt` (4x4 camera-to-world), `camera-intrinsics.txt` (3x3 K) in
//! the folder or the one above, optional `gravity-direction.txt`.

use std::path::{Path, PathBuf};

use memocc_core::{Frame, Intrinsics, Pose, Semantics};

use crate::{read_depth_png, Error, Result};

pub struct SevenScenes {
    pub dir: PathBuf,
    pub intrinsics: Intrinsics,
    /// Frame numbers present, ascending.
    pub frames: Vec<u32>,
    /// Gravity in world coordinates, when the folder gives it.
    pub gravity: Option<[f64; 3]>,
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })
}

/// Whitespace-separated numbers, exactly `count` of them (`-inf`, as ScanNet writes for
/// lost tracking, parses; the frame is refused later by `Frame::validate`).
pub(crate) fn read_numbers(path: &Path, count: usize) -> Result<Vec<f64>> {
    let text = read_text(path)?;
    let values: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| Error::invalid(path, format!("'{t}' is not a number"))))
        .collect::<Result<_>>()?;
    if values.len() != count {
        return Err(Error::invalid(path, format!("expected {count} numbers, found {}", values.len())));
    }
    Ok(values)
}

impl SevenScenes {
    pub fn open(dir: &Path) -> Result<SevenScenes> {
        let entries = std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
        let mut frames: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                name.strip_prefix("frame-")?.strip_suffix(".depth.png")?.parse().ok()
            })
            .collect();
        frames.sort_unstable();
        if frames.is_empty() {
            return Err(Error::invalid(dir, "no frame-NNNNNN.depth.png files: not a 7-Scenes / 3DMatch folder"));
        }
        let intrinsics_path = [dir.join("camera-intrinsics.txt"), dir.join("../camera-intrinsics.txt")]
            .into_iter()
            .find(|p| p.exists())
            .ok_or_else(|| Error::invalid(dir, "no camera-intrinsics.txt here or in the folder above"))?;
        let k = read_numbers(&intrinsics_path, 9)?;
        let intrinsics = Intrinsics { fx: k[0] as f32, fy: k[4] as f32, cx: k[2] as f32, cy: k[5] as f32 };
        let gravity_path = dir.join("gravity-direction.txt");
        let gravity = if gravity_path.exists() {
            let g = read_numbers(&gravity_path, 3)?;
            Some([g[0], g[1], g[2]])
        } else {
            None
        };
        Ok(SevenScenes { dir: dir.into(), intrinsics, frames, gravity })
    }

    pub fn path(&self, frame: u32, suffix: &str) -> PathBuf {
        self.dir.join(format!("frame-{frame:06}.{suffix}"))
    }

    pub fn pose(&self, frame: u32) -> Result<Pose> {
        let v = read_numbers(&self.path(frame, "pose.txt"), 16)?;
        Ok(Pose(std::array::from_fn(|r| std::array::from_fn(|c| v[r * 4 + c]))))
    }

    /// Depth and pose of one frame (7-Scenes has no labels: `Semantics::None`).
    pub fn load(&self, frame: u32) -> Result<Frame> {
        let (width, height, depth) = read_depth_png(&self.path(frame, "depth.png"), 1000.0)?;
        Ok(Frame {
            width,
            height,
            intrinsics: self.intrinsics,
            camera_to_world: self.pose(frame)?,
            depth: Some(depth),
            semantics: Semantics::None,
        })
    }
}
