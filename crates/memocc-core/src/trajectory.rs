//! Trajectory errors as the TUM RGB-D benchmark defines them (Sturm et al., IROS 2012;
//! `evaluate_ate.py` and `evaluate_rpe.py`), on camera-to-world poses (docs/ARCHITECTURE.md
//! section 2). Pure math: the readers live in `memocc_io::trajectory_files`.
//!
//! - ATE: the estimated positions are rigidly aligned to the ground truth (rotation and
//!   translation, no scale: RGB-D trajectories are metric), then the per-frame position
//!   error is summarised (RMSE, mean, median, max).
//! - RPE: the drift of the relative motion over `delta` frames,
//!   `E_i = (Q_i^-1 Q_{i+d})^-1 (P_i^-1 P_{i+d})` (Q ground truth, P estimate), as the
//!   paper writes it; translation `|trans(E_i)|`, rotation `angle(E_i)`. RPE needs no
//!   alignment: a rigid motion of a whole trajectory cancels in `P_i^-1 P_{i+d}`.

use crate::{Error, Pose, Result};

type M3 = [[f64; 3]; 3];

/// The rigid motion `T` (rotation and translation, no scale) minimising
/// `sum_i |R est_i + t - gt_i|^2`, so that `T * est_pose` lives in the ground-truth world.
///
/// Horn / Umeyama in closed form, as TUM's `evaluate_ate.py` `align()`: with the
/// cross-covariance `A = sum (gt_i - mu_gt)(est_i - mu_est)^T = U D V^T`,
/// `R = U diag(1, 1, s) V^T` where `s` makes `det R = +1` (the sign fix that turns a
/// reflection into the best proper rotation), `t = mu_gt - R mu_est`.
///
/// Degenerate inputs still give a proper rotation (orthonormal, `det = +1`): with
/// coplanar points the rotation is still unique; with collinear points any twist about
/// the common line fits equally well, and the smallest rotation that turns the
/// estimate's line onto the truth's is returned; with all points equal, the identity.
pub fn align_rigid(est: &[[f64; 3]], gt: &[[f64; 3]]) -> Result<Pose> {
    if est.len() != gt.len() {
        return Err(Error::Config(format!("rigid alignment needs as many estimated as ground-truth positions, got {} and {}", est.len(), gt.len())));
    }
    if est.len() < 3 {
        return Err(Error::Config(format!("rigid alignment needs at least 3 positions, got {}", est.len())));
    }
    for (name, points) in [("estimated", est), ("ground-truth", gt)] {
        if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::Config(format!("{name} position {i} has a non-finite coordinate: {:?}", points[i])));
        }
    }
    let mean = |points: &[[f64; 3]]| -> [f64; 3] {
        let n = points.len() as f64;
        std::array::from_fn(|k| points.iter().map(|p| p[k]).sum::<f64>() / n)
    };
    let (mu_e, mu_g) = (mean(est), mean(gt));
    let mut a = [[0.0; 3]; 3];
    for (e, g) in est.iter().zip(gt) {
        for (r, row) in a.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += (g[r] - mu_g[r]) * (e[c] - mu_e[c]);
            }
        }
    }
    let rot = best_rotation(&a);
    let t: [f64; 3] = std::array::from_fn(|r| mu_g[r] - (0..3).map(|k| rot[r][k] * mu_e[k]).sum::<f64>());
    Ok(Pose([
        [rot[0][0], rot[0][1], rot[0][2], t[0]],
        [rot[1][0], rot[1][1], rot[1][2], t[1]],
        [rot[2][0], rot[2][1], rot[2][2], t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]))
}

/// The proper rotation R maximising `trace(R^T A)`, from the SVD `A = U D V^T` (D sorted
/// descending) by one-sided Jacobi (Hestenes): plane rotations of A's columns until they
/// are mutually orthogonal; then `A V` has columns `sigma_k u_k`. One-sided Jacobi keeps
/// small singular values accurate (Demmel and Veselic, 1992) and converges in a few sweeps.
///
/// U is completed to a right-handed frame: `u_1 = col_1 / |col_1|`, `u_2` = `col_2`
/// orthogonalised against `u_1`, `u_3 = u_1 x u_2`. The third singular value may thus
/// come out with either sign; `U diag(1, 1, det V) V^T` is the best proper rotation in
/// both cases (a sign flip of `u_3` and of the third diagonal entry cancel), which is
/// the Umeyama sign fix. Rank 1 (collinear points): every rotation taking `v_1` to
/// `u_1` is optimal; the smallest one is returned (no twist about the line). Rank 0
/// (all points equal): the identity.
fn best_rotation(a: &M3) -> M3 {
    let mut w = *a; // becomes A V
    let mut v: M3 = IDENTITY3;
    let col = |m: &M3, k: usize| [m[0][k], m[1][k], m[2][k]];
    for _sweep in 0..64 {
        let mut rotated = false;
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let (cp, cq) = (col(&w, p), col(&w, q));
            let (alpha, beta, gamma) = (dot(&cp, &cp), dot(&cq, &cq), dot(&cp, &cq));
            if gamma == 0.0 || gamma.abs() <= 1e-15 * (alpha * beta).sqrt() {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
            let c = 1.0 / (1.0 + t * t).sqrt();
            let s = c * t;
            for m in [&mut w, &mut v] {
                for row in m.iter_mut() {
                    let (x, y) = (row[p], row[q]);
                    row[p] = c * x - s * y;
                    row[q] = s * x + c * y;
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let mut order = [0, 1, 2];
    let norms = [0, 1, 2].map(|k| dot(&col(&w, k), &col(&w, k)));
    order.sort_by(|&i, &j| norms[j].total_cmp(&norms[i]));
    let vs: M3 = std::array::from_fn(|r| order.map(|k| v[r][k]));
    let (c1, c2) = (col(&w, order[0]), col(&w, order[1]));
    let largest = dot(&c1, &c1).sqrt();
    if !(largest > 0.0) {
        return IDENTITY3;
    }
    let u1 = c1.map(|x| x / largest);
    let d = dot(&c2, &u1);
    let r2 = [c2[0] - d * u1[0], c2[1] - d * u1[1], c2[2] - d * u1[2]];
    let n2 = dot(&r2, &r2).sqrt();
    // Singular values this far below the largest are rounding noise: their directions
    // mean nothing, so the input counts as collinear.
    if !(n2 > 1e-12 * largest) {
        return smallest_rotation(&col(&vs, 0), &u1);
    }
    let u2 = r2.map(|x| x / n2);
    let u3 = cross(&u1, &u2);
    let s = if det(&vs) < 0.0 { -1.0 } else { 1.0 };
    std::array::from_fn(|r| std::array::from_fn(|c| u1[r] * vs[c][0] + u2[r] * vs[c][1] + s * u3[r] * vs[c][2]))
}

const IDENTITY3: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// The smallest rotation taking unit vector `a` to unit vector `b` (Rodrigues:
/// `I + [k]x + [k]x^2 / (1 + a.b)` with `k = a x b`); half a turn about an axis
/// orthogonal to `a` when they are opposite.
fn smallest_rotation(a: &[f64; 3], b: &[f64; 3]) -> M3 {
    let c = dot(a, b);
    if c < -1.0 + 1e-12 {
        let n = any_orthogonal(a);
        return std::array::from_fn(|r| std::array::from_fn(|k| 2.0 * n[r] * n[k] - IDENTITY3[r][k]));
    }
    let k = cross(a, b);
    let skew: M3 = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    std::array::from_fn(|r| std::array::from_fn(|j| IDENTITY3[r][j] + skew[r][j] + (0..3).map(|m| skew[r][m] * skew[m][j]).sum::<f64>() / (1.0 + c)))
}

/// A unit vector orthogonal to the unit vector `a`: `a` crossed with the axis it is
/// least aligned with.
fn any_orthogonal(a: &[f64; 3]) -> [f64; 3] {
    let k = (0..3).min_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs())).unwrap_or(0);
    let mut axis = [0.0; 3];
    axis[k] = 1.0;
    let c = cross(a, &axis);
    let n = dot(&c, &c).sqrt();
    c.map(|x| x / n)
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn det(m: &M3) -> f64 {
    dot(&[m[0][0], m[0][1], m[0][2]], &cross(&[m[1][0], m[1][1], m[1][2]], &[m[2][0], m[2][1], m[2][2]]))
}

/// The rotation angle of a pose's 3x3 part in radians, `acos(clamp((trace - 1) / 2))`,
/// exactly as TUM's `compute_angle`. (Near 0 the arc cosine resolves only about
/// `sqrt(2 eps)` = 2e-8 rad: "zero" rotation errors read as ~1e-6 degrees.)
pub fn rotation_angle(pose: &Pose) -> f64 {
    let m = &pose.0;
    ((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// A pose from a translation and a unit quaternion `(qx, qy, qz, qw)` (Hamilton
/// convention, scalar last, as TUM trajectory files store it). The quaternion is
/// normalised first, as TUM's tools do; a zero or non-finite one is refused.
pub fn pose_from_quaternion(t: [f64; 3], q: [f64; 4]) -> Result<Pose> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(n > 1e-12) || !n.is_finite() || !t.iter().all(|v| v.is_finite()) {
        return Err(Error::Config(format!("pose needs a finite translation and a non-zero finite quaternion, got t = {t:?}, q = {q:?}")));
    }
    let [x, y, z, w] = q.map(|v| v / n);
    Ok(Pose([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w), t[0]],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w), t[1]],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y), t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]))
}

/// The summary `trajectory_errors` reports. Distances in metres, angles in degrees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryErrors {
    /// Absolute trajectory error after rigid alignment: RMSE, mean, median (numpy's:
    /// the mean of the two middle values for an even count) and max over frames.
    pub ate_rmse: f64,
    pub ate_mean: f64,
    pub ate_median: f64,
    pub ate_max: f64,
    /// Relative pose error over pairs `(i, i + delta)`: RMSE of the translational and of
    /// the rotational drift.
    pub rpe_translation_rmse: f64,
    pub rpe_rotation_rmse_deg: f64,
    /// Mean over frames of `|t_est_aligned - t_gt|` (equal to `ate_mean`: the same
    /// per-frame distances) and of the angle of `R_gt^T R_est_aligned`.
    pub mean_translation_error: f64,
    pub mean_rotation_error_deg: f64,
    /// Poses compared (estimate / ground-truth pairs), not RPE pairs, which number
    /// `pairs - delta`.
    pub pairs: usize,
    /// The rigid motion taking the estimate's world to the ground truth's
    /// (`align_rigid` of the positions).
    pub alignment: Pose,
}

/// ATE, RPE and the mean per-frame errors of `est` against `gt`, pose `i` against pose
/// `i` (associate them first: `memocc_io::trajectory_files::associate`).
///
/// Refuses different lengths, fewer than 3 poses (the alignment's minimum; RPE alone
/// needs 2), a `rpe_delta` of 0 or not below the length, and non-finite poses (ScanNet
/// writes `-inf` for lost tracking: drop those frames before calling).
pub fn trajectory_errors(est: &[Pose], gt: &[Pose], rpe_delta: usize) -> Result<TrajectoryErrors> {
    if est.len() != gt.len() {
        return Err(Error::Config(format!("trajectories differ in length: {} estimated poses, {} ground-truth poses (associate them first)", est.len(), gt.len())));
    }
    let n = est.len();
    if n < 3 {
        return Err(Error::Config(format!("trajectory errors need at least 3 poses (2 for RPE, 3 for the alignment of ATE), got {n}")));
    }
    if rpe_delta == 0 || rpe_delta >= n {
        return Err(Error::Config(format!("RPE delta must be between 1 and {} (one less than the {n} poses), got {rpe_delta}", n - 1)));
    }
    for (name, poses) in [("estimated", est), ("ground-truth", gt)] {
        if let Some(i) = poses.iter().position(|p| !p.is_finite()) {
            return Err(Error::Config(format!("{name} pose {i} has a non-finite entry (lost tracking?)")));
        }
    }
    let positions = |poses: &[Pose]| poses.iter().map(Pose::translation).collect::<Vec<_>>();
    let alignment = align_rigid(&positions(est), &positions(gt))?;

    let mut distances = Vec::with_capacity(n);
    let mut angle_sum = 0.0;
    for (e, g) in est.iter().zip(gt) {
        let aligned = alignment.mul(e);
        let (a, b) = (aligned.translation(), g.translation());
        distances.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt());
        angle_sum += rotation_angle(&g.rigid_inverse().mul(&aligned));
    }
    let nf = n as f64;
    let mean = distances.iter().sum::<f64>() / nf;
    let rmse = (distances.iter().map(|d| d * d).sum::<f64>() / nf).sqrt();
    let max = distances.iter().copied().fold(0.0, f64::max);
    let mut sorted = distances.clone();
    sorted.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };

    let (mut trans_sq, mut rot_sq) = (0.0, 0.0);
    let rpe_pairs = n - rpe_delta;
    for i in 0..rpe_pairs {
        let j = i + rpe_delta;
        let delta_gt = gt[i].rigid_inverse().mul(&gt[j]);
        let delta_est = est[i].rigid_inverse().mul(&est[j]);
        let e = delta_gt.rigid_inverse().mul(&delta_est);
        let t = e.translation();
        trans_sq += t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
        rot_sq += rotation_angle(&e).powi(2);
    }
    Ok(TrajectoryErrors {
        ate_rmse: rmse,
        ate_mean: mean,
        ate_median: median,
        ate_max: max,
        rpe_translation_rmse: (trans_sq / rpe_pairs as f64).sqrt(),
        rpe_rotation_rmse_deg: (rot_sq / rpe_pairs as f64).sqrt().to_degrees(),
        mean_translation_error: mean,
        mean_rotation_error_deg: (angle_sum / nf).to_degrees(),
        pairs: n,
        alignment,
    })
}
