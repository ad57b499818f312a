//! Each dataset layout resolved into a [`FrameFolder`]: the frame files, intrinsics,
//! depth scale and scene alignment. Decoding is shared (`FrameFolder::load`).

use std::path::{Path, PathBuf};

use memocc_core::{Intrinsics, Pose};

use crate::source::{matrix, parse_numbers, FrameFiles, FrameFolder, Layout, PoseFile};
use crate::{Error, Result};

fn list(dir: &Path) -> Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.into(), source })?;
    Ok(entries.filter_map(|e| e.ok()?.file_name().into_string().ok()).collect())
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })
}

/// Intrinsics from a 3x3 or 4x4 K matrix file.
fn read_k(path: &Path) -> Result<Intrinsics> {
    parse_k(&read_text(path)?, path)
}

/// A K matrix file's text; `path` names it in errors.
pub(crate) fn parse_k(text: &str, path: &Path) -> Result<Intrinsics> {
    let n = text.split_whitespace().count();
    let v = parse_numbers(text, if n == 16 { 16 } else { 9 }, path)?;
    let stride = if n == 16 { 4 } else { 3 };
    let k = Intrinsics { fx: v[0] as f32, fy: v[stride + 1] as f32, cx: v[2] as f32, cy: v[stride + 2] as f32 };
    if !(k.fx > 0.0 && k.fy > 0.0 && [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(path, format!("focal lengths {} and {} must be positive, and fx, fy, cx, cy finite (cx {}, cy {})", k.fx, k.fy, k.cx, k.cy)));
    }
    Ok(k)
}

/// A 4x4 camera-to-rig matrix (ScanNet's `extrinsic_*.txt`): finite and rigid, or an
/// error naming the file.
fn read_extrinsic(path: &Path) -> Result<Pose> {
    parse_extrinsic(&read_text(path)?, path)
}

pub(crate) fn parse_extrinsic(text: &str, path: &Path) -> Result<Pose> {
    let v = parse_numbers(text, 16, path)?;
    let m = matrix(&v);
    let r = |i: usize, j: usize| m.0[i][j];
    let orthonormal = (0..3).all(|i| (0..3).all(|j| ((0..3).map(|k| r(i, k) * r(j, k)).sum::<f64>() - (i == j) as u8 as f64).abs() < 1e-3));
    if v.iter().any(|x| !x.is_finite()) || !orthonormal || m.0[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(Error::invalid(path, "an extrinsic must be a rigid 4x4 transform (rotation, translation, last row 0 0 0 1)"));
    }
    Ok(m)
}

fn source(layout: Layout, dir: &Path, intrinsics: Intrinsics, depth_scale: f32, frames: Vec<FrameFiles>) -> FrameFolder {
    FrameFolder {
        layout,
        dir: dir.into(),
        intrinsics,
        color_intrinsics: intrinsics,
        color_from_depth: Pose::IDENTITY,
        depth_scale,
        frames,
        scene_from_world: Pose::IDENTITY,
        gravity: None,
        color_size: None,
        label_map: None,
        values: None,
    }
}

/// Numeric stems of `prefix<N><suffix>` files in `dir` (an absent folder has none).
fn numbered(dir: &Path, prefix: &str, suffix: &str) -> Vec<u32> {
    list(dir).unwrap_or_default().iter().filter_map(|n| n.strip_prefix(prefix)?.strip_suffix(suffix)?.parse().ok()).collect()
}

/// Frames are whatever any of the per-frame folders holds, so a frame that lost its
/// depth image is counted (and skipped with a reason), not silently absent.
fn union(lists: &[Vec<u32>]) -> Vec<u32> {
    let mut all: Vec<u32> = lists.concat();
    all.sort_unstable();
    all.dedup();
    all
}

/// ScanNet export: `color/N.jpg`, `depth/N.png`, `pose/N.txt`,
/// `intrinsic/intrinsic_{depth,color}.txt`, and the scene's `axisAlignment` from
/// `sceneXXXX_XX.txt` when the folder has one.
pub fn scannet(dir: &Path) -> Result<FrameFolder> {
    let ids = union(&[numbered(&dir.join("depth"), "", ".png"), numbered(&dir.join("pose"), "", ".txt"), numbered(&dir.join("color"), "", ".jpg")]);
    let k_path = dir.join("intrinsic/intrinsic_depth.txt");
    if !k_path.exists() {
        return Err(Error::invalid(dir, "missing intrinsic/intrinsic_depth.txt"));
    }
    let frames = ids
        .iter()
        .map(|i| FrameFiles {
            name: i.to_string(),
            depth: dir.join(format!("depth/{i}.png")),
            pose: PoseFile::Matrix(dir.join(format!("pose/{i}.txt"))),
            color: Some(dir.join(format!("color/{i}.jpg"))),
            labels: None,
            values: None,
        })
        .collect();
    let mut s = source(Layout::ScanNet, dir, read_k(&k_path)?, 1000.0, frames);
    let color_k = dir.join("intrinsic/intrinsic_color.txt");
    if color_k.exists() {
        s.color_intrinsics = read_k(&color_k)?;
    }
    if let Some(alignment) = axis_alignment(dir)? {
        s.scene_from_world = alignment;
    }
    s.color_size = color_size(dir)?;
    let (color_e, depth_e) = (dir.join("intrinsic/extrinsic_color.txt"), dir.join("intrinsic/extrinsic_depth.txt"));
    if color_e.exists() && depth_e.exists() {
        s.color_from_depth = read_extrinsic(&color_e)?.rigid_inverse().mul(&read_extrinsic(&depth_e)?);
    }
    Ok(s)
}

/// The folder's `scene*.txt` files (the SensReader export's header), in name order,
/// with their text.
fn scene_headers(dir: &Path) -> Result<Vec<(PathBuf, String)>> {
    let mut names: Vec<String> = list(dir)?.into_iter().filter(|n| n.starts_with("scene") && n.ends_with(".txt")).collect();
    names.sort();
    names.into_iter().map(|name| Ok((dir.join(&name), read_text(&dir.join(name))?))).collect()
}

/// `colorWidth` and `colorHeight` from the folder's `scene*.txt`: the image size
/// `intrinsic_color.txt` belongs to.
fn color_size(dir: &Path) -> Result<Option<(u32, u32)>> {
    for (path, text) in scene_headers(dir)? {
        if let Some(size) = parse_color_size(&text, &path)? {
            return Ok(Some(size));
        }
    }
    Ok(None)
}

pub(crate) fn parse_color_size(text: &str, path: &Path) -> Result<Option<(u32, u32)>> {
    let value = |key: &str| -> Result<Option<u32>> {
        let Some(line) = text.lines().find(|l| l.split('=').next().is_some_and(|k| k.trim() == key)) else { return Ok(None) };
        let v = line.split_once('=').map_or("", |(_, v)| v.trim());
        v.parse::<u32>().ok().filter(|&v| v > 0).map(Some).ok_or_else(|| Error::invalid(path, format!("{key} = {v} is not a positive whole number")))
    };
    Ok(value("colorWidth")?.zip(value("colorHeight")?))
}

/// `axisAlignment = 16 numbers` from the folder's `scene*.txt`, if there is one.
fn axis_alignment(dir: &Path) -> Result<Option<Pose>> {
    for (path, text) in scene_headers(dir)? {
        if let Some(alignment) = parse_axis_alignment(&text, &path)? {
            return Ok(Some(alignment));
        }
    }
    Ok(None)
}

pub(crate) fn parse_axis_alignment(text: &str, path: &Path) -> Result<Option<Pose>> {
    let Some(line) = text.lines().find(|l| l.trim_start().starts_with("axisAlignment")) else { return Ok(None) };
    let values = line.split_once('=').map_or("", |(_, v)| v);
    let v: Vec<f64> =
        values.split_whitespace().map(|t| t.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| Error::invalid(path, "axisAlignment holds a non-number"))?;
    if v.len() != 16 || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::invalid(path, format!("axisAlignment needs 16 finite numbers, found {}", v.len())));
    }
    Ok(Some(matrix(&v)))
}

pub(crate) fn has_seven_scenes_frames(dir: &Path) -> bool {
    let has = |d: &Path| list(d).is_ok_and(|names| names.iter().any(|n| n.starts_with("frame-") && n.ends_with(".depth.png")));
    has(dir) || list(dir).is_ok_and(|names| names.iter().any(|n| n.starts_with("seq-") && has(&dir.join(n))))
}

/// 7-Scenes / 3DMatch: frames in the folder or in its `seq-XX/` subfolders,
/// `camera-intrinsics.txt` here or one folder up. Where `gravity-direction.txt` is
/// given, the scene frame is the world rotated so gravity points down -z.
pub fn seven_scenes(dir: &Path) -> Result<FrameFolder> {
    let mut folders: Vec<(String, PathBuf)> = vec![(String::new(), dir.to_path_buf())];
    let mut seqs: Vec<String> = list(dir)?.into_iter().filter(|n| n.starts_with("seq-") && dir.join(n).is_dir()).collect();
    seqs.sort();
    folders.extend(seqs.into_iter().map(|s| (format!("{s}/"), dir.join(s))));
    let mut frames = Vec::new();
    for (prefix, folder) in &folders {
        let ids = union(&[numbered(folder, "frame-", ".depth.png"), numbered(folder, "frame-", ".pose.txt")]);
        frames.extend(ids.into_iter().map(|i| {
            // 7-Scenes has JPEG colour, 3DMatch PNG.
            let jpg = folder.join(format!("frame-{i:06}.color.jpg"));
            let color = if jpg.exists() { jpg } else { folder.join(format!("frame-{i:06}.color.png")) };
            FrameFiles {
                name: format!("{prefix}frame-{i:06}"),
                depth: folder.join(format!("frame-{i:06}.depth.png")),
                pose: PoseFile::Matrix(folder.join(format!("frame-{i:06}.pose.txt"))),
                color: Some(color),
                labels: None,
                values: None,
            }
        }));
    }
    let k_path = [dir.join("camera-intrinsics.txt"), dir.join("../camera-intrinsics.txt")]
        .into_iter()
        .find(|p| p.exists())
        .ok_or_else(|| Error::invalid(dir, "missing camera-intrinsics.txt (looked here and one folder up)"))?;
    let mut s = source(Layout::SevenScenes, dir, read_k(&k_path)?, 1000.0, frames);
    let gravity_path = dir.join("gravity-direction.txt");
    if gravity_path.exists() {
        let (g, alignment) = parse_gravity(&read_text(&gravity_path)?, &gravity_path)?;
        (s.gravity, s.scene_from_world) = (Some(g), alignment);
    }
    Ok(s)
}

/// `gravity-direction.txt`'s text: the direction, and the scene frame it gives.
pub(crate) fn parse_gravity(text: &str, path: &Path) -> Result<([f64; 3], Pose)> {
    let g = parse_numbers(text, 3, path)?;
    let g = [g[0], g[1], g[2]];
    Ok((g, Pose::gravity_alignment(g).ok_or_else(|| Error::invalid(path, "gravity direction has zero length"))?))
}

#[derive(serde::Deserialize)]
struct CamParams {
    camera: Camera,
}
#[derive(serde::Deserialize)]
struct Camera {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    scale: f32,
}

/// Replica as NICE-SLAM ships it: `results/depthNNNNNN.png`, pose N on line N of
/// `traj.txt`, `cam_params.json` (intrinsics and the depth scale, 6553.5 per metre)
/// here or one folder up.
pub fn replica(dir: &Path) -> Result<FrameFolder> {
    let results = dir.join("results");
    let ids = union(&[numbered(&results, "depth", ".png"), numbered(&results, "frame", ".jpg")]);
    let traj = dir.join("traj.txt");
    let frames = ids
        .iter()
        .map(|&i| FrameFiles {
            name: format!("{i:06}"),
            depth: results.join(format!("depth{i:06}.png")),
            pose: PoseFile::TrajectoryLine(traj.clone(), i as usize),
            color: Some(results.join(format!("frame{i:06}.jpg"))),
            labels: None,
            values: None,
        })
        .collect();
    let params_path = [dir.join("cam_params.json"), dir.join("../cam_params.json")]
        .into_iter()
        .find(|p| p.exists())
        .ok_or_else(|| Error::invalid(dir, "missing cam_params.json (looked here and one folder up)"))?;
    let (intrinsics, scale) = parse_cam_params(&read_text(&params_path)?, &params_path)?;
    Ok(source(Layout::Replica, dir, intrinsics, scale, frames))
}

/// `cam_params.json`'s text: the intrinsics and the depth units per metre.
pub(crate) fn parse_cam_params(text: &str, path: &Path) -> Result<(Intrinsics, f32)> {
    let params: CamParams = serde_json::from_str(text).map_err(|e| Error::invalid(path, format!("not NICE-SLAM camera parameters: {e}")))?;
    let c = params.camera;
    if !(c.scale > 0.0 && c.fx > 0.0 && c.fy > 0.0 && [c.scale, c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite())) {
        return Err(Error::invalid(path, "scale and focal lengths must be positive, and all five finite"));
    }
    Ok((Intrinsics { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy }, c.scale))
}
