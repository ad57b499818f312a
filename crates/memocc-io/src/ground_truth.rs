//! EmbodiedScan-style ground truth, from a scene folder (`gt/occupancy.npy`,
//! `gt/visible_occupancy.npy`, `gt/grid.json`) or from an `occupancy.npy` file with its
//! siblings; grids without a `grid.json` are the EmbodiedScan preset. A scene whose
//! objects move (`memocc synth --moves`) also has `occupancy_before.npy` and `moves.json`:
//! `occupancy.npy` is then the final state, the one a map is scored against at the end.

use std::path::{Path, PathBuf};

use memocc_core::metrics::dense_ground_truth;
use memocc_core::GridSpec;

use crate::grid_file::GridFile;
use crate::npy::read_npy;
use crate::{Error, Result};

pub struct GroundTruth {
    pub grid: GridSpec,
    /// Dense labels, no mask: 0 empty, 1..=K classes.
    pub dense: Vec<u8>,
    /// One visibility mask per image (T x N), when given.
    pub masks: Option<Vec<bool>>,
    /// Moved objects: the frame from which `dense` holds, and the dense labels before it.
    pub before: Option<(usize, Vec<u8>)>,
    pub source: PathBuf,
}

/// `occupancy.npy` rows `(ix, iy, iz, label)` as dense labels.
fn dense_rows(path: &Path, grid: &GridSpec) -> Result<Vec<u8>> {
    let (shape, rows): (_, Vec<i64>) = read_npy(path)?;
    if shape.len() != 2 || shape[1] != 4 {
        return Err(Error::invalid(path, format!("expected shape (N, 4), found {shape:?}")));
    }
    let rows: Vec<[i64; 4]> = rows.chunks_exact(4).map(|r| [r[0], r[1], r[2], r[3]]).collect();
    dense_ground_truth(grid.dims, &rows, None).map_err(|e| Error::invalid(path, e.to_string()))
}

/// The move frame of `moves.json` and the state before it, when the scene has them.
fn read_before(dir: &Path, grid: &GridSpec) -> Result<Option<(usize, Vec<u8>)>> {
    let (moves, before) = (dir.join("moves.json"), dir.join("occupancy_before.npy"));
    if !moves.exists() {
        return Ok(None);
    }
    let text = std::fs::read(&moves).map_err(|e| Error::invalid(&moves, e.to_string()))?;
    let json: serde_json::Value = serde_json::from_slice(&text).map_err(|e| Error::invalid(&moves, format!("not JSON: {e}")))?;
    let frame = json["move_frame"].as_u64().ok_or_else(|| Error::invalid(&moves, "no move_frame"))? as usize;
    Ok(Some((frame, dense_rows(&before, grid)?)))
}

impl GroundTruth {
    /// `path`: a scene folder with `gt/`, or an `occupancy.npy`.
    pub fn read(path: &Path) -> Result<GroundTruth> {
        let rows_path = if path.is_dir() { path.join("gt/occupancy.npy") } else { path.to_path_buf() };
        let dir = rows_path.parent().unwrap_or(Path::new("."));
        let grid_path = dir.join("grid.json");
        let grid = if grid_path.exists() { GridFile::read(&grid_path)?.grid() } else { GridSpec::EMBODIEDSCAN };
        let dense = dense_rows(&rows_path, &grid)?;
        let before = read_before(dir, &grid)?;
        let masks_path = dir.join("visible_occupancy.npy");
        let masks = if masks_path.exists() {
            let (shape, masks): (_, Vec<bool>) = read_npy(&masks_path)?;
            let dims = grid.dims.map(|d| d as u64);
            let fits = (shape.len() == 4 && shape[1..] == dims) || (shape.len() == 3 && shape[..] == dims);
            if !fits {
                return Err(Error::invalid(&masks_path, format!("masks of shape {shape:?} do not fit the grid {:?}", grid.dims)));
            }
            Some(masks)
        } else {
            None
        };
        Ok(GroundTruth { grid, dense, masks, before, source: rows_path })
    }

    /// The truth at the first frame: the state before the moves, or the one state.
    pub fn initial(&self) -> &[u8] {
        self.before.as_ref().map_or(&self.dense, |b| &b.1)
    }

    /// The frame from which `dense` holds, when objects move.
    pub fn move_frame(&self) -> Option<usize> {
        self.before.as_ref().map(|b| b.0)
    }

    /// The voxels whose truth the moves changed that a frame from the move on sees:
    /// where a map has to forget (vacated) or learn (newly occupied, relabelled).
    pub fn moved(&self) -> Option<Vec<bool>> {
        let (frame, before) = self.before.as_ref()?;
        let n = self.dense.len();
        let seen_after = |i: usize| self.masks.as_ref().is_none_or(|m| (*frame..m.len() / n).any(|t| m[t * n + i]));
        Some((0..n).map(|i| before[i] != self.dense[i] && seen_after(i)).collect())
    }

    pub fn frames(&self) -> usize {
        self.masks.as_ref().map_or(0, |m| m.len() / self.dense.len())
    }

    /// The mask of image `t`.
    pub fn mask(&self, t: usize) -> Option<&[bool]> {
        let n = self.dense.len();
        self.masks.as_ref().and_then(|m| m.get(t * n..(t + 1) * n))
    }

    /// Dense labels, 255 outside the union of the masks of `frames` (all when None); no
    /// masks: everything is evaluated.
    pub fn masked(&self, frames: Option<&[usize]>) -> Vec<u8> {
        let Some(masks) = &self.masks else { return self.dense.clone() };
        let n = self.dense.len();
        let all: Vec<usize> = (0..masks.len() / n).collect();
        let mut visible = vec![false; n];
        for &t in frames.unwrap_or(&all) {
            if let Some(mask) = masks.get(t * n..(t + 1) * n) {
                for (v, &m) in visible.iter_mut().zip(mask) {
                    *v |= m;
                }
            }
        }
        self.dense.iter().zip(&visible).map(|(&d, &v)| if v { d } else { memocc_core::metrics::IGNORED }).collect()
    }
}

/// Dense labels of a scene folder's grid, 255 outside the union of the frames' masks.
pub fn scene_ground_truth(scene: &Path, grid: &GridFile) -> Result<Vec<u8>> {
    let truth = GroundTruth::read(scene)?;
    if truth.grid != grid.grid() {
        return Err(Error::invalid(&truth.source, "the ground truth's grid differs from the scene's grid.json"));
    }
    Ok(truth.masked(None))
}
