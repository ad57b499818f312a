//! Writing one scene folder (ScanNet SensReader export layout plus EmbodiedScan-style
//! ground truth under `gt/`). Frames are rendered and written in parallel; every file
//! is written atomically through memocc-io.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use memocc_core::{GridSpec, Pose};
use memocc_io::grid_file::GridFile;
use memocc_io::npy::write_npy;
use memocc_io::write_bytes;
use rayon::prelude::*;
use serde_json::json;

use crate::moves::{self, VoxelChanges};
use crate::noise::{depth_to_millimetres, kinect_depth, segmentation};
use crate::render::{colour, render, scannet_intrinsics};
use crate::rng::{stream, Rng};
use crate::room::Room;
use crate::trajectory::trajectory;
use crate::truth::{occupancy_dense, occupancy_rows, visibility};
use crate::{Error, Result};

/// `generator.name` in the grid.json of every folder this crate writes: the mark that
/// lets a later run overwrite the folder.
pub const GENERATOR_NAME: &str = "memocc-synth";
/// JPEG quality of the colour images.
const JPEG_QUALITY: u8 = 90;
/// Ground truth that only a scene with moves has.
const MOVE_FILES: [&str; 2] = ["occupancy_before.npy", "moves.json"];
const FRAME_DIRS: [(&str, &str); 5] = [("color", "jpg"), ("depth", "png"), ("pose", "txt"), ("label-filt", "png"), ("label-pred", "png")];

#[derive(Clone, Debug, PartialEq)]
pub struct SynthOptions {
    pub seed: u64,
    pub frames: usize,
    /// The ground-truth grid; the room's floor and walls are snapped to it.
    pub grid: GridSpec,
    /// Share of labelled pixels that `label-pred/` gets wrong (0 = identical to label-filt).
    pub seg_noise: f32,
    /// (metres, degrees) sigma of independent per-frame noise on the written poses
    /// (rendering always uses the true poses).
    pub pose_noise: Option<(f32, f32)>,
    pub width: u32,
    pub height: u32,
    /// Furniture groups relocated during the walk (0 = a static room); see [`crate::moves`].
    pub moves: usize,
    /// First frame that sees the moved room; None = half the walk, so that the first
    /// visit sees the old places and the return the new ones.
    pub move_frame: Option<usize>,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions { seed: 0, frames: 60, grid: GridSpec::EMBODIEDSCAN, seg_noise: 0.25, pose_noise: None, width: 640, height: 480, moves: 0, move_frame: None }
    }
}

impl SynthOptions {
    fn validate(&self) -> Result<()> {
        self.grid.validate().map_err(|e| Error::Options(e.to_string()))?;
        if self.frames == 0 {
            return Err(Error::Options("frames must be at least 1".into()));
        }
        if self.width < 8 || self.height < 8 || self.width > 8192 || self.height > 8192 {
            return Err(Error::Options(format!("image size {}x{} must be 8..=8192 on each side", self.width, self.height)));
        }
        if !(0.0..=1.0).contains(&self.seg_noise) {
            return Err(Error::Options(format!("seg_noise {} must be in [0, 1]", self.seg_noise)));
        }
        if let Some((m, d)) = self.pose_noise {
            if !(m.is_finite() && d.is_finite() && m >= 0.0 && d >= 0.0) {
                return Err(Error::Options(format!("pose_noise ({m}, {d}) must be finite and non-negative")));
            }
        }
        if self.moves > 0 && self.frames < 2 {
            return Err(Error::Options(format!("moves need at least 2 frames (one before the move, one after), not {}", self.frames)));
        }
        if let Some(f) = self.move_frame {
            if self.moves == 0 {
                return Err(Error::Options("move_frame without moves: nothing would move".into()));
            }
            if !(1..self.frames).contains(&f) {
                return Err(Error::Options(format!("move_frame {f} must be in 1..{} (at least one frame before the move and one from it on)", self.frames)));
            }
        }
        Ok(())
    }

    /// The frame the moves happen at (meaningful when `moves > 0`).
    pub fn move_frame(&self) -> usize {
        self.move_frame.unwrap_or(self.frames / 2)
    }
}

/// What [`generate`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneInfo {
    pub frames: usize,
    /// Rows of `gt/occupancy.npy`.
    pub occupied_voxels: usize,
    /// Distinct labels in `gt/occupancy.npy`, ascending.
    pub classes_present: Vec<u32>,
    /// Measured share of labelled pixels (label-filt != 0) where label-pred != label-filt.
    pub label_pixel_disagreement: f64,
    /// Furniture groups moved (at most `SynthOptions::moves`; fewer when no more
    /// candidates could be placed).
    pub moved: usize,
}

fn fs_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Fs { path: path.into(), source }
}

/// Accept an empty or missing folder, or a previous synth scene (then remove its frame
/// files beyond the new frame count, so the folder holds exactly this scene).
fn prepare_folder(out: &Path, frames: usize, moves: bool) -> Result<()> {
    if out.exists() {
        if !out.is_dir() {
            return Err(Error::Refused { path: out.into(), problem: "exists and is not a folder".into() });
        }
        let empty = std::fs::read_dir(out).map_err(fs_err(out))?.next().is_none();
        if !empty {
            let grid_json = out.join("gt/grid.json");
            let ours = GridFile::read(&grid_json)
                .ok()
                .and_then(|g| g.generator)
                .is_some_and(|g| g.get("name").and_then(|n| n.as_str()) == Some(GENERATOR_NAME));
            if !ours {
                return Err(Error::Refused {
                    path: out.into(),
                    problem: format!("is not empty and not a scene written by {GENERATOR_NAME} (no gt/grid.json of ours); refusing to write into it"),
                });
            }
            for (dir, ext) in FRAME_DIRS {
                let dir = out.join(dir);
                let Ok(entries) = std::fs::read_dir(&dir) else { continue };
                for entry in entries.flatten() {
                    let name = entry.file_name().to_string_lossy().into_owned();
                    let stale = name.strip_suffix(&format!(".{ext}")).and_then(|n| n.parse::<usize>().ok()).is_some_and(|n| n >= frames);
                    if stale {
                        std::fs::remove_file(entry.path()).map_err(fs_err(&entry.path()))?;
                    }
                }
            }
            // A static scene written over a moving one must not keep its move records.
            if !moves {
                for name in MOVE_FILES {
                    let p = out.join("gt").join(name);
                    if p.exists() {
                        std::fs::remove_file(&p).map_err(fs_err(&p))?;
                    }
                }
            }
        }
    }
    for dir in FRAME_DIRS.iter().map(|d| d.0).chain(["intrinsic", "gt"]) {
        let p = out.join(dir);
        std::fs::create_dir_all(&p).map_err(fs_err(&p))?;
    }
    Ok(())
}

/// A 4x4 matrix as ScanNet's SensReader writes it (numpy `%f`: six decimals, spaces).
fn matrix_text(m: &[[f64; 4]; 4]) -> String {
    m.iter().map(|r| format!("{:.6} {:.6} {:.6} {:.6}\n", r[0], r[1], r[2], r[3])).collect()
}

fn png16(path: &Path, w: u32, h: u32, values: &[u16]) -> Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    let mut buf = Vec::new();
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&bytes, w, h, ExtendedColorType::L16)
        .map_err(|source| Error::Encode { path: path.into(), source })?;
    Ok(write_bytes(path, &buf)?)
}

fn jpeg(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<()> {
    let mut buf = Vec::new();
    JpegEncoder::new_with_quality(&mut buf, JPEG_QUALITY)
        .encode(rgb, w, h, ExtendedColorType::Rgb8)
        .map_err(|source| Error::Encode { path: path.into(), source })?;
    Ok(write_bytes(path, &buf)?)
}

/// Rotation by `angle` radians about the unit `axis` (Rodrigues).
fn rotation(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = axis;
    let t = 1.0 - c;
    [
        [c + x * x * t, x * y * t - z * s, x * z * t + y * s],
        [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
        [z * x * t - y * s, z * y * t + x * s, c + z * z * t],
    ]
}

/// The pose as written: the true one, or with independent per-frame Gaussian noise
/// (translation sigma per axis; rotation about a random axis by a Gaussian angle,
/// applied in the world frame about the camera centre).
fn written_pose(pose: &Pose, noise: Option<(f32, f32)>, seed: u64, frame: u64) -> Pose {
    let Some((metres, degrees)) = noise else { return *pose };
    let mut rng = Rng::keyed(&[seed, stream::POSE_NOISE, frame]);
    let axis = [rng.gaussian() as f64, rng.gaussian() as f64, rng.gaussian() as f64];
    let l = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt().max(1e-9);
    let r = rotation(axis.map(|a| a / l), (degrees as f64).to_radians() * rng.gaussian() as f64);
    let src = &pose.0;
    let mut m = pose.0;
    for (row, rr) in m.iter_mut().zip(&r) {
        for (c, v) in row.iter_mut().take(3).enumerate() {
            *v = rr[0] * src[0][c] + rr[1] * src[1][c] + rr[2] * src[2][c];
        }
        row[3] += metres as f64 * rng.gaussian() as f64;
    }
    Pose(m)
}

/// An f32 as the decimal it was written as (f32 -> f64 would print 0.6299999952316284).
pub(crate) fn short(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

/// ScanNet's 4x4 depth intrinsics at this resolution, f64 (the file's numbers).
fn intrinsic_matrix(width: u32, height: u32) -> [[f64; 4]; 4] {
    let (sx, sy) = (width as f64 / 640.0, height as f64 / 480.0);
    [[577.87 * sx, 0.0, 320.0 * sx - 0.5, 0.0], [0.0, 577.87 * sy, 240.0 * sy - 0.5, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
}

/// Write `occupancy.npy`-style rows of `dense`; returns the rows.
fn write_occupancy(path: &Path, grid: &GridSpec, dense: &[u16]) -> Result<Vec<[i64; 4]>> {
    let rows = occupancy_rows(grid, dense);
    let flat: Vec<i64> = rows.iter().flatten().copied().collect();
    write_npy(path, &[rows.len() as u64, 4], &flat)?;
    Ok(rows)
}

/// Generate one scene into `out` (see the crate docs for the layout). `out` is created
/// if missing; a non-empty folder is refused unless it holds a previous synth scene.
/// `progress(done, total)` is called as frames finish, from worker threads.
pub fn generate(opts: &SynthOptions, out: &Path, progress: &(dyn Fn(usize, usize) + Sync)) -> Result<SceneInfo> {
    opts.validate()?;
    prepare_folder(out, opts.frames, opts.moves > 0)?;
    let (w, h, grid) = (opts.width, opts.height, opts.grid);
    let room = Room::generate(opts.seed, &grid);
    // The walk is planned in the room as it starts: the camera does not know what will move.
    let poses = trajectory(&room, opts.frames, opts.seed);
    let moves = (opts.moves > 0).then(|| moves::plan(&room, &poses, opts.moves, opts.move_frame(), opts.seed, &grid));
    let room_at = |frame: usize| match &moves {
        Some(m) if frame >= m.frame => &m.after,
        _ => &room,
    };
    let k = scannet_intrinsics(w, h);

    let mut grid_file = GridFile::new(&grid, &Pose::IDENTITY, "embodiedscan-80", opts.frames);
    grid_file.generator = Some(json!({
        "name": GENERATOR_NAME,
        "version": env!("CARGO_PKG_VERSION"),
        "seed": opts.seed,
        "frames": opts.frames,
        "width": w,
        "height": h,
        "seg_noise": short(opts.seg_noise),
        "pose_noise": opts.pose_noise.map(|(m, d)| json!({ "metres": short(m), "degrees": short(d) })),
        "room": {
            "inner_min": room.inner_min.map(short),
            "inner_max": room.inner_max.map(short),
            "floor_z": short(room.floor_z),
            "objects": room.furniture().count(),
        },
    }));
    if let (Some(m), Some(g)) = (&moves, grid_file.generator.as_mut()) {
        g["moves"] = json!(opts.moves);
        g["move_frame"] = json!(m.frame);
        g["moved"] = json!(m.moves.len());
    }
    // First, so that an interrupted run leaves a folder a rerun may overwrite.
    grid_file.write(&out.join("gt/grid.json"))?;
    let intrinsic = matrix_text(&intrinsic_matrix(w, h));
    let identity = matrix_text(&Pose::IDENTITY.0);
    for (name, text) in [("intrinsic_depth.txt", &intrinsic), ("intrinsic_color.txt", &intrinsic), ("extrinsic_depth.txt", &identity), ("extrinsic_color.txt", &identity)] {
        write_bytes(&out.join("intrinsic").join(name), text.as_bytes())?;
    }

    let done = AtomicUsize::new(0);
    let frames: Vec<(Vec<bool>, u64, u64)> = (0..opts.frames)
        .into_par_iter()
        .map(|i| {
            let f = i as u64;
            let (pose, room) = (&poses[i], room_at(i));
            let r = render(room, pose, &k, w, h);
            let path = |dir: &str, ext: &str| -> PathBuf { out.join(dir).join(format!("{i}.{ext}")) };
            jpeg(&path("color", "jpg"), w, h, &colour(&r, opts.seed, f))?;
            png16(&path("depth", "png"), w, h, &depth_to_millimetres(&kinect_depth(&r, opts.seed, f)))?;
            png16(&path("label-filt", "png"), w, h, &r.labels)?;
            let pred = segmentation(&r, room, opts.seg_noise, opts.seed, f);
            png16(&path("label-pred", "png"), w, h, &pred)?;
            write_bytes(&path("pose", "txt"), matrix_text(&written_pose(pose, opts.pose_noise, opts.seed, f).0).as_bytes())?;
            let labelled = r.labels.iter().filter(|&&l| l != 0).count() as u64;
            let wrong = r.labels.iter().zip(&pred).filter(|(t, p)| t != p).count() as u64;
            let visible = visibility(&r, pose, &k, &grid);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, opts.frames);
            Ok((visible, wrong, labelled))
        })
        .collect::<Result<_>>()?;

    // gt/occupancy.npy is the room at the end of the walk, what a final map should show.
    let dense = occupancy_dense(room_at(opts.frames), &grid);
    let rows = write_occupancy(&out.join("gt/occupancy.npy"), &grid, &dense)?;
    if let Some(m) = &moves {
        let before = occupancy_dense(&room, &grid);
        write_occupancy(&out.join("gt/occupancy_before.npy"), &grid, &before)?;
        let record = m.record(VoxelChanges::between(&before, &dense));
        let text = serde_json::to_string_pretty(&record).expect("a JSON value serialises") + "\n";
        write_bytes(&out.join("gt/moves.json"), text.as_bytes())?;
    }
    let dims = grid.dims.map(|d| d as u64);
    let masks: Vec<bool> = frames.iter().flat_map(|f| f.0.iter().copied()).collect();
    write_npy(&out.join("gt/visible_occupancy.npy"), &[opts.frames as u64, dims[0], dims[1], dims[2]], &masks)?;

    let mut classes: Vec<u32> = rows.iter().map(|r| r[3] as u32).collect();
    classes.sort_unstable();
    classes.dedup();
    let (wrong, labelled) = frames.iter().fold((0, 0), |(w, l), f| (w + f.1, l + f.2));
    Ok(SceneInfo {
        frames: opts.frames,
        occupied_voxels: rows.len(),
        classes_present: classes,
        label_pixel_disagreement: if labelled == 0 { 0.0 } else { wrong as f64 / labelled as f64 },
        moved: moves.map_or(0, |m| m.moves.len()),
    })
}
