//! CPU reference of shaders/render_mesh.wgsl: the same mesh in its fused colours, lit by
//! the same headlight (`0.35 + 0.65 |n . towards_eye|`, both sides), found by casting a
//! ray through each pixel centre to the nearest triangle (Moller-Trumbore) instead of
//! rasterising; colour and normal are interpolated at the hit, which is the perspective-
//! correct interpolation the rasteriser does. Colouring by label (`MeshColours::Labels`)
//! is not mirrored here. For an 8-bit unorm target, as `render_voxels`.

use glam::Vec3;
use rayon::prelude::*;

use super::render_voxels::Picture;
use crate::render::ViewCamera;
use crate::tsdf::Mesh;

/// The nearest triangle along `origin + t dir`, t > 0: (t, its index, barycentric u, v).
fn nearest_triangle(mesh: &Mesh, origin: Vec3, dir: Vec3) -> Option<(f32, usize, f32, f32)> {
    let mut best: Option<(f32, usize, f32, f32)> = None;
    for (i, tri) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = tri.map(|v| Vec3::from(mesh.positions[v as usize]));
        let (e1, e2) = (b - a, c - a);
        let p = dir.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-12 {
            continue;
        }
        let s = origin - a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = dir.dot(q) / det;
        let t = e2.dot(q) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && best.is_none_or(|b| t < b.0) {
            best = Some((t, i, u, v));
        }
    }
    best
}

/// Draw `mesh` seen by `camera` on a background of `background`.
pub fn render_mesh(mesh: &Mesh, camera: &ViewCamera, size: (u32, u32), background: [u8; 4]) -> Picture {
    let eye = camera.eye();
    let pixels: Vec<([u8; 4], f32)> = (0..size.0 * size.1)
        .into_par_iter()
        .map(|i| {
            let (origin, dir) = camera.pixel_ray(i % size.0, i / size.0, size);
            let Some((t, tri, u, v)) = nearest_triangle(mesh, origin, dir) else { return (background, 1.0) };
            let [a, b, c] = mesh.triangles[tri].map(|v| v as usize);
            let mix = |x: Vec3, y: Vec3, z: Vec3| x * (1.0 - u - v) + y * u + z * v;
            let rgb = |v: usize| Vec3::from(mesh.colors[v].map(|c| c as f32)) / 255.0;
            let hit = origin + t * dir;
            let n = mix(Vec3::from(mesh.normals[a]), Vec3::from(mesh.normals[b]), Vec3::from(mesh.normals[c])).normalize();
            let light = 0.35 + 0.65 * n.dot((eye - hit).normalize()).abs();
            let colour = mix(rgb(a), rgb(b), rgb(c)) * light;
            let [r, g, b] = colour.to_array().map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
            ([r, g, b, 255], camera.depth_of(hit))
        })
        .collect();
    Picture { size, rgba: pixels.iter().map(|p| p.0).collect(), depth: pixels.iter().map(|p| p.1).collect() }
}
