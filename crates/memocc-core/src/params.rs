//! The per-frame uniform every pass reads. `#[repr(C)]` and `Pod` so the GPU engine
//! uploads it as bytes; its WGSL twin is `struct Params` in shaders/prelude.wgsl:
//! change both together. All fields are 16-byte rows so std140/std430 agree.

use bytemuck::{Pod, Zeroable};

use crate::{Frame, LiftMode, MapperConfig, Pose};

/// Workgroup size of every 1-D pass (`WG` in prelude.wgsl; the build checks they agree).
pub const WORKGROUP_SIZE: u32 = 64;
/// Splat counters count in 1/256 of a point, so soft (probability) and signed
/// (feature) evidence fit the same u32 atomics (`HIT_UNIT` in prelude.wgsl).
pub const HIT_UNIT: u32 = 256;
/// Feature values are clamped to +-this before they are quantised to 1/256.
pub const FEATURE_LIMIT: f32 = 65536.0;

/// Label of a voxel never observed, in dense outputs.
pub const UNOBSERVED: u8 = 255;
/// Labels are bytes, packed four to a u32 word (voxel i in byte i % 4, least
/// significant first), so the word buffer reads as the label bytes on a little-endian
/// host and a readback moves one byte per voxel (`LABELS_PER_WORD` in prelude.wgsl).
pub const LABELS_PER_WORD: u32 = 4;

/// Words of packed labels for `voxels` voxels.
pub fn label_words(voxels: usize) -> usize {
    voxels.div_ceil(LABELS_PER_WORD as usize)
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PassParams {
    /// xyz: scene-frame corner of the grid; w: voxel size.
    pub grid_min: [f32; 4],
    /// nx, ny, nz, N (the plane length of the semantic buffers: the brick pool's
    /// voxels, `brick_slots`).
    pub grid_dims: [u32; 4],
    /// Rows of the camera-to-scene transform (splat: pixel ray to scene point).
    pub scene_from_camera: [[f32; 4]; 3],
    /// Rows of the scene-to-camera transform `T_cs` (lift: voxel centre to camera).
    pub camera_from_scene: [[f32; 4]; 3],
    /// fx, fy, cx, cy of the depth image.
    pub intrinsics: [f32; 4],
    /// width, height, semantics code (`Semantics::code`: 0 none, 1 labels, 2 probs,
    /// 3 features), lift mode (0 depth, 1 ray).
    pub image: [u32; 4],
    /// depth_min, depth_max, truncation mu, fixed beta.
    pub depth: [f32; 4],
    /// C, K, H, fusion mode code.
    pub channels: [u32; 4],
    /// tau, c_max, has_head (as 0/1), unused.
    pub memory: [f32; 4],
    /// window length, ring slot of this frame, frames integrated before this one, unused.
    pub window: [u32; 4],
    /// x: 1 / voxel size (the splat multiplies by it; see `GridSpec::voxel_of_point`).
    pub inv_voxel: [f32; 4],
    /// Geometry code (`Geometry::code`: 0 hits, 1 TSDF), the crossings that make a
    /// surface (`Geometry::min_crossings`), unused x 2.
    pub geometry: [u32; 4],
    /// 0/1 each: every brick active this frame ([`Self::every_brick`]), sparse channel
    /// supports ([`Self::sparse_support`]), lift writes x on its support only
    /// ([`Self::x_on_support`]), unused.
    pub flags: [u32; 4],
}

impl PassParams {
    /// Everything the passes need for one frame. `frame_index` counts frames already
    /// integrated (it selects the window-ring slot).
    pub fn new(config: &MapperConfig, frame: &Frame, frame_index: u32) -> PassParams {
        let g = &config.grid;
        let scene_from_camera: Pose = config.scene_from_world.mul(&frame.camera_to_world);
        let camera_from_scene = scene_from_camera.rigid_inverse();
        let k = &frame.intrinsics;
        let w = &config.weights;
        let window = config.fusion.window_len();
        PassParams {
            grid_min: [g.min[0], g.min[1], g.min[2], g.voxel],
            grid_dims: [g.dims[0], g.dims[1], g.dims[2], config.pool_voxels() as u32],
            scene_from_camera: scene_from_camera.rows_f32(),
            camera_from_scene: camera_from_scene.rows_f32(),
            intrinsics: [k.fx, k.fy, k.cx, k.cy],
            image: [
                frame.width,
                frame.height,
                frame.semantics.code(),
                matches!(config.lift, LiftMode::Ray) as u32,
            ],
            depth: [config.depth_min, config.depth_max, config.truncation, config.fixed_beta],
            channels: [config.channels(), config.classes, w.hidden as u32, config.fusion.code()],
            memory: [w.meta.tau, w.meta.c_max, w.head.is_some() as u32 as f32, 0.0],
            window: [window, if window > 0 { frame_index % window } else { 0 }, frame_index, 0],
            inv_voxel: [1.0 / g.voxel, 0.0, 0.0, 0.0],
            geometry: [config.geometry.code(), config.geometry.min_crossings(g.voxel), 0, 0],
            flags: [config.every_brick() as u32, config.sparse_support() as u32, config.sparse_support() as u32, 0],
        }
    }

    /// The mappers' own say in a frame's flags: after the state was replaced
    /// (`load_state`, a bank's warm start aside) every brick is active, so every label is
    /// decoded again; with a memory bank lift writes x in full, as the bank pools every
    /// channel of x into its keys.
    pub fn with_mapper_state(mut self, state_replaced: bool, bank: bool) -> PassParams {
        if state_replaced {
            self.flags[0] = 1;
        }
        if bank {
            self.flags[2] = 0;
        }
        self
    }

    /// Whether every brick of the grid is active this frame (`cpu::active_bricks`): in
    /// the modes that change voxels the frame does not see, with
    /// `MapperConfig::every_brick`, and (set by the mappers) on the first frame after the
    /// state was replaced, whose labels are all decoded again.
    pub fn every_brick(&self) -> bool {
        self.flags[0] != 0
    }

    /// Whether fuse keeps each voxel's channel support (`cpu::fuse::MemoryState::support`)
    /// and walks it (`FusionMode::sparse_support`); else the support holds every channel.
    pub fn sparse_support(&self) -> bool {
        self.flags[1] != 0
    }

    /// Whether lift writes a seen voxel's x on its support only (the other channels keep
    /// what an earlier frame left; every reader walks the support): with sparse supports,
    /// unless a bank pools x into its keys (the mappers clear it then).
    pub fn x_on_support(&self) -> bool {
        self.flags[2] != 0
    }

    /// N: voxel ids of the brick pool (`brick_slots`), the plane length of every
    /// semantic buffer; the grid's own count is `grid().voxel_count()`.
    pub fn voxel_count(&self) -> usize {
        self.grid_dims[3] as usize
    }
    pub fn channels(&self) -> usize {
        self.channels[0] as usize
    }
    pub fn classes(&self) -> usize {
        self.channels[1] as usize
    }
    pub fn hidden(&self) -> usize {
        self.channels[2] as usize
    }
    pub fn mode(&self) -> u32 {
        self.channels[3]
    }
    pub fn pixel_count(&self) -> usize {
        self.image[0] as usize * self.image[1] as usize
    }
    pub fn grid(&self) -> crate::GridSpec {
        crate::GridSpec {
            min: [self.grid_min[0], self.grid_min[1], self.grid_min[2]],
            voxel: self.grid_min[3],
            dims: [self.grid_dims[0], self.grid_dims[1], self.grid_dims[2]],
        }
    }
}

/// Mode codes, as `FusionMode::code` gives them and the shaders switch on.
pub mod mode {
    pub const SMEC: u32 = 0;
    pub const NO_MEMORY: u32 = 1;
    pub const NO_CONFIDENCE: u32 = 2;
    pub const WRITE_ONLY: u32 = 3;
    pub const FIXED_BETA: u32 = 4;
    pub const MEAN: u32 = 5;
    pub const WINDOW: u32 = 6;
    pub const LAST: u32 = 7;
    pub const VOTE: u32 = 8;
    pub const BAYES: u32 = 9;
    pub const LOGODDS: u32 = 10;
}
