//! The two primitives rooms are made of: axis-aligned boxes and vertical cylinders.
//!
//! Keeping everything axis-aligned (objects turn by multiples of 90 degrees only) makes
//! ray casting, overlap tests and surface sampling exact and cheap, and matches how the
//! ground truth is gridded: a voxel grid is axis-aligned too.

/// Axis-aligned box, metres, scene frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

/// A solid primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Box(Aabb),
    /// Axis along +z: centre (x, y), radius, bottom z0, top z1.
    Cylinder { centre: [f32; 2], radius: f32, z0: f32, z1: f32 },
}

/// A ray hit: distance along the (unnormalised) direction and the outward unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub normal: [f32; 3],
}

/// Rays start this far along their direction, so a surface never hits itself.
const T_MIN: f32 = 1e-4;

impl Aabb {
    pub fn new(min: [f32; 3], max: [f32; 3]) -> Aabb {
        Aabb { min, max }
    }

    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: std::array::from_fn(|a| self.min[a].min(o.min[a])), max: std::array::from_fn(|a| self.max[a].max(o.max[a])) }
    }

    pub fn centre(&self) -> [f32; 3] {
        std::array::from_fn(|a| 0.5 * (self.min[a] + self.max[a]))
    }

    /// Euclidean distance from a point to the box (0 inside).
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        let d: [f32; 3] = std::array::from_fn(|a| (self.min[a] - p[a]).max(p[a] - self.max[a]).max(0.0));
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }

    /// Distance from a point to the box's footprint on the floor plane (0 inside).
    pub fn footprint_distance(&self, p: [f32; 2]) -> f32 {
        let dx = (self.min[0] - p[0]).max(p[0] - self.max[0]).max(0.0);
        let dy = (self.min[1] - p[1]).max(p[1] - self.max[1]).max(0.0);
        (dx * dx + dy * dy).sqrt()
    }

    /// Gap between two footprints (0 when they touch or overlap).
    pub fn footprint_gap(&self, o: &Aabb) -> f32 {
        let dx = (o.min[0] - self.max[0]).max(self.min[0] - o.max[0]).max(0.0);
        let dy = (o.min[1] - self.max[1]).max(self.min[1] - o.max[1]).max(0.0);
        (dx * dx + dy * dy).sqrt()
    }

    /// Overlap depth on the thinnest axis (negative when apart).
    pub fn overlap(&self, o: &Aabb) -> f32 {
        (0..3).map(|a| self.max[a].min(o.max[a]) - self.min[a].max(o.min[a])).fold(f32::INFINITY, f32::min)
    }

    /// Slab test: the parameter where the ray enters the box (0 if it starts inside),
    /// or None when it misses or enters beyond `t_max`.
    #[inline]
    pub fn ray_entry(&self, o: [f32; 3], inv_d: [f32; 3], t_max: f32) -> Option<f32> {
        let (mut t0, mut t1) = (0.0f32, t_max);
        for a in 0..3 {
            let ta = (self.min[a] - o[a]) * inv_d[a];
            let tb = (self.max[a] - o[a]) * inv_d[a];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            // NaN (0 * inf on a slab face) must not widen the interval: max/min skip it.
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
        (t0 <= t1).then_some(t0)
    }

    /// The ray's entry into the box from outside, with the normal of the entered face.
    #[inline]
    fn ray_hit(&self, o: [f32; 3], inv_d: [f32; 3], t_max: f32) -> Option<Hit> {
        let (mut t0, mut t1, mut axis) = (f32::NEG_INFINITY, t_max, 0);
        for a in 0..3 {
            let ta = (self.min[a] - o[a]) * inv_d[a];
            let tb = (self.max[a] - o[a]) * inv_d[a];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            if lo > t0 {
                t0 = lo;
                axis = a;
            }
            t1 = t1.min(hi);
        }
        if !(t0 <= t1 && t0 > T_MIN) {
            return None;
        }
        let mut normal = [0.0; 3];
        normal[axis] = if inv_d[axis] > 0.0 { -1.0 } else { 1.0 };
        Some(Hit { t: t0, normal })
    }
}

impl Shape {
    pub fn bounds(&self) -> Aabb {
        match *self {
            Shape::Box(b) => b,
            Shape::Cylinder { centre: c, radius: r, z0, z1 } => Aabb::new([c[0] - r, c[1] - r, z0], [c[0] + r, c[1] + r, z1]),
        }
    }

    /// Nearest entry of the ray `o + t d` (t in (T_MIN, t_max)) from outside the solid.
    #[inline]
    pub fn ray_hit(&self, o: [f32; 3], d: [f32; 3], inv_d: [f32; 3], t_max: f32) -> Option<Hit> {
        match *self {
            Shape::Box(b) => b.ray_hit(o, inv_d, t_max),
            Shape::Cylinder { centre: c, radius: r, z0, z1 } => {
                let mut best: Option<Hit> = None;
                let (ox, oy) = (o[0] - c[0], o[1] - c[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                if a > 1e-12 {
                    let b = ox * d[0] + oy * d[1];
                    let cc = ox * ox + oy * oy - r * r;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = o[2] + t * d[2];
                        if t > T_MIN && t < t_max && z >= z0 && z <= z1 {
                            let (px, py) = (ox + t * d[0], oy + t * d[1]);
                            best = Some(Hit { t, normal: [px / r, py / r, 0.0] });
                        }
                    }
                }
                // The cap facing the ray's origin.
                if d[2] != 0.0 {
                    let (zc, nz) = if d[2] < 0.0 { (z1, 1.0) } else { (z0, -1.0) };
                    let t = (zc - o[2]) / d[2];
                    if t > T_MIN && t < best.map_or(t_max, |h| h.t) {
                        let (px, py) = (ox + t * d[0], oy + t * d[1]);
                        if px * px + py * py <= r * r {
                            best = Some(Hit { t, normal: [0.0, 0.0, nz] });
                        }
                    }
                }
                best
            }
        }
    }

    /// Interpenetration depth between two solids (> 0 when they share volume; touching
    /// faces give 0). Exact for box-box, cylinder-cylinder and box-cylinder.
    pub fn penetration(&self, o: &Shape) -> f32 {
        let z_overlap = |a: &Aabb, b: &Aabb| a.max[2].min(b.max[2]) - a.min[2].max(b.min[2]);
        match (*self, *o) {
            (Shape::Box(a), Shape::Box(b)) => a.overlap(&b),
            (Shape::Cylinder { centre: c1, radius: r1, .. }, Shape::Cylinder { centre: c2, radius: r2, .. }) => {
                let d = ((c1[0] - c2[0]).powi(2) + (c1[1] - c2[1]).powi(2)).sqrt();
                (r1 + r2 - d).min(z_overlap(&self.bounds(), &o.bounds()))
            }
            (Shape::Box(b), Shape::Cylinder { centre, radius, .. }) | (Shape::Cylinder { centre, radius, .. }, Shape::Box(b)) => {
                let d = b.footprint_distance(centre);
                let inside = if d == 0.0 {
                    // Centre inside the footprint: depth to the nearest side, plus the radius.
                    let m = (centre[0] - b.min[0]).min(b.max[0] - centre[0]).min(centre[1] - b.min[1]).min(b.max[1] - centre[1]);
                    radius + m
                } else {
                    radius - d
                };
                inside.min(z_overlap(&self.bounds(), &o.bounds()))
            }
        }
    }

    /// Separation of the two footprints on the floor plane (negative when they overlap).
    pub fn footprint_gap(&self, o: &Shape) -> f32 {
        match (*self, *o) {
            (Shape::Box(a), Shape::Box(b)) => {
                let d = a.footprint_gap(&b);
                if d > 0.0 { d } else { -(a.max[0].min(b.max[0]) - a.min[0].max(b.min[0])).min(a.max[1].min(b.max[1]) - a.min[1].max(b.min[1])) }
            }
            (Shape::Cylinder { centre: c1, radius: r1, .. }, Shape::Cylinder { centre: c2, radius: r2, .. }) => {
                ((c1[0] - c2[0]).powi(2) + (c1[1] - c2[1]).powi(2)).sqrt() - r1 - r2
            }
            (Shape::Box(b), Shape::Cylinder { centre, radius, .. }) | (Shape::Cylinder { centre, radius, .. }, Shape::Box(b)) => {
                b.footprint_distance(centre) - radius
            }
        }
    }

    /// Dense points on every face of the solid, at most `spacing` apart along each
    /// face direction (face edges included), handed to `out`.
    pub fn surface_samples(&self, spacing: f32, out: &mut impl FnMut([f32; 3])) {
        let steps = |len: f32| ((len / spacing).ceil() as usize).max(1);
        match *self {
            Shape::Box(b) => {
                for axis in 0..3 {
                    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                    let (nu, nv) = (steps(b.max[u] - b.min[u]), steps(b.max[v] - b.min[v]));
                    for side in [b.min[axis], b.max[axis]] {
                        for i in 0..=nu {
                            for j in 0..=nv {
                                let mut p = [0.0; 3];
                                p[axis] = side;
                                p[u] = b.min[u] + (b.max[u] - b.min[u]) * i as f32 / nu as f32;
                                p[v] = b.min[v] + (b.max[v] - b.min[v]) * j as f32 / nv as f32;
                                out(p);
                            }
                        }
                    }
                }
            }
            Shape::Cylinder { centre: c, radius: r, z0, z1 } => {
                // Twice as dense around as along (at least 8 around): a curved side cuts
                // voxel corners in slivers, and a sliver holding no sample would be an
                // empty voxel where the camera sees a surface.
                let around = (((std::f32::consts::TAU * r) / (0.5 * spacing)).ceil() as usize).max(8);
                let nz = steps(z1 - z0);
                for k in 0..around {
                    let a = std::f32::consts::TAU * k as f32 / around as f32;
                    let (x, y) = (c[0] + r * a.cos(), c[1] + r * a.sin());
                    for j in 0..=nz {
                        out([x, y, z0 + (z1 - z0) * j as f32 / nz as f32]);
                    }
                }
                // Caps: the centre and concentric rings (the rim ring is the side's edge).
                let rings = steps(r);
                for z in [z0, z1] {
                    out([c[0], c[1], z]);
                    for j in 1..rings {
                        let rr = r * j as f32 / rings as f32;
                        let n = steps(std::f32::consts::TAU * rr).max(6);
                        for k in 0..n {
                            let a = std::f32::consts::TAU * k as f32 / n as f32;
                            out([c[0] + rr * a.cos(), c[1] + rr * a.sin(), z]);
                        }
                    }
                }
            }
        }
    }

    /// Turn by `quarter_turns` x 90 degrees about +z through the origin, then translate.
    pub fn placed(&self, quarter_turns: u32, offset: [f32; 3]) -> Shape {
        let rot = |x: f32, y: f32| match quarter_turns % 4 {
            0 => (x, y),
            1 => (-y, x),
            2 => (-x, -y),
            _ => (y, -x),
        };
        match *self {
            Shape::Box(b) => {
                let (ax, ay) = rot(b.min[0], b.min[1]);
                let (bx, by) = rot(b.max[0], b.max[1]);
                Shape::Box(Aabb::new(
                    [ax.min(bx) + offset[0], ay.min(by) + offset[1], b.min[2] + offset[2]],
                    [ax.max(bx) + offset[0], ay.max(by) + offset[1], b.max[2] + offset[2]],
                ))
            }
            Shape::Cylinder { centre, radius, z0, z1 } => {
                let (x, y) = rot(centre[0], centre[1]);
                Shape::Cylinder { centre: [x + offset[0], y + offset[1]], radius, z0: z0 + offset[2], z1: z1 + offset[2] }
            }
        }
    }

    /// Mirror x -> -x (for left/right variants of a piece of furniture).
    pub fn mirrored_x(&self) -> Shape {
        match *self {
            Shape::Box(b) => Shape::Box(Aabb::new([-b.max[0], b.min[1], b.min[2]], [-b.min[0], b.max[1], b.max[2]])),
            Shape::Cylinder { centre, radius, z0, z1 } => Shape::Cylinder { centre: [-centre[0], centre[1]], radius, z0, z1 },
        }
    }
}

/// Box from two corners (any order).
pub fn cuboid(a: [f32; 3], b: [f32; 3]) -> Shape {
    Shape::Box(Aabb::new(std::array::from_fn(|i| a[i].min(b[i])), std::array::from_fn(|i| a[i].max(b[i]))))
}

pub fn cylinder(x: f32, y: f32, radius: f32, z0: f32, z1: f32) -> Shape {
    Shape::Cylinder { centre: [x, y], radius, z0, z1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_hit_boxes_and_cylinders_from_outside() {
        let b = cuboid([1.0, -1.0, -1.0], [2.0, 1.0, 1.0]);
        let d = [1.0, 0.0, 0.0];
        let inv = d.map(|v: f32| 1.0 / v);
        let h = b.ray_hit([0.0; 3], d, inv, 100.0).unwrap();
        assert!((h.t - 1.0).abs() < 1e-6 && h.normal == [-1.0, 0.0, 0.0]);
        let c = cylinder(3.0, 0.0, 0.5, -1.0, 1.0);
        let h = c.ray_hit([0.0; 3], d, inv, 100.0).unwrap();
        assert!((h.t - 2.5).abs() < 1e-5 && (h.normal[0] + 1.0).abs() < 1e-5);
        let down = [0.0, 0.0, -1.0];
        let h = c.ray_hit([3.1, 0.0, 5.0], down, down.map(|v: f32| 1.0 / v), 100.0).unwrap();
        assert!((h.t - 4.0).abs() < 1e-5 && h.normal == [0.0, 0.0, 1.0]);
        assert!(c.ray_hit([0.0, 2.0, 0.0], d, inv, 100.0).is_none());
    }

    #[test]
    fn penetration_separates_touching_from_overlapping() {
        let a = cuboid([0.0; 3], [1.0; 3]);
        assert_eq!(a.penetration(&cuboid([1.0, 0.0, 0.0], [2.0, 1.0, 1.0])), 0.0);
        assert!(a.penetration(&cuboid([0.9, 0.0, 0.0], [2.0, 1.0, 1.0])) > 0.05);
        assert!(a.penetration(&cylinder(1.2, 0.5, 0.3, 0.0, 1.0)) > 0.05);
        assert!(a.penetration(&cylinder(1.4, 0.5, 0.3, 0.0, 1.0)) < 0.0);
        assert!(a.penetration(&cylinder(0.5, 0.5, 0.1, 1.0, 2.0)) <= 0.0);
        assert_eq!(a.placed(1, [0.0; 3]).bounds(), Aabb::new([-1.0, 0.0, 0.0], [0.0, 1.0, 1.0]));
    }
}
