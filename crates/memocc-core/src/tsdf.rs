//! The geometry layer's host side (docs/ARCHITECTURE.md section 4b): the configuration, the per-frame
//! uniform [`TsdfParams`] every TSDF pass reads, the [`Mesh`] marching cubes produces,
//! and [`TsdfVolume`], which drives the CPU twins frame by frame the way the GPU engine
//! drives the shaders: allocate, grow and retry on overflow, integrate, extract.
//!
//! Choices, as Open3D's VoxelBlockGrid and nvblox make them unless said otherwise:
//! bricks of 8^3 voxels; truncation in metres (the seed pipeline's 5 cm at 4.8 cm voxels,
//! not Open3D's "4 voxels"); unit weight per observation capped at 255; colour a running
//! mean with its own count; depth beyond `depth_max` (5 m) invalid; voxels closer than
//! `depth_min` (0.1 m) to the camera not integrated.
//!
//! Allocation samples the depth image with a stride (`alloc_stride`, default 4, Open3D's
//! choice: its `VoxelBlockGrid::compute_unique_block_coordinates` touches blocks from
//! every 4th pixel in each direction, 1/16 of the pixels). Neighbouring pixels' bands
//! cross nearly the same bricks, so this misses only bricks at depth edges and thin
//! structures (on 7-Scenes redkitchen at the seed settings well under 0.1% of the depth
//! points lie outside an allocated brick, see crates/memocc-core/tests/tsdf.rs); a missed
//! brick is allocated by a later frame that samples it. Stride 1 walks every pixel and
//! allocates every brick of every band point (exact).

use bytemuck::{Pod, Zeroable};

use crate::bricks::{BrickIndex, TsdfLayers, BRICK_VOXELS, FLAG_OUT_OF_RANGE, FLAG_POOL_FULL, FLAG_TABLE_FULL};
use crate::cpu::{marching_cubes, tsdf_allocate, tsdf_integrate};
use crate::snapshot::{Array, Snapshot};
use crate::{Error, Frame, Pose, Result};

/// What the geometry layer is asked to do.
#[derive(Clone, Debug, PartialEq)]
pub struct TsdfConfig {
    /// Voxel edge, metres (`--voxel`, default 0.048).
    pub voxel: f32,
    /// Truncation, metres (`--trunc`, default 0.05).
    pub trunc: f32,
    pub depth_min: f32,
    /// `--depth-max`, default 5 m.
    pub depth_max: f32,
    /// Observation cap of the weights (default 255).
    pub weight_max: f32,
    /// Initial hash-table entries and pool bricks; both grow on demand.
    pub table_capacity: u32,
    pub pool_capacity: u32,
    /// The brick keys are relative to (keys reach +-511 bricks from it).
    pub origin_brick: [i32; 3],
    /// Scene-frame corner of TSDF voxel (0, 0, 0): voxel `i` spans `lattice_origin + i *
    /// voxel ..` per axis. 0 as Open3D and nvblox; the mapper puts it on its semantic
    /// grid's corner (`MapperConfig::tsdf_config`), so that a semantic voxel a whole
    /// number of TSDF voxels wide holds whole TSDF voxels and none straddles its faces.
    pub lattice_origin: [f32; 3],
    /// Allocation reads every `alloc_stride`-th depth pixel in x and y (`--alloc-stride`,
    /// default 4 as Open3D; 1 = every pixel, every band point's brick allocated).
    pub alloc_stride: u32,
}

impl Default for TsdfConfig {
    fn default() -> Self {
        TsdfConfig {
            voxel: 0.048,
            trunc: 0.05,
            depth_min: 0.1,
            depth_max: 5.0,
            weight_max: 255.0,
            table_capacity: 1 << 12,
            pool_capacity: 1 << 10,
            origin_brick: [0, 0, 0],
            lattice_origin: [0.0; 3],
            alloc_stride: 4,
        }
    }
}

impl TsdfConfig {
    /// Refuse settings that cannot give a surface: voxels outside 1 mm..1 m, a
    /// truncation shorter than a voxel (the two voxels around a surface would not both
    /// fall inside the band, and the mesh gets holes) or longer than 2 m, an empty depth
    /// range, a weight cap below 1.
    pub fn validate(&self) -> Result<()> {
        if !(self.voxel >= 0.001 && self.voxel <= 1.0) {
            return Err(Error::Config(format!("--voxel {} m is outside 0.001..1 m", self.voxel)));
        }
        if !(self.trunc >= self.voxel && self.trunc <= 2.0) {
            return Err(Error::Config(format!(
                "--trunc {} m must lie between one voxel ({} m) and 2 m",
                self.trunc, self.voxel
            )));
        }
        if !(self.depth_min >= 0.0 && self.depth_max > self.depth_min && self.depth_max.is_finite()) {
            return Err(Error::Config(format!("depth range [{}, {}] m is empty", self.depth_min, self.depth_max)));
        }
        if !(self.weight_max >= 1.0 && self.weight_max.is_finite()) {
            return Err(Error::Config(format!("weight cap {} must be at least 1", self.weight_max)));
        }
        if !self.lattice_origin.iter().all(|c| c.is_finite()) {
            return Err(Error::Config(format!("the TSDF lattice origin {:?} is not finite", self.lattice_origin)));
        }
        if !(1..=64).contains(&self.alloc_stride) {
            return Err(Error::Config(format!("--alloc-stride {} is outside 1..64", self.alloc_stride)));
        }
        Ok(())
    }
}

/// The per-frame uniform of the TSDF passes (`struct TsdfParams` in the shaders' prelude:
/// change both together). Every field is a 16-byte row so std140 and std430 agree.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TsdfParams {
    /// voxel, 1 / voxel, brick edge (8 voxel), 1 / brick edge.
    pub voxel: [f32; 4],
    /// truncation (m), depth_min, depth_max, weight cap.
    pub tsdf: [f32; 4],
    /// fx, fy, cx, cy of the depth image.
    pub depth_intrinsics: [f32; 4],
    /// fx, fy, cx, cy of the colour image.
    pub color_intrinsics: [f32; 4],
    /// Rows of `T_cs`, scene to depth camera (integration).
    pub camera_from_scene: [[f32; 4]; 3],
    /// Rows of `T_sc`, depth camera to scene (allocation).
    pub scene_from_camera: [[f32; 4]; 3],
    /// Rows of the depth-to-colour camera extrinsics (identity for registered frames).
    pub color_from_depth: [[f32; 4]; 3],
    /// depth width, depth height, colour width, colour height (0 x 0: no colour).
    pub image: [u32; 4],
    /// hash capacity (a power of two), pool capacity (bricks), frame stamp, max probes.
    pub table: [u32; 4],
    /// origin brick x, y, z; the tag of the GPU allocation's filter (the stamp mod
    /// 65,535, plus 1: tsdf_allocate.wgsl's `recent_bricks`).
    pub origin: [i32; 4],
    /// Allocation sampling: stride (pixels), samples per row `ceil(width / stride)`,
    /// sample rows `ceil(height / stride)`; then 1 where colour is registered to depth
    /// (identity extrinsics, the same intrinsics and image size: integration reads the
    /// colour at the depth pixel, which is exactly what the general projection gives).
    pub sampling: [u32; 4],
    /// xyz: `TsdfConfig::lattice_origin`; w unused.
    pub lattice: [f32; 4],
}

impl TsdfParams {
    /// The uniform for `frame` over `index`. `stamp` must differ from every earlier
    /// allocation's (it dedupes the active list).
    pub fn new(config: &TsdfConfig, index: &BrickIndex, frame: &Frame, scene_from_world: &Pose, stamp: u32) -> TsdfParams {
        let scene_from_camera = scene_from_world.mul(&frame.camera_to_world);
        let camera_from_scene = scene_from_camera.rigid_inverse();
        let k = &frame.intrinsics;
        let (color_k, cw, ch) = match &frame.color {
            Some(c) => (c.intrinsics, c.width, c.height),
            None => (frame.intrinsics, 0, 0),
        };
        let brick = 8.0 * config.voxel;
        let stride = config.alloc_stride.max(1);
        let color_from_depth = frame.color.as_ref().map_or(Pose::IDENTITY, |c| c.color_from_depth).rows_f32();
        let registered = frame.color.as_ref().is_some_and(|c| {
            let same_k = [c.intrinsics.fx, c.intrinsics.fy, c.intrinsics.cx, c.intrinsics.cy].map(f32::to_bits) == [k.fx, k.fy, k.cx, k.cy].map(f32::to_bits);
            same_k && (c.width, c.height) == (frame.width, frame.height) && color_from_depth == Pose::IDENTITY.rows_f32()
        });
        TsdfParams {
            voxel: [config.voxel, 1.0 / config.voxel, brick, 1.0 / brick],
            tsdf: [config.trunc, config.depth_min, config.depth_max, config.weight_max],
            depth_intrinsics: [k.fx, k.fy, k.cx, k.cy],
            color_intrinsics: [color_k.fx, color_k.fy, color_k.cx, color_k.cy],
            camera_from_scene: camera_from_scene.rows_f32(),
            scene_from_camera: scene_from_camera.rows_f32(),
            color_from_depth,
            image: [frame.width, frame.height, cw, ch],
            table: [index.capacity(), index.pool_capacity, stamp, crate::bricks::MAX_PROBES],
            origin: [index.origin[0], index.origin[1], index.origin[2], (stamp % 65535 + 1) as i32],
            sampling: [stride, frame.width.div_ceil(stride), frame.height.div_ceil(stride), registered as u32],
            lattice: lattice(config),
        }
    }

    /// Only the fields marching cubes reads (voxel sizes, table, origin).
    pub fn for_mesh(config: &TsdfConfig, index: &BrickIndex) -> TsdfParams {
        let brick = 8.0 * config.voxel;
        TsdfParams {
            voxel: [config.voxel, 1.0 / config.voxel, brick, 1.0 / brick],
            tsdf: [config.trunc, config.depth_min, config.depth_max, config.weight_max],
            table: [index.capacity(), index.pool_capacity, 0, crate::bricks::MAX_PROBES],
            origin: [index.origin[0], index.origin[1], index.origin[2], 0],
            lattice: lattice(config),
            ..TsdfParams::default()
        }
    }

    /// Scene-frame corner of brick `b` (brick coordinates).
    pub fn brick_corner(&self, b: [i32; 4]) -> [f32; 3] {
        std::array::from_fn(|a| self.lattice[a] + b[a] as f32 * self.voxel[2])
    }
}

fn lattice(config: &TsdfConfig) -> [f32; 4] {
    let [x, y, z] = config.lattice_origin;
    [x, y, z, 0.0]
}

/// A triangle mesh in the scene frame: per-vertex position, unit normal (toward free
/// space) and colour; triangles counter-clockwise seen from free space.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// The same mesh in an order that depends only on its contents: vertices sorted by
    /// position (then normal, then colour, bit patterns), each triangle turned (keeping
    /// its winding) to start at its lowest vertex, triangles sorted. The GPU hands out
    /// brick slots in the order its threads arrive, so its vertex order differs from
    /// run to run; `mesh.ply` is written in this order, the same file every run.
    pub fn canonical(&self) -> Mesh {
        let bits = |v: &[f32; 3]| v.map(f32::to_bits);
        let mut order: Vec<u32> = (0..self.positions.len() as u32).collect();
        order.sort_by_key(|&i| {
            let i = i as usize;
            (bits(&self.positions[i]), bits(&self.normals[i]), self.colors[i])
        });
        let mut new_index = vec![0u32; order.len()];
        for (new, &old) in order.iter().enumerate() {
            new_index[old as usize] = new as u32;
        }
        let mut triangles: Vec<[u32; 3]> = self
            .triangles
            .iter()
            .map(|t| {
                let t = t.map(|i| new_index[i as usize]);
                let first = (0..3).min_by_key(|&k| t[k]).expect("three corners");
                [t[first], t[(first + 1) % 3], t[(first + 2) % 3]]
            })
            .collect();
        triangles.sort_unstable();
        let pick = |i: &u32| *i as usize;
        Mesh {
            positions: order.iter().map(|i| self.positions[pick(i)]).collect(),
            normals: order.iter().map(|i| self.normals[pick(i)]).collect(),
            colors: order.iter().map(|i| self.colors[pick(i)]).collect(),
            triangles,
        }
    }
}

/// What integrating one frame did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Bricks the frame touched (its active list).
    pub active_bricks: usize,
    /// Bricks allocated for the first time by this frame.
    pub new_bricks: u32,
    /// Allocation reruns after the hash table grew.
    pub table_growths: u32,
    /// Pool reallocations.
    pub pool_growths: u32,
}

/// Time of one frame's passes: GPU timestamps (`memocc_gpu::GpuTsdf`, summed over
/// reruns) or the host clock (`TsdfVolume`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TsdfTiming {
    pub allocate: std::time::Duration,
    pub integrate: std::time::Duration,
}

/// A TSDF + colour volume on sparse bricks, driven through the CPU twins.
#[derive(Clone, Debug)]
pub struct TsdfVolume {
    pub config: TsdfConfig,
    pub index: BrickIndex,
    pub layers: TsdfLayers,
    /// The table entries of the bricks the last frame touched (its active list).
    pub last_active: Vec<u32>,
    /// Allocation passes run so far (the stamp of the next one is this + 1).
    passes: u32,
}

impl TsdfVolume {
    pub fn new(config: TsdfConfig) -> Result<TsdfVolume> {
        config.validate()?;
        let index = BrickIndex::new(config.origin_brick, config.table_capacity, config.pool_capacity)?;
        let layers = TsdfLayers::new(index.pool_capacity);
        Ok(TsdfVolume { config, index, layers, last_active: Vec::new(), passes: 0 })
    }

    /// Allocate and integrate one frame. A frame that must not be fused (lost tracking,
    /// buffers of the wrong size) or that reaches beyond the key range is refused with
    /// an error and leaves the TSDF untouched (bricks it allocated before the refusal
    /// stay allocated and unobserved). Table and pool grow as needed: nothing is dropped.
    pub fn integrate(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<FrameStats> {
        self.integrate_profiled(frame, scene_from_world).map(|(stats, _)| stats)
    }

    /// `integrate`, with the host time of allocation (reruns included) and integration.
    pub fn integrate_profiled(&mut self, frame: &Frame, scene_from_world: &Pose) -> Result<(FrameStats, TsdfTiming)> {
        frame.validate(crate::LiftMode::Depth)?;
        let color = match &frame.color {
            Some(c) => {
                if c.rgb.len() != c.width as usize * c.height as usize * 3 {
                    return Err(Error::InvalidFrame(format!("colour has {} bytes for {}x{} RGB", c.rgb.len(), c.width, c.height)));
                }
                tsdf_integrate::pack_rgb(&c.rgb)
            }
            None => Vec::new(),
        };
        // Raw depth: the twins test `0 < d <= depth_max` themselves, as the shaders do.
        let zeros;
        let depth: &[f32] = match &frame.depth {
            Some(d) => d,
            None => {
                zeros = vec![0.0; frame.pixel_count()];
                &zeros
            }
        };
        let mut stats = FrameStats::default();
        let before = self.index.count;
        let allocate_start = std::time::Instant::now();
        self.index.keep_load_low()?;
        let (params, active) = loop {
            self.passes += 1;
            let params = TsdfParams::new(&self.config, &self.index, frame, scene_from_world, self.passes);
            let out = tsdf_allocate::tsdf_allocate(&params, depth, &mut self.index);
            if out.flags & FLAG_OUT_OF_RANGE != 0 {
                let b = out.out_of_range.unwrap_or_default();
                return Err(self.index.out_of_range(b, self.config.voxel));
            }
            if out.flags & FLAG_POOL_FULL != 0 {
                self.index.grow_pool(self.index.count)?;
                self.layers.grow(self.index.pool_capacity);
                stats.pool_growths += 1;
            }
            if out.flags & FLAG_TABLE_FULL != 0 {
                // Keys that found no entry are missing: grow and rerun (inserts are idempotent).
                self.index.grow_table(self.index.capacity() * 2)?;
                stats.table_growths += 1;
                continue;
            }
            // The pool may have grown: the uniform must carry the capacity integration sees.
            let params = TsdfParams::new(&self.config, &self.index, frame, scene_from_world, self.passes);
            break (params, out.active);
        };
        let allocate = allocate_start.elapsed();
        let integrate_start = std::time::Instant::now();
        let TsdfLayers { tsdf, weight, color: rgb_mean } = &mut self.layers;
        tsdf_integrate::tsdf_integrate(&params, depth, &color, &self.index.table, &self.index.coords, &active, tsdf, weight, rgb_mean);
        stats.active_bricks = active.len();
        stats.new_bricks = self.index.count - before;
        self.last_active = active;
        Ok((stats, TsdfTiming { allocate, integrate: integrate_start.elapsed() }))
    }

    /// Everything the next frame reads into `s`, under `tsdf.` (layers of the allocated
    /// bricks only: the rest of the pool is zero).
    pub fn snapshot(&self, s: &mut Snapshot) {
        let (index, voxels) = (&self.index, self.bricks() as usize * BRICK_VOXELS);
        s.put("tsdf.table", Array::U32(index.table.clone()));
        s.put("tsdf.stamps", Array::U32(index.stamps.clone()));
        s.put("tsdf.coords", Array::U32(bytemuck::cast_slice(&index.coords).to_vec()));
        s.put("tsdf.layers.tsdf", Array::F32(self.layers.tsdf[..voxels].to_vec()));
        s.put("tsdf.layers.weight", Array::F32(self.layers.weight[..voxels].to_vec()));
        s.put("tsdf.layers.color", Array::U32(self.layers.color[..voxels].to_vec()));
        s.put("tsdf.last_active", Array::U32(self.last_active.clone()));
        s.set("tsdf.count", index.count);
        s.set("tsdf.pool_capacity", index.pool_capacity);
        s.set("tsdf.passes", self.passes);
    }

    pub fn restore(&mut self, s: &mut Snapshot) -> Result<()> {
        let (count, pool): (u32, u32) = (s.get("tsdf.count")?, s.get("tsdf.pool_capacity")?);
        let table = s.take_u32("tsdf.table", None)?;
        let entries = table.len() / 2;
        if !entries.is_power_of_two() || table.len() % 2 != 0 || count > pool {
            return Err(Error::Checkpoint { origin: s.origin.clone(), problem: format!("TSDF table of {} words, {count} of {pool} slots: not a brick index", table.len()) });
        }
        let voxels = count as usize * BRICK_VOXELS;
        let coords = s.take_u32("tsdf.coords", Some(4 * pool as usize))?;
        self.index.stamps = s.take_u32("tsdf.stamps", Some(entries))?;
        self.index.coords = bytemuck::cast_slice(&coords).to_vec();
        self.index.table = table;
        self.index.count = count;
        self.index.pool_capacity = pool;
        self.layers = TsdfLayers::new(pool);
        self.layers.tsdf[..voxels].copy_from_slice(&s.take_f32("tsdf.layers.tsdf", Some(voxels))?);
        self.layers.weight[..voxels].copy_from_slice(&s.take_f32("tsdf.layers.weight", Some(voxels))?);
        self.layers.color[..voxels].copy_from_slice(&s.take_u32("tsdf.layers.color", Some(voxels))?);
        self.last_active = s.take_u32("tsdf.last_active", None)?;
        self.passes = s.get("tsdf.passes")?;
        Ok(())
    }

    /// Marching cubes over every allocated brick.
    pub fn mesh(&self) -> Mesh {
        let params = TsdfParams::for_mesh(&self.config, &self.index);
        marching_cubes::marching_cubes(&params, &self.index, &self.layers)
    }

    /// Bricks allocated.
    pub fn bricks(&self) -> u32 {
        self.index.allocated()
    }

    /// Bytes the index and layers would take on the GPU, per allocated voxel.
    pub fn bytes_per_voxel(&self) -> f64 {
        let voxels = self.index.allocated() as f64 * 512.0;
        let index = self.index.table.len() * 4 + self.index.stamps.len() * 4 + self.index.coords.len() * 16;
        let layers = self.index.pool_capacity as usize * 512 * TsdfLayers::BYTES_PER_VOXEL;
        (index + layers) as f64 / voxels.max(1.0)
    }
}
