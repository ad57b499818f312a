//! CPU reference of shaders/render_lines.wgsl: the camera trajectory as a line strip in
//! one colour over a drawn picture, depth-tested against it. A pixel is drawn where its
//! centre lies within half a pixel of a projected segment, at the segment's depth there
//! (interpolated in clip space), when that is nearer than what the picture holds. A
//! rasteriser's line rules (diamond exit, Bresenham) pick nearly the same pixels: the
//! test allows a pixel's distance. Segments with an end behind the camera are skipped.

use glam::{Vec2, Vec3};

use super::render_voxels::Picture;
use crate::render::ViewCamera;

/// Draw the strip through `path` in `colour` (8-bit unorm target) over `picture`.
pub fn render_lines(path: &[[f32; 3]], colour: [u8; 3], camera: &ViewCamera, picture: &mut Picture) {
    let (w, h) = picture.size;
    let m = camera.view_proj();
    // Pixel coordinates (y down, pixel centres at + 0.5) and depth of a point in front.
    let project = |p: [f32; 3]| {
        let c = m * Vec3::from(p).extend(1.0);
        (c.w > 0.0).then(|| (Vec2::new((c.x / c.w * 0.5 + 0.5) * w as f32, (0.5 - c.y / c.w * 0.5) * h as f32), c.z / c.w))
    };
    for segment in path.windows(2) {
        let (Some((a, za)), Some((b, zb))) = (project(segment[0]), project(segment[1])) else { continue };
        let (lo, hi) = (a.min(b).floor() - 1.0, a.max(b).ceil() + 1.0);
        for y in (lo.y.max(0.0) as u32)..(hi.y.min(h as f32).max(0.0) as u32) {
            for x in (lo.x.max(0.0) as u32)..(hi.x.min(w as f32).max(0.0) as u32) {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let ab = b - a;
                let s = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
                if (a + s * ab - p).length() > 0.5 {
                    continue;
                }
                let i = (y * w + x) as usize;
                let z = za + s * (zb - za);
                if z < picture.depth[i] {
                    picture.depth[i] = z;
                    picture.rgba[i] = [colour[0], colour[1], colour[2], 255];
                }
            }
        }
    }
}
