//! The TSDF a command integrates into, on the GPU or on the CPU twins, behind one enum:
//! the backend switch of `tsdf`, `export-volume` and `bench tsdf` is here and nowhere
//! else. Also the brick file (`brick_coords.npy`, `tsdf.npy`, `weight.npy`,
//! `color.npy`) and the dense grid the allocated bricks span.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use memocc_core::bricks::{unpack_color, BrickIndex, TsdfLayers, BRICK_VOXELS};
use memocc_core::tsdf::{FrameStats, Mesh, TsdfConfig, TsdfVolume};
use memocc_core::{Frame, GridSpec, Pose};
use memocc_io::npy::write_npy;

/// A TSDF + colour volume on sparse bricks.
pub enum Tsdf {
    Cpu(TsdfVolume),
    Gpu { tsdf: Box<memocc_gpu::GpuTsdf>, adapter: String },
}

impl Tsdf {
    /// `--backend`: "gpu" insists on an adapter, "cpu" uses the twins, None tries the
    /// GPU and falls back to the CPU with a notice.
    pub fn open(choice: Option<&str>, config: TsdfConfig) -> Result<Tsdf> {
        config.validate()?;
        let gpu = |ctx: memocc_gpu::Context| -> Result<Tsdf> {
            let adapter = ctx.describe();
            Ok(Tsdf::Gpu { tsdf: Box::new(memocc_gpu::GpuTsdf::new(&ctx, config.clone())?), adapter })
        };
        match choice {
            Some("cpu") => Ok(Tsdf::Cpu(TsdfVolume::new(config)?)),
            Some("gpu") => gpu(memocc_gpu::Context::headless()?),
            Some(other) => bail!("--backend {other}: expected gpu or cpu"),
            None => match memocc_gpu::Context::headless() {
                Ok(ctx) => gpu(ctx),
                Err(e) => {
                    eprintln!("notice: {e}; integrating on the CPU twins instead (same results, slower)");
                    Ok(Tsdf::Cpu(TsdfVolume::new(config)?))
                }
            },
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Tsdf::Cpu(_) => "cpu: the CPU twins".into(),
            Tsdf::Gpu { adapter, .. } => format!("gpu: {adapter}"),
        }
    }

    pub fn config(&self) -> &TsdfConfig {
        match self {
            Tsdf::Cpu(v) => &v.config,
            Tsdf::Gpu { tsdf, .. } => tsdf.config(),
        }
    }

    /// Integrate `frame`, given the frame of the next call when there is one: the GPU
    /// volume uploads it while its GPU works on this one (`GpuTsdf::integrate_before`).
    pub fn integrate_before(&mut self, frame: &Frame, next: Option<&Frame>, scene_from_world: &Pose) -> Result<FrameStats> {
        match (self, next) {
            (Tsdf::Cpu(v), _) => Ok(v.integrate(frame, scene_from_world)?),
            (Tsdf::Gpu { tsdf, .. }, Some(next)) => Ok(tsdf.integrate_before(frame, next, scene_from_world)?),
            (Tsdf::Gpu { tsdf, .. }, None) => Ok(tsdf.integrate(frame, scene_from_world)?),
        }
    }

    pub fn mesh(&mut self) -> Result<Mesh> {
        match self {
            Tsdf::Cpu(v) => Ok(v.mesh()),
            Tsdf::Gpu { tsdf, .. } => Ok(tsdf.mesh()?),
        }
    }

    pub fn bricks(&self) -> u32 {
        match self {
            Tsdf::Cpu(v) => v.bricks(),
            Tsdf::Gpu { tsdf, .. } => tsdf.bricks(),
        }
    }

    pub fn bytes_per_voxel(&self) -> f64 {
        match self {
            Tsdf::Cpu(v) => v.bytes_per_voxel(),
            Tsdf::Gpu { tsdf, .. } => tsdf.bytes_per_voxel(),
        }
    }

    /// Every allocated brick's voxels, bricks in coordinate order (the GPU and the twins
    /// hand out slots in different orders; files should not depend on it).
    pub fn read_bricks(&mut self) -> Result<Bricks> {
        match self {
            Tsdf::Cpu(v) => Ok(Bricks::new(v.config.voxel, &v.index, &v.layers)),
            Tsdf::Gpu { tsdf, .. } => Ok(Bricks::new(tsdf.config().voxel, &tsdf.read_index()?, &tsdf.read_layers()?)),
        }
    }
}

/// Milliseconds of one frame's passes (`bench tsdf`).
#[derive(Clone, Copy, Debug, Default)]
pub struct PassTimes {
    pub allocate: Duration,
    pub integrate: Duration,
    /// The whole call: checks, uploads or packing, both passes, growth.
    pub total: Duration,
}

impl Tsdf {
    /// `integrate` with each pass timed on its own.
    pub fn integrate_timed(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<(FrameStats, PassTimes)> {
        match self {
            Tsdf::Cpu(v) => {
                let start = Instant::now();
                let (stats, t) = v.integrate_profiled(frame, scene_from_world)?;
                Ok((stats, PassTimes { allocate: t.allocate, integrate: t.integrate, total: start.elapsed() }))
            }
            Tsdf::Gpu { tsdf, .. } => {
                // GPU time of each pass from timestamps; the total is the wall time of
                // the call, which waits for the frame (and here for the timestamps).
                let start = Instant::now();
                let (stats, t) = tsdf.integrate_profiled(frame, scene_from_world)?;
                Ok((stats, PassTimes { allocate: t.allocate, integrate: t.integrate, total: start.elapsed() }))
            }
        }
    }
}

/// Allocated bricks, compacted: brick `i` is `coords[i]`, its voxel `l` (x-major local
/// order, `(lx * 8 + ly) * 8 + lz`) is entry `i * 512 + l` of each layer.
/// Positions assume the lattice at the scene origin (`TsdfConfig::lattice_origin` 0, as
/// `memocc tsdf` and `export-volume` integrate).
pub struct Bricks {
    pub voxel: f32,
    pub coords: Vec<[i32; 3]>,
    /// In units of the truncation, [-1, 1], positive in front of the surface.
    pub tsdf: Vec<f32>,
    /// Observations, 0 = never observed.
    pub weight: Vec<f32>,
    /// `memocc_core::bricks::TsdfLayers::color` words: mean R, G, B and the colour's count.
    pub color: Vec<u32>,
}

impl Bricks {
    /// From an index and its layers (slot-major, at least the allocated slots).
    pub fn new(voxel: f32, index: &BrickIndex, layers: &TsdfLayers) -> Bricks {
        let mut slots: Vec<(usize, [i32; 3])> = (0..index.allocated() as usize).map(|s| (s, [index.coords[s][0], index.coords[s][1], index.coords[s][2]])).collect();
        slots.sort_by_key(|&(_, c)| c);
        let n = slots.len() * BRICK_VOXELS;
        let mut out = Bricks { voxel, coords: Vec::new(), tsdf: Vec::with_capacity(n), weight: Vec::with_capacity(n), color: Vec::with_capacity(n) };
        for (slot, c) in slots {
            let r = slot * BRICK_VOXELS..(slot + 1) * BRICK_VOXELS;
            out.coords.push(c);
            out.tsdf.extend_from_slice(&layers.tsdf[r.clone()]);
            out.weight.extend_from_slice(&layers.weight[r.clone()]);
            out.color.extend_from_slice(&layers.color[r]);
        }
        out
    }

    /// The dense grid over the bounding box of the bricks at the TSDF's voxel size: its
    /// voxel (i, j, k) is the TSDF's voxel (8 * bmin + (i, j, k)), centres coinciding.
    pub fn grid(&self) -> Option<GridSpec> {
        let first = *self.coords.first()?;
        let (mut lo, mut hi) = (first, first);
        for c in &self.coords {
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        let edge = 8.0 * self.voxel;
        Some(GridSpec {
            min: [0, 1, 2].map(|a| lo[a] as f32 * edge),
            voxel: self.voxel,
            dims: [0, 1, 2].map(|a| 8 * (hi[a] - lo[a] + 1) as u32),
        })
    }

    /// `brick_coords.npy` (B, 3) int32, `tsdf.npy` and `weight.npy` (B, 8, 8, 8) f32,
    /// `color.npy` (B, 8, 8, 8, 3) u8 (0 where no colour was seen).
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>> {
        let b = self.coords.len() as u64;
        let paths: Vec<PathBuf> = ["brick_coords.npy", "tsdf.npy", "weight.npy", "color.npy"].iter().map(|f| out.join(f)).collect();
        let coords: Vec<i32> = self.coords.iter().flatten().copied().collect();
        write_npy(&paths[0], &[b, 3], &coords)?;
        write_npy(&paths[1], &[b, 8, 8, 8], &self.tsdf)?;
        write_npy(&paths[2], &[b, 8, 8, 8], &self.weight)?;
        let rgb: Vec<u8> = self.color.iter().flat_map(|&c| unpack_color(c).0).collect();
        write_npy(&paths[3], &[b, 8, 8, 8, 3], &rgb)?;
        Ok(paths)
    }

    /// Mean colour per voxel of `grid` (R, G, B planes in 0..1, channel-major), 0 where
    /// the TSDF saw no colour or has no brick.
    pub fn dense_colour(&self, grid: &GridSpec) -> Vec<f32> {
        let n = grid.voxel_count();
        let mut out = vec![0.0f32; 3 * n];
        let origin = [0, 1, 2].map(|a| (grid.min[a] / self.voxel).round() as i64);
        for (i, c) in self.coords.iter().enumerate() {
            for l in 0..BRICK_VOXELS {
                let (rgb, seen) = unpack_color(self.color[i * BRICK_VOXELS + l]);
                if seen == 0 {
                    continue;
                }
                let local = memocc_core::bricks::local_coords(l);
                let v = [0, 1, 2].map(|a| 8 * c[a] as i64 + local[a] as i64 - origin[a]);
                if (0..3).any(|a| v[a] < 0 || v[a] >= grid.dims[a] as i64) {
                    continue;
                }
                let at = grid.voxel_index(v[0] as u32, v[1] as u32, v[2] as u32);
                for ch in 0..3 {
                    out[ch * n + at] = rgb[ch] as f32 / 255.0;
                }
            }
        }
        out
    }
}

/// O of the seed volume: 1 where the mesh surface passes through a voxel. Each triangle
/// is sampled on a barycentric lattice no coarser than a third of a voxel (so no voxel
/// a triangle crosses is missed by more than a sliver), and the voxel of every sample is
/// marked.
pub fn mesh_occupancy(mesh: &Mesh, grid: &GridSpec) -> Vec<f32> {
    let mut out = vec![0.0f32; grid.voxel_count()];
    let spacing = grid.voxel / 3.0;
    let dist = |a: [f32; 3], b: [f32; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
        let longest = dist(a, b).max(dist(b, c)).max(dist(c, a));
        let steps = ((longest / spacing).ceil() as usize).clamp(1, 4096);
        for i in 0..=steps {
            for j in 0..=steps - i {
                let (u, v) = (i as f32 / steps as f32, j as f32 / steps as f32);
                let p = [0, 1, 2].map(|k| a[k] + u * (b[k] - a[k]) + v * (c[k] - a[k]));
                if let Some(cell) = grid.voxel_of_point(p) {
                    out[grid.voxel_index(cell[0], cell[1], cell[2])] = 1.0;
                }
            }
        }
    }
    out
}
