//! `gt/grid.json`: the description of a scene folder's ground-truth grid. It says which
//! voxels `occupancy.npy` and `visible_occupancy.npy` index (docs/ARCHITECTURE.md section 3), how
//! the world frame of the poses maps to the z-up scene frame the grid lives in, which
//! label space the class ids belong to, and who generated the scene.
//!
//! Pretty JSON so that a person can read it; `format` and `version` so that a reader can
//! refuse a file it does not understand instead of misreading it.

use std::path::Path;

use memocc_core::{GridSpec, MapperConfig, Pose, Weights};
use serde::{Deserialize, Serialize};

use crate::atomic::write_bytes;
use crate::{Error, Result};

/// The value of `format` in every grid file.
pub const GRID_FORMAT: &str = "memocc-grid";
/// The version this code writes and the newest it reads.
pub const GRID_VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridFile {
    /// Always [`GRID_FORMAT`].
    pub format: String,
    pub version: u32,
    /// Scene-frame corner of voxel (0, 0, 0), metres.
    pub min: [f32; 3],
    /// Voxel edge, metres.
    pub voxel: f32,
    /// (nx, ny, nz); voxel order `index = (ix * ny + iy) * nz + iz`.
    pub dims: [u32; 3],
    /// World (pose) frame to scene (grid) frame, 4x4 row-major: `T_cs = (A * T_wc)^-1`.
    pub scene_from_world: [[f64; 4]; 4],
    /// The class ids' label space, e.g. `embodiedscan-80`.
    pub label_space: String,
    /// Frames in the scene folder (`visible_occupancy.npy` holds one mask per frame).
    pub frames: usize,
    /// Free-form description of whatever produced the folder (seed, options).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generator: Option<serde_json::Value>,
}

impl GridFile {
    pub fn new(grid: &GridSpec, scene_from_world: &Pose, label_space: &str, frames: usize) -> GridFile {
        GridFile {
            format: GRID_FORMAT.to_string(),
            version: GRID_VERSION,
            min: grid.min,
            voxel: grid.voxel,
            dims: grid.dims,
            scene_from_world: scene_from_world.0,
            label_space: label_space.to_string(),
            frames,
            generator: None,
        }
    }

    /// Read and check a grid file; every refusal names the file and the problem.
    pub fn read(path: &Path) -> Result<GridFile> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
        GridFile::parse(&text, path)
    }

    /// [`GridFile::read`] of text already read; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<GridFile> {
        let file: GridFile =
            serde_json::from_str(text).map_err(|e| Error::invalid(path, format!("not a readable grid file: {e}")))?;
        file.check().map_err(|problem| Error::invalid(path, problem))?;
        Ok(file)
    }

    /// Write atomically as pretty JSON (after the same checks `read` makes, so that a
    /// file this writes is always one it reads).
    pub fn write(&self, path: &Path) -> Result<()> {
        self.check().map_err(|problem| Error::invalid(path, problem))?;
        let mut text = serde_json::to_string_pretty(self).map_err(|e| Error::invalid(path, format!("cannot encode: {e}")))?;
        text.push('\n');
        write_bytes(path, text.as_bytes())
    }

    pub fn grid(&self) -> GridSpec {
        GridSpec { min: self.min, voxel: self.voxel, dims: self.dims }
    }

    pub fn scene_from_world(&self) -> Pose {
        Pose(self.scene_from_world)
    }

    /// The default mapper for this scene: its grid (so every default derived from the
    /// grid, such as the truncation, follows it) and its world-to-scene transform, which
    /// the poses need for the map to land on the truth.
    pub fn mapper_config(&self, classes: u32, weights: Weights) -> MapperConfig {
        MapperConfig { scene_from_world: self.scene_from_world(), ..MapperConfig::new(self.grid(), classes, weights) }
    }

    fn check(&self) -> std::result::Result<(), String> {
        if self.format != GRID_FORMAT {
            return Err(format!("format is {:?}, expected {GRID_FORMAT:?}", self.format));
        }
        if self.version == 0 || self.version > GRID_VERSION {
            return Err(format!("version {} is not one this build reads (1..={GRID_VERSION})", self.version));
        }
        if !(self.voxel.is_finite() && self.voxel > 0.0) {
            return Err(format!("voxel {} must be finite and positive", self.voxel));
        }
        if self.min.iter().any(|m| !m.is_finite()) {
            return Err(format!("min {:?} must be finite", self.min));
        }
        if self.dims.contains(&0) {
            return Err(format!("dims {:?}: every dimension must be at least 1", self.dims));
        }
        // Checked here, not by `GridSpec::validate` alone: its product of three u32
        // could wrap, and the dense truth and outputs are allocated from it.
        let voxels = self.dims.iter().try_fold(1u64, |n, &d| n.checked_mul(d as u64));
        if voxels.is_none_or(|n| n > GridSpec::MAX_DENSE_VOXELS as u64) {
            return Err(format!("dims {:?}: more voxels than the dense outputs hold (2^30)", self.dims));
        }
        if self.scene_from_world.iter().flatten().any(|v| !v.is_finite()) {
            return Err("scene_from_world has a non-finite entry".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("memocc-io-grid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn mapper_config_takes_grid_transform_and_grid_defaults() {
        let grid = GridSpec { min: [-1.0, -2.0, 0.0], voxel: 0.1, dims: [10, 20, 5] };
        let mut scene_from_world = Pose::IDENTITY;
        scene_from_world.0[0][3] = 1.5;
        let config = GridFile::new(&grid, &scene_from_world, "embodiedscan-80", 3).mapper_config(4, Weights::prior(6));
        assert_eq!((config.grid, config.scene_from_world, config.classes), (grid, scene_from_world, 4));
        assert_eq!(config.truncation, grid.half_diagonal());
    }

    #[test]
    fn round_trip_and_refusals() {
        let path = temp("grid.json");
        let mut file = GridFile::new(&GridSpec::EMBODIEDSCAN, &Pose::IDENTITY, "embodiedscan-80", 7);
        file.generator = Some(serde_json::json!({ "name": "test", "seed": 3 }));
        file.write(&path).unwrap();
        let back = GridFile::read(&path).unwrap();
        assert_eq!(back, file);
        assert_eq!(back.grid(), GridSpec::EMBODIEDSCAN);
        assert_eq!(back.scene_from_world(), Pose::IDENTITY);

        let text = std::fs::read_to_string(&path).unwrap();
        for (from, to, needle) in [
            ("\"memocc-grid\"", "\"other\"", "format"),
            ("\"version\": 1", "\"version\": 9", "version"),
            ("\"voxel\": 0.16", "\"voxel\": -0.16", "voxel"),
            ("\"voxel\": 0.16", "\"voxel\": 0.0", "voxel"),
            ("\"frames\": 7", "\"frames\": \"seven\"", "not a readable grid file"),
        ] {
            assert!(text.contains(from), "{from} not in {text}");
            std::fs::write(&path, text.replace(from, to)).unwrap();
            let err = GridFile::read(&path).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("grid.json"), "{err}");
        }
        std::fs::write(&path, text.replacen("40,", "0,", 1)).unwrap();
        assert!(GridFile::read(&path).unwrap_err().to_string().contains("dims"));
        std::fs::write(&path, "{ not json").unwrap();
        assert!(GridFile::read(&path).unwrap_err().to_string().contains("not a readable grid file"));
    }
}
