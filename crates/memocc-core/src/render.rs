//! What drawing a map needs besides a device: the camera ([`ViewCamera`]: view and
//! projection matrices in glam, wgpu's clip space with depth 0 at the near plane and 1
//! at the far one), the colours ([`Palette`]: one per label; the height ramp for maps
//! without classes), the shading every voxel face gets, and [`RenderParams`], the
//! uniform of shaders/render_*.wgsl. The GPU passes are `memocc_gpu::render`; their
//! CPU references are `cpu::render_visible` and `cpu::render_voxels`.
//!
//! Shading is deliberately simple and exact: each face of a voxel cube has a fixed
//! brightness by its direction (top brightest, bottom darkest, the two horizontal axes
//! apart so that corners read), and a thin darker band along the face's edges shows
//! where one voxel ends. Colours are sRGB bytes scaled by the brightness; a target whose
//! format is sRGB gets them converted to linear first, so a PNG and a window show the
//! same colours.

use glam::{Mat4, Vec3, Vec4};

use crate::{class_colour, GridSpec};

/// The scene frame is z-up (DESIGN.md section 2): cameras keep +z up on screen.
pub const UP: Vec3 = Vec3::Z;

/// The width of a face's edge band, as a fraction of the face (`OUTLINE_WIDTH` in
/// prelude.wgsl), and its brightness relative to the face.
pub const OUTLINE_WIDTH: f32 = 0.06;
pub const OUTLINE_SHADE: f32 = 0.7;

/// Brightness of a voxel face by its outward normal: -x, +x, -y, +y, -z, +z
/// (`face_shade` in prelude.wgsl).
pub const FACE_SHADE: [f32; 6] = [0.70, 0.80, 0.62, 0.90, 0.45, 1.0];

/// The background of memocc's own pictures (white, as topdown.png's).
pub const BACKGROUND: [u8; 4] = [255, 255, 255, 255];

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewCamera {
    /// World (scene frame) to view space, right-handed, looking down -z.
    pub view: Mat4,
    /// View to clip space, depth 0..1 (`Mat4::perspective_rh`).
    pub proj: Mat4,
}

impl ViewCamera {
    /// A perspective camera at `eye` looking at `target` with +z up on screen; `fov_y`
    /// in degrees, `aspect` width / height.
    pub fn look_at(eye: Vec3, target: Vec3, fov_y: f32, aspect: f32, near: f32, far: f32) -> ViewCamera {
        let forward = (target - eye).normalize_or_zero();
        // Looking straight down (or up) the z axis, +y is up on screen instead.
        let up = if forward.cross(UP).length_squared() < 1e-8 { Vec3::Y } else { UP };
        ViewCamera { view: Mat4::look_at_rh(eye, target, up), proj: Mat4::perspective_rh(fov_y.to_radians(), aspect, near, far) }
    }

    /// memocc's automatic viewpoint for a box `[min, max]` (a grid's extent): above and
    /// outside it, in front of its -y face and to the left, looking at its centre from
    /// the nearest distance at which all eight corners fit in the picture (45-degree
    /// vertical field of view, a 4 % margin).
    pub fn overview(min: Vec3, max: Vec3, aspect: f32) -> ViewCamera {
        let centre = 0.5 * (min + max);
        let radius = (0.5 * (max - min)).length().max(1e-3);
        let direction = Vec3::new(-0.45, -0.8, 0.95).normalize();
        let at = |distance: f32| {
            let eye = centre + distance * direction;
            ViewCamera::look_at(eye, centre, 45.0, aspect, (distance - 1.5 * radius).max(0.01 * distance), distance + 1.5 * radius)
        };
        let corners = (0..8).map(|i| Vec3::new([min.x, max.x][i & 1], [min.y, max.y][(i >> 1) & 1], [min.z, max.z][i >> 2]));
        let fits = |camera: &ViewCamera| {
            corners.clone().all(|p| {
                let clip = camera.view_proj() * p.extend(1.0);
                clip.w > 0.0 && clip.x.abs() <= 0.96 * clip.w && clip.y.abs() <= 0.96 * clip.w
            })
        };
        // The sphere around the box always fits; bisect towards the box.
        let half = 0.5 * 45f32.to_radians();
        let (mut near, mut far) = (radius, radius / half.min((half.tan() * aspect).atan()).sin());
        for _ in 0..24 {
            let mid = 0.5 * (near + far);
            if fits(&at(mid)) {
                far = mid;
            } else {
                near = mid;
            }
        }
        at(far)
    }

    /// A box's automatic viewpoint from `eye` (the `--view eye,target` of `memocc render`).
    pub fn looking(eye: Vec3, target: Vec3, min: Vec3, max: Vec3, aspect: f32) -> ViewCamera {
        let radius = (0.5 * (max - min)).length().max(1e-3);
        let distance = (0.5 * (min + max) - eye).length();
        ViewCamera::look_at(eye, target, 45.0, aspect, (distance - 1.5 * radius).max(0.01), distance + 1.5 * radius)
    }

    pub fn view_proj(&self) -> Mat4 {
        self.proj * self.view
    }

    /// The camera centre in the scene frame.
    pub fn eye(&self) -> Vec3 {
        self.view.inverse().transform_point3(Vec3::ZERO)
    }

    /// The ray through the centre of pixel (x, y) of a `width x height` image (row 0 at
    /// the top, as a texture's): origin on the near plane, unit direction.
    pub fn pixel_ray(&self, x: u32, y: u32, (width, height): (u32, u32)) -> (Vec3, Vec3) {
        let ndc_x = 2.0 * (x as f32 + 0.5) / width as f32 - 1.0;
        let ndc_y = 1.0 - 2.0 * (y as f32 + 0.5) / height as f32;
        let inverse = self.view_proj().inverse();
        let near = inverse.project_point3(Vec3::new(ndc_x, ndc_y, 0.0));
        let far = inverse.project_point3(Vec3::new(ndc_x, ndc_y, 1.0));
        (near, (far - near).normalize())
    }

    /// The depth-buffer value (0 near, 1 far) of a scene point.
    pub fn depth_of(&self, p: Vec3) -> f32 {
        let clip = self.view_proj() * p.extend(1.0);
        clip.z / clip.w
    }

    /// The distance along the view axis of a depth-buffer value (metres).
    pub fn linear_depth(&self, depth: f32) -> f32 {
        let p = self.proj.inverse() * Vec4::new(0.0, 0.0, depth, 1.0);
        -p.z / p.w
    }
}

/// A colour per label (index 0..=255), sRGB bytes; alpha 0 marks a label drawn with the
/// height ramp instead ([`height_colour`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Palette {
    pub colours: Vec<[u8; 4]>,
}

impl Palette {
    /// Labels 1..=K in their class colours (`class_colour`, as topdown.png and map.ply),
    /// K+1 (occupied, class unknown) grey.
    pub fn classes(k: u32) -> Palette {
        let mut colours: Vec<[u8; 4]> = (0..256u32).map(|l| with_alpha(class_colour(l))).collect();
        if let Some(unknown) = colours.get_mut(k as usize + 1) {
            *unknown = [150, 150, 150, 255];
        }
        Palette { colours }
    }

    /// Every label by height: a map without classes (geometry only).
    pub fn height() -> Palette {
        Palette { colours: vec![[0, 0, 0, 0]; 256] }
    }

    /// The colours as the shaders read them: RGBA packed little-endian in a u32.
    pub fn words(&self) -> Vec<u32> {
        self.colours.iter().map(|&c| u32::from_le_bytes(c)).collect()
    }
}

fn with_alpha([r, g, b]: [u8; 3]) -> [u8; 4] {
    [r, g, b, 255]
}

/// The height ramp (`height_colour` in prelude.wgsl): blue at `low`, through teal and
/// yellow, to red at `high`; channels 0..1 in sRGB.
pub fn height_colour(z: f32, low: f32, high: f32) -> [f32; 3] {
    const STOPS: [[f32; 3]; 4] = [[0.19, 0.30, 0.80], [0.15, 0.70, 0.60], [0.95, 0.80, 0.20], [0.85, 0.25, 0.15]];
    let t = ((z - low) / (high - low).max(1e-6)).clamp(0.0, 1.0) * 3.0;
    let i = (t.floor() as usize).min(2);
    let f = t - i as f32;
    [0, 1, 2].map(|c| STOPS[i][c] + (STOPS[i + 1][c] - STOPS[i][c]) * f)
}

/// sRGB to linear (`srgb_to_linear` in prelude.wgsl), for targets that encode on write.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The brightness of a face point: the face's, darker within [`OUTLINE_WIDTH`] of an
/// edge (`u`, `v` the point's place on the face, 0..1).
pub fn face_brightness(face: usize, u: f32, v: f32) -> f32 {
    let edge = u.min(1.0 - u).min(v).min(1.0 - v);
    FACE_SHADE[face] * if edge < OUTLINE_WIDTH { OUTLINE_SHADE } else { 1.0 }
}

/// Twin of `RenderParams` in prelude.wgsl (build.rs checks size and offsets).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RenderParams {
    /// Column-major, as glam and WGSL store a mat4x4.
    pub view_proj: [[f32; 4]; 4],
    /// xyz: the camera centre (the mesh's headlight).
    pub eye: [f32; 4],
    /// The height ramp's bottom and top z, the clip height (voxels whose centre lies
    /// above it are not drawn), unused.
    pub heights: [f32; 4],
    /// 1 when the target is sRGB, the mesh's colours (0 fused RGB, 1 labels), unused x 2.
    pub options: [u32; 4],
    /// The trajectory's colour, linear 0..1 as written to the target.
    pub line_colour: [f32; 4],
}

/// How a mesh is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MeshColours {
    /// The colour fused from the frames (the TSDF's colour layer).
    #[default]
    Fused,
    /// The palette colour of the label of the semantic voxel each vertex lies in (the
    /// fused colour where that voxel is free, unobserved or off the grid).
    Labels,
}

/// What a view shows besides the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderStyle {
    /// The height ramp's range, z metres (default: the grid's).
    pub heights: [f32; 2],
    /// Voxels whose centre lies above this z are not drawn (a ceiling cut); +inf: none.
    pub clip_z: f32,
    pub mesh_colours: MeshColours,
    /// The trajectory's colour, sRGB bytes.
    pub line_colour: [u8; 3],
}

impl RenderStyle {
    /// The defaults for a map over `grid`.
    pub fn for_grid(grid: &GridSpec) -> RenderStyle {
        let low = grid.min[2];
        RenderStyle { heights: [low, low + grid.dims[2] as f32 * grid.voxel], clip_z: f32::INFINITY, mesh_colours: MeshColours::Fused, line_colour: [20, 20, 20] }
    }

    pub fn params(&self, camera: &ViewCamera, srgb_target: bool) -> RenderParams {
        let line = self.line_colour.map(|c| c as f32 / 255.0);
        let line = if srgb_target { line.map(srgb_to_linear) } else { line };
        RenderParams {
            view_proj: camera.view_proj().to_cols_array_2d(),
            eye: camera.eye().extend(1.0).to_array(),
            // WGSL has no infinity literal: a clip far above any grid stands for none.
            heights: [self.heights[0], self.heights[1], self.clip_z.min(1e30), 0.0],
            options: [srgb_target as u32, (self.mesh_colours == MeshColours::Labels) as u32, 0, 0],
            line_colour: [line[0], line[1], line[2], 1.0],
        }
    }
}

/// A grid's extent in the scene frame, (min, max) corners.
pub fn grid_bounds(grid: &GridSpec) -> (Vec3, Vec3) {
    let min = Vec3::from(grid.min);
    (min, min + Vec3::from(grid.dims.map(|d| d as f32)) * grid.voxel)
}
