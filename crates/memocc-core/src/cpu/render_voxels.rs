//! CPU reference of shaders/render_voxels.wgsl: the same cubes, coloured and shaded the
//! same way, found by casting a ray through each pixel centre and walking the grid
//! (Amanatides and Woo) to the first drawn voxel, instead of rasterising them. It is
//! what the GPU pass is checked against, and memocc's pictures where no device exists.

use glam::Vec3;

use crate::cpu::render_visible::drawn;
use crate::render::{face_brightness, height_colour, Palette, RenderStyle, ViewCamera};
use crate::GridSpec;

/// One drawn picture: RGBA8 rows from the top, and the depth-buffer value of each pixel
/// (1.0 where nothing was hit).
#[derive(Clone, Debug, PartialEq)]
pub struct Picture {
    pub size: (u32, u32),
    pub rgba: Vec<[u8; 4]>,
    pub depth: Vec<f32>,
}

/// The colour of a face point of a voxel with `label` whose centre is at height `z`,
/// 0..1 sRGB. Mirrors `voxel_colour` in render_voxels.wgsl.
pub fn voxel_colour(palette: &Palette, style: &RenderStyle, label: u8, z: f32, face: usize, u: f32, v: f32) -> [f32; 3] {
    let c = palette.colours[label as usize];
    let base = if c[3] == 0 { height_colour(z, style.heights[0], style.heights[1]) } else { [c[0], c[1], c[2]].map(|x| x as f32 / 255.0) };
    let b = face_brightness(face, u, v);
    base.map(|x| x * b)
}

/// Draw the dense `labels` of `grid` (grid order) as [`crate::render`] describes, on a
/// background of `background`.
pub fn render_voxels(grid: &GridSpec, labels: &[u8], palette: &Palette, style: &RenderStyle, camera: &ViewCamera, size: (u32, u32), background: [u8; 4]) -> Picture {
    let pixels = (size.0 * size.1) as usize;
    let mut picture = Picture { size, rgba: vec![background; pixels], depth: vec![1.0; pixels] };
    for y in 0..size.1 {
        for x in 0..size.0 {
            let (origin, dir) = camera.pixel_ray(x, y, size);
            if let Some(hit) = first_hit(grid, labels, style.clip_z, origin, dir) {
                let i = (y * size.0 + x) as usize;
                let z = grid.voxel_centre(hit.voxel)[2];
                let label = labels[grid.voxel_index(hit.voxel[0], hit.voxel[1], hit.voxel[2])];
                let c = voxel_colour(palette, style, label, z, hit.face, hit.uv[0], hit.uv[1]);
                let [r, g, b] = c.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
                picture.rgba[i] = [r, g, b, 255];
                picture.depth[i] = camera.depth_of(hit.point);
            }
        }
    }
    picture
}

/// Where a ray first enters a drawn voxel.
pub struct Hit {
    pub voxel: [u32; 3],
    /// The face it entered by (-x, +x, -y, +y, -z, +z) and the point's place on it.
    pub face: usize,
    pub uv: [f32; 2],
    pub point: Vec3,
}

/// The first drawn voxel along `origin + t dir` (t >= 0).
pub fn first_hit(grid: &GridSpec, labels: &[u8], clip_z: f32, origin: Vec3, dir: Vec3) -> Option<Hit> {
    let min = Vec3::from(grid.min);
    let dims = grid.dims.map(|d| d as i64);
    // In voxel units the grid is [0, dims) on each axis.
    let o = (origin - min) / grid.voxel;
    let inv = dir.recip();
    // Slab entry: the largest of the per-axis near t, and the axis that gave it.
    let (mut t_enter, mut t_exit, mut axis) = (0.0f32, f32::INFINITY, usize::MAX);
    for a in 0..3 {
        if dir[a] == 0.0 {
            if o[a] < 0.0 || o[a] >= dims[a] as f32 {
                return None;
            }
            continue;
        }
        let (t0, t1) = ((0.0 - o[a]) * inv[a], (dims[a] as f32 - o[a]) * inv[a]);
        let (near, far) = (t0.min(t1), t0.max(t1));
        if near > t_enter {
            (t_enter, axis) = (near, a);
        }
        t_exit = t_exit.min(far);
    }
    if t_enter > t_exit {
        return None;
    }
    let start = o + dir * t_enter;
    let mut cell = [0, 1, 2].map(|a| (start[a].floor() as i64).clamp(0, dims[a] - 1));
    let step = [0, 1, 2].map(|a| if dir[a] > 0.0 { 1i64 } else { -1 });
    let mut t_next = [0, 1, 2].map(|a| {
        if dir[a] == 0.0 {
            f32::INFINITY
        } else {
            let boundary = cell[a] + (step[a] > 0) as i64;
            (boundary as f32 - o[a]) * inv[a]
        }
    });
    let t_delta = [0, 1, 2].map(|a| inv[a].abs());
    let mut t = t_enter;
    loop {
        let c = cell.map(|x| x as u32);
        let label = labels[grid.voxel_index(c[0], c[1], c[2])];
        if drawn(label, grid.voxel_centre(c)[2], clip_z) {
            // Entered through a face of `axis`; a ray starting inside takes the nearest.
            let a = if axis == usize::MAX { 2 } else { axis };
            let face = 2 * a + (dir[a] < 0.0) as usize;
            let p = o + dir * t;
            let local = p - Vec3::new(cell[0] as f32, cell[1] as f32, cell[2] as f32);
            let (ua, va) = ((a + 1) % 3, (a + 2) % 3);
            return Some(Hit { voxel: c, face, uv: [local[ua], local[va]], point: min + p * grid.voxel });
        }
        axis = (0..3).min_by(|&i, &j| t_next[i].total_cmp(&t_next[j])).unwrap();
        t = t_next[axis];
        cell[axis] += step[axis];
        if cell[axis] < 0 || cell[axis] >= dims[axis] {
            return None;
        }
        t_next[axis] += t_delta[axis];
    }
}
