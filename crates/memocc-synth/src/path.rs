//! Closed Catmull-Rom loops: the camera's walk around the room.
//!
//! Centripetal parameterisation (alpha = 1/2, Yuksel et al. 2011): unlike the uniform
//! one it never overshoots or forms cusps between unevenly spaced waypoints, so a loop
//! planned to keep clear of furniture stays clear between its waypoints too. The loop is
//! tabulated densely and walked by arc length, so the camera moves at constant speed.

/// Centripetal Catmull-Rom between `p[1]` (s = 0) and `p[2]` (s = 1), Barry-Goldman form.
pub fn catmull_rom<const N: usize>(p: [[f32; N]; 4], s: f32) -> [f32; N] {
    let knot = |a: &[f32; N], b: &[f32; N]| {
        let d2: f32 = (0..N).map(|i| (b[i] - a[i]).powi(2)).sum();
        d2.sqrt().sqrt().max(1e-3)
    };
    let t0 = 0.0;
    let t1 = t0 + knot(&p[0], &p[1]);
    let t2 = t1 + knot(&p[1], &p[2]);
    let t3 = t2 + knot(&p[2], &p[3]);
    let t = t1 + (t2 - t1) * s;
    let lerp = |a: &[f32; N], b: &[f32; N], ta: f32, tb: f32| -> [f32; N] {
        let w = (t - ta) / (tb - ta);
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * w)
    };
    let a1 = lerp(&p[0], &p[1], t0, t1);
    let a2 = lerp(&p[1], &p[2], t1, t2);
    let a3 = lerp(&p[2], &p[3], t2, t3);
    let b1 = lerp(&a1, &a2, t0, t2);
    let b2 = lerp(&a2, &a3, t1, t3);
    lerp(&b1, &b2, t1, t2)
}

/// Point `u` of the closed spline through `points` (u in [0, n): segment + fraction).
pub fn closed_spline_at<const N: usize>(points: &[[f32; N]], u: f32) -> [f32; N] {
    let n = points.len();
    let u = u.rem_euclid(n as f32);
    let k = (u.floor() as usize).min(n - 1);
    let at = |i: usize| points[(k + n + i - 1) % n];
    catmull_rom([at(0), at(1), at(2), at(3)], u - k as f32)
}

/// A closed loop through waypoints on the floor plane, tabulated for arc-length walks.
#[derive(Clone, Debug)]
pub struct LoopPath {
    /// Dense points along the loop (the first is not repeated at the end).
    pub points: Vec<[f32; 2]>,
    /// Spline parameter of each point (waypoint index + fraction).
    params: Vec<f32>,
    /// Arc length from the start to each point.
    arc: Vec<f32>,
    length: f32,
}

impl LoopPath {
    pub fn new(waypoints: &[[f32; 2]], per_segment: usize) -> LoopPath {
        let n = waypoints.len() * per_segment;
        let params: Vec<f32> = (0..n).map(|i| i as f32 / per_segment as f32).collect();
        let points: Vec<[f32; 2]> = params.iter().map(|&u| closed_spline_at(waypoints, u)).collect();
        let mut arc = Vec::with_capacity(n);
        let mut s = 0.0;
        for i in 0..n {
            arc.push(s);
            let (a, b) = (points[i], points[(i + 1) % n]);
            s += ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        }
        LoopPath { points, params, arc, length: s }
    }

    pub fn length(&self) -> f32 {
        self.length
    }

    /// Position and spline parameter at arc length `s` (wraps around).
    pub fn at_arc(&self, s: f32) -> ([f32; 2], f32) {
        let s = s.rem_euclid(self.length);
        let i = self.arc.partition_point(|&a| a <= s).saturating_sub(1);
        let j = (i + 1) % self.points.len();
        let next_arc = if j == 0 { self.length } else { self.arc[j] };
        let w = ((s - self.arc[i]) / (next_arc - self.arc[i]).max(1e-9)).clamp(0.0, 1.0);
        let (a, b) = (self.points[i], self.points[j]);
        let u0 = self.params[i];
        let u1 = if j == 0 { self.params.len() as f32 * (self.params[1] - self.params[0]) } else { self.params[j] };
        ([a[0] + (b[0] - a[0]) * w, a[1] + (b[1] - a[1]) * w], u0 + (u1 - u0) * w)
    }

    /// Is a floor point inside the loop? (even-odd rule over the dense polygon)
    pub fn contains(&self, p: [f32; 2]) -> bool {
        let mut inside = false;
        let n = self.points.len();
        for i in 0..n {
            let (a, b) = (self.points[i], self.points[(i + 1) % n]);
            if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
                inside = !inside;
            }
        }
        inside
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_passes_through_waypoints_and_walks_by_arc_length() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        for (k, w) in square.iter().enumerate() {
            let p = closed_spline_at(&square, k as f32);
            assert!((p[0] - w[0]).abs() < 1e-6 && (p[1] - w[1]).abs() < 1e-6);
        }
        let path = LoopPath::new(&square, 50);
        // At least the polygon (4), at most a little over the circumscribed circle (4.44).
        assert!(path.length() > 4.0 && path.length() < 4.6, "{}", path.length());
        let (p, u) = path.at_arc(path.length() * 0.25);
        assert!((u - 1.0).abs() < 0.05 && (p[0] - 1.0).abs() < 0.05, "{p:?} {u}");
        assert!(path.contains([0.5, 0.5]) && !path.contains([2.0, 0.5]));
    }
}
