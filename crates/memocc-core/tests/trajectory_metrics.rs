//! ATE / RPE (TUM RGB-D benchmark conventions) on trajectories with a known answer:
//! exact rigid copies, hand-computed perturbations, degenerate geometry, and the
//! alignment against the rotation that generated random point sets.

use memocc_core::trajectory::{pose_from_quaternion, rotation_angle};
use memocc_core::{align_rigid, trajectory_errors, Pose};

/// Deterministic generator (64-bit LCG, high bits): no `rand` crate.
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

/// Rotation by `angle` radians about `axis` (Rodrigues) with translation `t`.
fn rigid(axis: [f64; 3], angle: f64, t: [f64; 3]) -> Pose {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let half = angle / 2.0;
    let s = half.sin() / n;
    pose_from_quaternion(t, [axis[0] * s, axis[1] * s, axis[2] * s, half.cos()]).unwrap()
}

/// A camera path that turns and climbs: positions span 3D, orientations vary.
fn path(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|i| {
            let a = i as f64 * 0.3;
            rigid([0.2, 1.0, 0.1], a, [2.0 * a.cos(), 0.1 * i as f64, 1.5 * a.sin()])
        })
        .collect()
}

fn max_abs_diff(a: &Pose, b: &Pose) -> f64 {
    a.0.iter().flatten().zip(b.0.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn assert_proper_rotation(p: &Pose) {
    let r = |i: usize, j: usize| p.0[i][j];
    for i in 0..3 {
        for j in 0..3 {
            let d: f64 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((d - want).abs() < 1e-12, "R^T R [{i}][{j}] = {d}, not {want}: {p:?}");
        }
    }
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    assert!((det - 1.0).abs() < 1e-12, "det R = {det}, not +1: {p:?}");
}

#[test]
fn a_rigid_copy_has_zero_error_and_the_inverse_motion_as_alignment() {
    let gt = path(12);
    let motion = rigid([1.0, -0.5, 0.3], 0.7, [0.4, -1.2, 2.5]);
    let est: Vec<Pose> = gt.iter().map(|p| motion.mul(p)).collect();
    let e = trajectory_errors(&est, &gt, 1).unwrap();
    for (name, v) in [("ate_rmse", e.ate_rmse), ("ate_max", e.ate_max), ("rpe_translation", e.rpe_translation_rmse), ("mean_translation", e.mean_translation_error)] {
        assert!(v < 1e-9, "{name} = {v}");
    }
    // acos resolves about 2e-8 rad near 0: "zero" reads as ~1e-6 degrees.
    assert!(e.rpe_rotation_rmse_deg < 1e-5 && e.mean_rotation_error_deg < 1e-5, "{e:?}");
    let d = max_abs_diff(&e.alignment, &motion.rigid_inverse());
    assert!(d < 1e-9, "alignment differs from the inverse motion by {d}: {:?}", e.alignment);
    assert_eq!(e.pairs, 12);
}

#[test]
fn a_constant_offset_is_absorbed_but_known_perturbations_are_not() {
    let gt = path(10);
    let shifted: Vec<Pose> = gt.iter().map(|p| rigid([0.0, 0.0, 1.0], 0.0, [0.1, 0.0, 0.0]).mul(p)).collect();
    let e = trajectory_errors(&shifted, &gt, 1).unwrap();
    assert!(e.ate_rmse < 1e-9, "a 0.1 m offset along x survived the alignment: {e:?}");
    assert!((e.alignment.0[0][3] + 0.1).abs() < 1e-9, "alignment should shift back by -0.1 m in x: {:?}", e.alignment);

    // Known perturbations the alignment cannot absorb: positions +-x, +-y, +-2z and two
    // at the origin; the two x frames pushed outwards by d, the two origin frames by +-f
    // along y. The displacements sum to zero and each is parallel to its lever arm (or
    // has none), so the cross-covariance stays diagonal and positive: the optimal
    // alignment is the identity, and the per-frame errors are [d, d, 0, 0, 0, 0, f, f].
    let (d, f) = (0.05, 0.08);
    let gt: Vec<Pose> = [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0], [0.0; 3], [0.0; 3]]
        .iter()
        .map(|&t| rigid([0.0, 0.0, 1.0], 0.0, t))
        .collect();
    let mut est = gt.clone();
    est[0].0[0][3] -= d;
    est[1].0[0][3] += d;
    est[6].0[1][3] += f;
    est[7].0[1][3] -= f;
    let e = trajectory_errors(&est, &gt, 1).unwrap();
    let want_rmse = ((2.0 * d * d + 2.0 * f * f) / 8.0_f64).sqrt();
    assert!((e.ate_rmse - want_rmse).abs() < 1e-12, "ATE RMSE {} != {want_rmse}", e.ate_rmse);
    assert!((e.ate_mean - (2.0 * d + 2.0 * f) / 8.0).abs() < 1e-12, "ATE mean {}", e.ate_mean);
    assert!((e.ate_max - f).abs() < 1e-12, "ATE max {}", e.ate_max);
    // Sorted [0, 0, 0, 0, d, d, f, f]: numpy's median of an even count is (0 + d) / 2.
    assert!((e.ate_median - d / 2.0).abs() < 1e-12, "ATE median {}", e.ate_median);
    assert!(max_abs_diff(&e.alignment, &Pose::IDENTITY) < 1e-12, "{:?}", e.alignment);
}

#[test]
fn rpe_of_a_known_per_step_error_matches_the_hand_computation() {
    // Ground truth steps 1 m along z per frame; the estimate steps 1.02 m: each relative
    // motion is 0.02 m too long, so E = (dQ)^-1 dP is a 0.02 m translation, delta 1.
    // Over delta 2 the drift doubles.
    let n = 8;
    let gt: Vec<Pose> = (0..n).map(|i| rigid([0.0, 1.0, 0.0], 0.0, [0.0, 0.0, i as f64])).collect();
    let est: Vec<Pose> = (0..n).map(|i| rigid([0.0, 1.0, 0.0], 0.0, [0.0, 0.0, 1.02 * i as f64])).collect();
    let e1 = trajectory_errors(&est, &gt, 1).unwrap();
    assert!((e1.rpe_translation_rmse - 0.02).abs() < 1e-12, "RPE(1) {}", e1.rpe_translation_rmse);
    let e2 = trajectory_errors(&est, &gt, 2).unwrap();
    assert!((e2.rpe_translation_rmse - 0.04).abs() < 1e-12, "RPE(2) {}", e2.rpe_translation_rmse);

    // A rotational drift: the estimate turns 1 degree per frame more than the truth
    // (about the camera's own y axis), so every relative motion is 1 degree off and the
    // rotation RPE is exactly 1 degree; the ground truth moves straight, the estimate's
    // extra turn also bends its path, which must not leak into the rotational part.
    let step = |extra: f64| rigid([0.0, 1.0, 0.0], (5.0 + extra).to_radians(), [0.0, 0.0, 0.5]);
    let walk = |s: Pose| (0..n).scan(Pose::IDENTITY, move |p, _| { let q = *p; *p = p.mul(&s); Some(q) }).collect::<Vec<_>>();
    let (gt, est) = (walk(step(0.0)), walk(step(1.0)));
    let e = trajectory_errors(&est, &gt, 1).unwrap();
    assert!((e.rpe_rotation_rmse_deg - 1.0).abs() < 1e-9, "RPE rotation {} deg", e.rpe_rotation_rmse_deg);
    // By hand: dQ = [R(5) | t], dP = [R(6) | t], E = dQ^-1 dP = [R(1) | R(5)^T (t - t)]: no translation.
    assert!(e.rpe_translation_rmse < 1e-12, "RPE translation {}", e.rpe_translation_rmse);
}

#[test]
fn rotation_errors_in_degrees_on_a_hand_built_case() {
    // Positions identical (so the alignment is the identity), orientations off by 10
    // degrees about x on every other frame: mean rotation error = 5 degrees.
    let positions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let gt: Vec<Pose> = positions.iter().map(|&t| rigid([0.0, 0.0, 1.0], 0.3, t)).collect();
    let est: Vec<Pose> = gt
        .iter()
        .enumerate()
        .map(|(i, g)| {
            // A pure rotation on the right turns the camera in place: the position stays.
            if i % 2 == 1 { g.mul(&rigid([1.0, 0.0, 0.0], 10f64.to_radians(), [0.0; 3])) } else { *g }
        })
        .collect();
    let e = trajectory_errors(&est, &gt, 1).unwrap();
    assert!((e.mean_rotation_error_deg - 5.0).abs() < 1e-9, "mean rotation error {}", e.mean_rotation_error_deg);
    // Every consecutive pair has one frame off by 10 degrees: each relative rotation is
    // off by exactly 10 degrees (a rotation about the camera's x on one side only).
    assert!((e.rpe_rotation_rmse_deg - 10.0).abs() < 1e-9, "RPE rotation {}", e.rpe_rotation_rmse_deg);
    assert!(e.ate_rmse < 1e-12);
    // The angle formula itself, against the angle a rotation was built with.
    assert!((rotation_angle(&rigid([0.3, 0.4, 0.5], 1.0, [0.0; 3])) - 1.0).abs() < 1e-12);
    assert!((rotation_angle(&rigid([0.0, 0.0, 1.0], std::f64::consts::PI, [0.0; 3])) - std::f64::consts::PI).abs() < 1e-7);
}

#[test]
fn degenerate_positions_still_give_a_proper_rotation() {
    // Collinear (a straight corridor walk), coplanar-after-reflection, and all-equal.
    let line: Vec<[f64; 3]> = (0..6).map(|i| [0.5 * i as f64, 0.25 * i as f64, -0.1 * i as f64]).collect();
    let motion = rigid([0.3, 0.9, -0.2], 1.1, [1.0, 2.0, 3.0]);
    let apply = |p: &[f64; 3]| -> [f64; 3] {
        std::array::from_fn(|r| (0..3).map(|k| motion.0[r][k] * p[k]).sum::<f64>() + motion.0[r][3])
    };
    let moved: Vec<[f64; 3]> = line.iter().map(apply).collect();
    let a = align_rigid(&moved, &line).unwrap();
    assert_proper_rotation(&a);
    // Whatever the rotation about the line, the points land on their truth.
    for (m, l) in moved.iter().zip(&line) {
        let back: [f64; 3] = std::array::from_fn(|r| (0..3).map(|k| a.0[r][k] * m[k]).sum::<f64>() + a.0[r][3]);
        let d = (0..3).map(|k| (back[k] - l[k]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-9, "collinear point misplaced by {d}");
    }
    // Along a shifted copy of the line the smallest rotation is none: no twist invented.
    let shifted: Vec<[f64; 3]> = line.iter().map(|p| [p[0] + 0.3, p[1], p[2] - 0.2]).collect();
    let a = align_rigid(&shifted, &line).unwrap();
    let mut want = Pose::IDENTITY;
    (want.0[0][3], want.0[2][3]) = (-0.3, 0.2);
    assert!(max_abs_diff(&a, &want) < 1e-12, "collinear shift should align by a pure translation: {a:?}");
    // A non-planar set and its mirror image: a reflection would fit exactly, the best
    // proper rotation cannot (the sign fix must choose it, not the reflection).
    let cloud: Vec<[f64; 3]> = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.5], [1.0, 1.0, 1.0]];
    let mirrored: Vec<[f64; 3]> = cloud.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    assert_proper_rotation(&align_rigid(&mirrored, &cloud).unwrap());
    // Coplanar points: the rotation is still unique, and recovered.
    let plane: Vec<[f64; 3]> = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 1.0, 0.0], [3.0, -1.0, 0.0]];
    let a = align_rigid(&plane, &plane.iter().map(apply).collect::<Vec<_>>()).unwrap();
    assert!(max_abs_diff(&a, &motion) < 1e-9, "coplanar alignment {a:?} is not {motion:?}");
    let same = vec![[1.0, 2.0, 3.0]; 4];
    let a = align_rigid(&same, &same).unwrap();
    assert_proper_rotation(&a);
    assert!(max_abs_diff(&a, &Pose::IDENTITY) < 1e-12, "all-equal points should align by the identity: {a:?}");
}

#[test]
fn alignment_recovers_the_generating_rotation_of_random_point_sets() {
    let mut rng = Lcg(0x5eed);
    for trial in 0..200 {
        let n = 3 + (trial % 20);
        let axis = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let motion = rigid(axis, rng.range(-3.1, 3.1), [rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(-5.0, 5.0)]);
        let est: Vec<[f64; 3]> = (0..n).map(|_| [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)]).collect();
        let gt: Vec<[f64; 3]> = est
            .iter()
            .map(|p| std::array::from_fn(|r| (0..3).map(|k| motion.0[r][k] * p[k]).sum::<f64>() + motion.0[r][3]))
            .collect();
        let a = align_rigid(&est, &gt).unwrap();
        assert_proper_rotation(&a);
        let d = max_abs_diff(&a, &motion);
        assert!(d < 1e-9, "trial {trial} ({n} points): alignment off by {d}\n got {a:?}\nwant {motion:?}");
    }
}

#[test]
fn bad_inputs_are_refused_with_the_reason() {
    let gt = path(5);
    let msg = |r: memocc_core::Result<memocc_core::TrajectoryErrors>| r.unwrap_err().to_string();
    assert!(msg(trajectory_errors(&gt[..4], &gt, 1)).contains("differ in length"));
    assert!(msg(trajectory_errors(&gt[..2], &gt[..2], 1)).contains("at least 3"));
    assert!(msg(trajectory_errors(&gt, &gt, 0)).contains("RPE delta"));
    assert!(msg(trajectory_errors(&gt, &gt, 5)).contains("RPE delta"));
    let mut lost = gt.clone();
    lost[3].0[1][3] = f64::NEG_INFINITY;
    let m = msg(trajectory_errors(&lost, &gt, 1));
    assert!(m.contains("estimated pose 3") && m.contains("non-finite"), "{m}");
    let m = align_rigid(&[[0.0; 3]; 2], &[[0.0; 3]; 2]).unwrap_err().to_string();
    assert!(m.contains("at least 3"), "{m}");
    let m = align_rigid(&[[0.0; 3], [1.0; 3], [f64::NAN; 3]], &[[0.0; 3]; 3]).unwrap_err().to_string();
    assert!(m.contains("estimated position 2"), "{m}");
}
