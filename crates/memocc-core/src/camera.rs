//! Camera conventions (docs/ARCHITECTURE.md section 2): OpenCV pinhole (+x right, +y down,
//! +z forward) and camera-to-world poses `T_wc`. Poses are kept in f64 and turned into
//! the f32 rigid transforms the passes use only once per frame, on the host, so the GPU
//! and the CPU twins see bit-identical matrices.

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// `[fx, fy, cx, cy]`, the order of `PassParams::intrinsics`.
    pub fn to_array(&self) -> [f32; 4] {
        [self.fx, self.fy, self.cx, self.cy]
    }

    /// Pixel `(px, py)` at depth `d` into the camera frame; see [`back_project`].
    #[inline]
    pub fn back_project(&self, px: f32, py: f32, d: f32) -> [f32; 3] {
        back_project(self.to_array(), px, py, d)
    }
}

/// Pixel `(px, py)` at depth `d` into the camera frame, with intrinsics
/// `[fx, fy, cx, cy]`. The operations are those of `back_project` in shaders/prelude.wgsl in the same order
/// (`(px - cx) / fx * d`, no reciprocal, no fused multiply-add): the splat parity test
/// compares the voxels the two sides hit bit for bit, so every Rust back-projection goes
/// through here and none may be rewritten on its own.
#[inline]
pub fn back_project(intrinsics: [f32; 4], px: f32, py: f32, d: f32) -> [f32; 3] {
    let [fx, fy, cx, cy] = intrinsics;
    [(px - cx) / fx * d, (py - cy) / fy * d, d]
}

/// A 4x4 rigid transform, row-major, f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose(pub [[f64; 4]; 4]);

impl Pose {
    pub const IDENTITY: Pose =
        Pose([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]);

    pub fn is_finite(&self) -> bool {
        self.0.iter().flatten().all(|v| v.is_finite())
    }

    pub fn mul(&self, other: &Pose) -> Pose {
        let (a, b) = (&self.0, &other.0);
        let mut m = [[0.0; 4]; 4];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = (0..4).map(|k| a[r][k] * b[k][c]).sum();
            }
        }
        Pose(m)
    }

    /// Inverse of a rigid transform `[R t; 0 1]`: `[R^T  -R^T t; 0 1]`.
    /// (Poses from trackers carry a little scale/shear noise; treating them as rigid is
    /// what every RGB-D fusion system does.)
    pub fn rigid_inverse(&self) -> Pose {
        let m = &self.0;
        let mut inv = Pose::IDENTITY.0;
        for r in 0..3 {
            for c in 0..3 {
                inv[r][c] = m[c][r];
            }
            inv[r][3] = -(0..3).map(|k| m[k][r] * m[k][3]).sum::<f64>();
        }
        Pose(inv)
    }

    /// A rotation that takes the world's `gravity` direction to -z (a z-up scene frame),
    /// keeping the world x axis as close to scene x as it can. For datasets that give
    /// gravity instead of an alignment (7-Scenes' `gravity-direction.txt`).
    pub fn gravity_alignment(gravity: [f64; 3]) -> Option<Pose> {
        let norm = |v: [f64; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            (l > 1e-9 && l.is_finite()).then(|| [v[0] / l, v[1] / l, v[2] / l])
        };
        let z = norm([-gravity[0], -gravity[1], -gravity[2]])?;
        let seed = if z[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let d = seed[0] * z[0] + seed[1] * z[1] + seed[2] * z[2];
        let x = norm([seed[0] - d * z[0], seed[1] - d * z[1], seed[2] - d * z[2]])?;
        let y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]];
        Some(Pose([[x[0], x[1], x[2], 0.0], [y[0], y[1], y[2], 0.0], [z[0], z[1], z[2], 0.0], [0.0, 0.0, 0.0, 1.0]]))
    }

    /// The translation part.
    pub fn translation(&self) -> [f64; 3] {
        [self.0[0][3], self.0[1][3], self.0[2][3]]
    }

    /// The top 3x4 rows in f32, as the passes consume them.
    pub fn rows_f32(&self) -> [[f32; 4]; 3] {
        std::array::from_fn(|r| self.0[r].map(|v| v as f32))
    }

    /// Apply to a point with the f32 rows, in the order the shaders use
    /// (`r0*x + r1*y + r2*z + t`, left to right, no fused multiply-add).
    #[inline]
    pub fn apply_rows(rows: &[[f32; 4]; 3], p: [f32; 3]) -> [f32; 3] {
        let f = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
        [f(&rows[0]), f(&rows[1]), f(&rows[2])]
    }
}
