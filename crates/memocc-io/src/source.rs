//! Frame folders on disk, behind one [`FrameFolder`]: the ScanNet SensReader export,
//! the 7-Scenes / 3DMatch layout and the Replica NICE-SLAM layout. Each layout is
//! resolved once into a list of per-frame files; one loader decodes any of them.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use memocc_core::{Frame, Intrinsics, Pose, Semantics};

use crate::label_map::LabelMap;
use crate::{layouts, read_depth_png, Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `color/ depth/ pose/ intrinsic/ label-filt/` (memocc-synth writes it too).
    ScanNet,
    /// `frame-NNNNNN.{color.jpg,depth.png,pose.txt}`, `camera-intrinsics.txt`, `seq-XX/`.
    SevenScenes,
    /// NICE-SLAM Replica: `results/{frame,depth}NNNNNN.*`, `traj.txt`, `cam_params.json`.
    Replica,
}

impl FromStr for Layout {
    type Err = Error;
    fn from_str(s: &str) -> Result<Layout> {
        match s {
            "scannet" => Ok(Layout::ScanNet),
            "7scenes" | "3dmatch" => Ok(Layout::SevenScenes),
            "replica" => Ok(Layout::Replica),
            _ => Err(Error::invalid(s, "unknown layout (expected scannet, 7scenes, 3dmatch or replica)")),
        }
    }
}

/// Where a frame's pose comes from.
#[derive(Clone, Debug)]
pub enum PoseFile {
    /// A 4x4 text file.
    Matrix(PathBuf),
    /// Line `line` (0-based) of a trajectory file with 16 numbers per line.
    TrajectoryLine(PathBuf, usize),
}

#[derive(Clone, Debug)]
pub struct FrameFiles {
    /// How messages name the frame, e.g. "frame-000012" or "seq-02/frame-000003".
    pub name: String,
    pub depth: PathBuf,
    pub pose: PoseFile,
    pub color: Option<PathBuf>,
    pub labels: Option<PathBuf>,
    /// Per-pixel probabilities or features (`.npy`, (H, W, D) or (D, H, W) float32).
    pub values: Option<PathBuf>,
}

/// What the per-pixel `.npy` files of a folder hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelValues {
    /// Class probabilities of classes 1..=K (a softmax over the label space, without void).
    Probs,
    /// Feature maps of any width.
    Features,
}

/// What the user asked for beyond the layout's defaults.
#[derive(Clone, Debug, Default)]
pub struct SourceOptions {
    pub layout: Option<Layout>,
    /// A folder of label images named like the depth frames (`N.png`, or
    /// `frame-NNNNNN.label.png`); relative paths are taken inside the scene folder.
    pub labels: Option<PathBuf>,
    /// Map label ids through this table (ScanNet's raw ids).
    pub label_map: Option<LabelMap>,
    /// A folder of per-frame `.npy` files named after the frames (`12.npy`,
    /// `frame-000012.npy`), and what they hold; they replace labels.
    pub values: Option<(PathBuf, PixelValues)>,
}

/// A sequence of frames the pipeline can decode in any order, from any thread.
pub trait FrameSource: Send + Sync {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// How messages name frame `i` (a file stem, e.g. "frame-000012").
    fn frame_name(&self, i: usize) -> String;
    /// Decode frame `i`; errors name the file and the problem.
    fn load(&self, i: usize) -> Result<Frame>;
    /// World to the z-up scene frame the grid lives in.
    fn scene_from_world(&self) -> Pose;
    /// One line for logs and summaries.
    fn describe(&self) -> String;
}

/// A scene folder resolved into its frames.
#[derive(Clone, Debug)]
pub struct FrameFolder {
    pub layout: Layout,
    pub dir: PathBuf,
    pub intrinsics: Intrinsics,
    /// Of the colour images (the depth camera's where the layout gives no other).
    pub color_intrinsics: Intrinsics,
    /// Depth camera to colour camera: ScanNet's `inverse(extrinsic_color) *
    /// extrinsic_depth` (each a camera-to-rig matrix) where the export has both files,
    /// else the identity.
    pub color_from_depth: Pose,
    /// Raw depth units per metre.
    pub depth_scale: f32,
    pub frames: Vec<FrameFiles>,
    /// World to the z-up scene frame (ScanNet axisAlignment; identity where none is given).
    pub scene_from_world: Pose,
    /// 7-Scenes' gravity direction, when the folder gives one.
    pub gravity: Option<[f64; 3]>,
    /// The image size `color_intrinsics` belong to, where the folder says (ScanNet's
    /// `colorWidth` / `colorHeight`).
    pub color_size: Option<(u32, u32)>,
    pub label_map: Option<LabelMap>,
    pub values: Option<PixelValues>,
}

impl FrameFolder {
    /// Detect the layout (unless `options.layout` forces one) and list the frames.
    pub fn open(dir: &Path, options: &SourceOptions) -> Result<FrameFolder> {
        if !dir.is_dir() {
            return Err(Error::invalid(dir, "not a folder"));
        }
        let layout = match options.layout {
            Some(layout) => layout,
            None => detect(dir)?,
        };
        let mut source = match layout {
            Layout::ScanNet => layouts::scannet(dir)?,
            Layout::SevenScenes => layouts::seven_scenes(dir)?,
            Layout::Replica => layouts::replica(dir)?,
        };
        if let Some(folder) = &options.labels {
            let folder = if folder.is_absolute() { folder.clone() } else { dir.join(folder) };
            if !folder.is_dir() {
                return Err(Error::invalid(&folder, "label folder does not exist"));
            }
            for f in &mut source.frames {
                f.labels = Some(folder.join(label_file_name(layout, &f.name, &f.depth)));
            }
        }
        source.label_map = options.label_map.clone();
        if let Some((folder, kind)) = &options.values {
            let folder = if folder.is_absolute() { folder.clone() } else { dir.join(folder) };
            if !folder.is_dir() {
                return Err(Error::invalid(&folder, "folder of per-pixel .npy files does not exist"));
            }
            for f in &mut source.frames {
                f.values = Some(folder.join(format!("{}.npy", f.name)));
                f.labels = None;
            }
            source.values = Some(*kind);
        }
        if source.frames.is_empty() {
            return Err(Error::invalid(dir, format!("no frames found ({layout:?} layout)")));
        }
        Ok(source)
    }

}

impl FrameSource for FrameFolder {
    fn len(&self) -> usize {
        self.frames.len()
    }

    fn frame_name(&self, i: usize) -> String {
        self.frames[i].name.clone()
    }

    fn scene_from_world(&self) -> Pose {
        self.scene_from_world
    }

    fn describe(&self) -> String {
        format!("{} ({:?} layout, {} frames)", self.dir.display(), self.layout, self.frames.len())
    }

    /// Decode frame `i`: depth in metres (0 = invalid), the pose, and labels when the
    /// source has them (resampled nearest to the depth resolution, mapped through the
    /// label table). Every error names the file and the problem.
    fn load(&self, i: usize) -> Result<Frame> {
        let files = &self.frames[i];
        if !files.depth.exists() {
            return Err(Error::invalid(&files.depth, "missing: this frame has no depth image"));
        }
        let (width, height, depth) = read_depth_png(&files.depth, self.depth_scale)?;
        let camera_to_world = read_pose(&files.pose)?;
        let semantics = match (&files.labels, &files.values) {
            (_, Some(path)) => {
                let (w, h, dim, values) = read_pixel_values(path)?;
                let data = resample_nearest(path, &values, dim, (w, h), (width, height))?;
                match self.values {
                    Some(PixelValues::Features) => Semantics::Features { dim: dim as u32, data },
                    _ => Semantics::Probs(data),
                }
            }
            (None, None) => Semantics::None,
            (Some(path), None) => {
                let (w, h, ids) = crate::image_files::read_label_png(path)?;
                let mut ids = resample_nearest(path, &ids, 1, (w, h), (width, height))?;
                if let Some(map) = &self.label_map {
                    map.apply(&mut ids, path)?;
                }
                Semantics::Labels(ids)
            }
        };
        let color = match &files.color {
            Some(path) if path.exists() => {
                let mut color = crate::image_files::read_color(path, self.color_intrinsics, self.color_from_depth)?;
                // Colour with no intrinsics of its own is the depth camera's image size.
                let size = self.color_size.or((self.color_intrinsics == self.intrinsics).then_some((width, height)));
                crate::image_files::fit_color_intrinsics(path, &mut color, size)?;
                Some(color)
            }
            _ => None,
        };
        Ok(Frame { width, height, intrinsics: self.intrinsics, camera_to_world, depth: Some(depth), semantics, color })
    }
}


fn detect(dir: &Path) -> Result<Layout> {
    if dir.join("depth").is_dir() && dir.join("pose").is_dir() {
        Ok(Layout::ScanNet)
    } else if dir.join("results").is_dir() && dir.join("traj.txt").is_file() {
        Ok(Layout::Replica)
    } else if layouts::has_seven_scenes_frames(dir) {
        Ok(Layout::SevenScenes)
    } else {
        Err(Error::invalid(dir, "not a ScanNet (depth/, pose/), 7-Scenes/3DMatch (frame-NNNNNN.depth.png) or Replica (results/, traj.txt) folder; --layout forces one"))
    }
}

/// The label image of a depth frame: ScanNet `depth/12.png` -> `12.png`, 7-Scenes
/// `frame-000012.depth.png` -> `frame-000012.label.png`, Replica `depth000012.png` -> `label000012.png`.
fn label_file_name(layout: Layout, frame_name: &str, depth: &Path) -> String {
    let name = depth.file_name().and_then(|n| n.to_str()).unwrap_or("");
    match layout {
        Layout::ScanNet => name.to_string(),
        // The frame name keeps a `seq-XX/` prefix, so sequences do not share labels.
        Layout::SevenScenes => format!("{frame_name}.label.png"),
        Layout::Replica => name.replacen("depth", "label", 1),
    }
}

/// Whitespace-separated numbers, exactly `count` of them (`-inf`, as ScanNet writes for
/// lost tracking, parses: `read_pose` refuses it with the file's name).
pub(crate) fn read_numbers(path: &Path, count: usize) -> Result<Vec<f64>> {
    parse_numbers(&read_text(path)?, count, path)
}

pub(crate) fn parse_numbers(text: &str, count: usize, path: &Path) -> Result<Vec<f64>> {
    let values: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| Error::invalid(path, format!("'{t}' is not a number"))))
        .collect::<Result<_>>()?;
    if values.len() != count {
        return Err(Error::invalid(path, format!("expected {count} numbers, found {}", values.len())));
    }
    Ok(values)
}

pub(crate) fn matrix(v: &[f64]) -> Pose {
    Pose(std::array::from_fn(|r| std::array::from_fn(|c| v[r * 4 + c])))
}

fn read_pose(pose: &PoseFile) -> Result<Pose> {
    match pose {
        PoseFile::Matrix(path) => parse_pose(&read_text(path)?, path),
        PoseFile::TrajectoryLine(path, line) => parse_trajectory_line(&read_text(path)?, *line, path),
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })
}

/// A 4x4 pose file's text; `path` names it in errors.
pub(crate) fn parse_pose(text: &str, path: &Path) -> Result<Pose> {
    finite_pose(matrix(&parse_numbers(text, 16, path)?), path)
}

/// Line `line` (0-based) of a trajectory file's text, 16 numbers.
pub(crate) fn parse_trajectory_line(text: &str, line: usize, path: &Path) -> Result<Pose> {
    let row = text.lines().nth(line).ok_or_else(|| Error::invalid(path, format!("has no line {}", line + 1)))?;
    let values = parse_numbers(row, 16, path).map_err(|e| Error::invalid(path, format!("line {}: {e}", line + 1)))?;
    finite_pose(matrix(&values), path)
}

fn finite_pose(pose: Pose, path: &Path) -> Result<Pose> {
    if !pose.is_finite() {
        return Err(Error::invalid(path, "pose has a non-finite entry (lost tracking)"));
    }
    Ok(pose)
}

/// A per-pixel `.npy` of float32, (H, W, D) or (D, H, W) (D taken as the axis smaller
/// than both image axes): (width, height, D, pixel-major values).
fn read_pixel_values(path: &Path) -> Result<(u32, u32, usize, Vec<f32>)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    parse_pixel_values(&bytes, path)
}

/// [`read_pixel_values`] of bytes already read; `path` names them in errors.
pub(crate) fn parse_pixel_values(bytes: &[u8], path: &Path) -> Result<(u32, u32, usize, Vec<f32>)> {
    let (shape, values): (_, Vec<f32>) = crate::npy::parse_npy(bytes, path)?;
    let [a, b, c] = shape[..] else {
        return Err(Error::invalid(path, format!("expected a 3-D array (H, W, D) or (D, H, W), found shape {shape:?}")));
    };
    // (H, W, D) when the last axis is the smallest, else (D, H, W).
    let transposed = !(c <= a && c <= b);
    let (d, h, w) = if transposed { (a, b, c) } else { (c, a, b) };
    let side = |n: u64| (1..=crate::image_files::MAX_IMAGE_SIDE as u64).contains(&n);
    if d == 0 || !side(h) || !side(w) {
        return Err(Error::invalid(path, format!("shape {shape:?}: expected image sides 1..={} and at least one value per pixel", crate::image_files::MAX_IMAGE_SIDE)));
    }
    let (d, h, w) = (d as usize, h as usize, w as usize);
    if !transposed {
        return Ok((w as u32, h as u32, d, values));
    }
    // (D, H, W): transpose to pixel-major.
    let mut out = vec![0.0; values.len()];
    for ch in 0..d {
        for p in 0..h * w {
            out[p * d + ch] = values[ch * h * w + p];
        }
    }
    Ok((w as u32, h as u32, d, out))
}

/// Labels (or per-pixel vectors of `per_pixel` values) at another resolution of the
/// same aspect ratio are resampled nearest to the depth resolution; a different aspect
/// ratio means the wrong image.
pub(crate) fn resample_nearest<T: Copy>(path: &Path, ids: &[T], per_pixel: usize, from: (u32, u32), to: (u32, u32)) -> Result<Vec<T>> {
    if from == to {
        return Ok(ids.to_vec());
    }
    if from.0 == 0 || from.1 == 0 {
        return Err(Error::invalid(path, format!("image is {}x{}: empty", from.0, from.1)));
    }
    let aspect = |(w, h): (u32, u32)| w as f64 / h as f64;
    if (aspect(from) / aspect(to) - 1.0).abs() > 0.01 {
        return Err(Error::invalid(path, format!("labels are {}x{}, depth is {}x{}: not the same image", from.0, from.1, to.0, to.1)));
    }
    let (sx, sy) = (from.0 as f64 / to.0 as f64, from.1 as f64 / to.1 as f64);
    let mut out = Vec::with_capacity((to.0 * to.1) as usize * per_pixel);
    for y in 0..to.1 {
        let fy = (((y as f64 + 0.5) * sy) as u32).min(from.1 - 1);
        for x in 0..to.0 {
            let fx = (((x as f64 + 0.5) * sx) as u32).min(from.0 - 1);
            let at = (fy * from.0 + fx) as usize * per_pixel;
            out.extend_from_slice(&ids[at..at + per_pixel]);
        }
    }
    Ok(out)
}
