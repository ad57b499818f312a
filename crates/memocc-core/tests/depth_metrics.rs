//! Depth-map errors over pixels valid in both maps, per image and summed over a sequence.

use memocc_core::{depth_errors, DepthAccumulator};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn a_constant_offset_gives_that_offset_and_the_hand_computed_rel() {
    let gt: Vec<f32> = vec![1.0, 2.0, 4.0, 0.5];
    let est: Vec<f32> = gt.iter().map(|g| g + 0.05).collect();
    let e = depth_errors(&est, &gt).unwrap();
    // f32 inputs: 0.05 is represented to about 1e-8.
    assert!(close(e.rmse, 0.05, 1e-6) && close(e.mae, 0.05, 1e-6), "{e:?}");
    let rel = (0.05 / 1.0 + 0.05 / 2.0 + 0.05 / 4.0 + 0.05 / 0.5) / 4.0; // 0.04375
    assert!(close(e.rel, rel, 1e-6), "REL {} != {rel}", e.rel);
    assert_eq!(e.pixels, 4);
    // RMSE and MAE part ways as soon as the errors differ: errors 0 and 0.1.
    let e = depth_errors(&[1.0, 2.1], &[1.0, 2.0]).unwrap();
    assert!(close(e.mae, 0.05, 1e-6) && close(e.rmse, (0.01f64 / 2.0).sqrt(), 1e-6), "{e:?}");
}

#[test]
fn pixels_invalid_in_either_map_are_left_out() {
    let gt = [1.0, 0.0, 2.0, f32::NAN, 3.0, 1.0, f32::INFINITY, -1.0];
    let est = [1.1, 5.0, 0.0, 9.0, 3.3, f32::NAN, 1.0, 1.0];
    // Only pixels 0 (error 0.1) and 4 (error 0.3) are valid in both.
    let e = depth_errors(&est, &gt).unwrap();
    assert_eq!(e.pixels, 2, "{e:?}");
    assert!(close(e.mae, 0.2, 1e-6), "MAE {}", e.mae);
    assert!(close(e.rmse, ((0.01 + 0.09) / 2.0f64).sqrt(), 1e-6), "RMSE {}", e.rmse);
    assert!(close(e.rel, (0.1 / 1.0 + 0.3 / 3.0) / 2.0, 1e-6), "REL {}", e.rel);
}

#[test]
fn different_sizes_and_no_valid_pixel_are_refused() {
    let m = depth_errors(&[1.0, 2.0], &[1.0, 2.0, 3.0]).unwrap_err().to_string();
    assert!(m.contains("differ in size") && m.contains('2') && m.contains('3'), "{m}");
    let m = depth_errors(&[0.0, 1.0], &[1.0, 0.0]).unwrap_err().to_string();
    assert!(m.contains("no pixel is valid"), "{m}");
    let m = DepthAccumulator::new().finish().unwrap_err().to_string();
    assert!(m.contains("no pixel is valid"), "{m}");
    let mut acc = DepthAccumulator::new();
    assert!(acc.add(&[1.0], &[1.0, 1.0]).is_err());
    assert_eq!((acc.images(), acc.pixels()), (0, 0), "a refused image must not count");
}

#[test]
fn the_accumulator_over_two_images_equals_one_image_made_of_both() {
    // Uneven valid counts, so a mean of per-image means would differ from the pooled one.
    let (gt_a, est_a) = (vec![1.0f32, 2.0, 3.0, 0.0], vec![1.2f32, 2.0, 3.1, 7.0]);
    let (gt_b, est_b) = (vec![0.5f32, 4.0], vec![0.4f32, 4.4]);
    let mut acc = DepthAccumulator::new();
    assert_eq!(acc.add(&est_a, &gt_a).unwrap(), 3);
    assert_eq!(acc.add(&est_b, &gt_b).unwrap(), 2);
    let summed = acc.finish().unwrap();
    let joined = depth_errors(&[est_a.clone(), est_b.clone()].concat(), &[gt_a.clone(), gt_b.clone()].concat()).unwrap();
    assert_eq!(summed.pixels, 5);
    for (name, s, j) in [("rmse", summed.rmse, joined.rmse), ("mae", summed.mae, joined.mae), ("rel", summed.rel, joined.rel)] {
        assert!(close(s, j, 1e-12), "{name}: accumulated {s} != joined {j}");
    }
    let mean_of_means = (depth_errors(&est_a, &gt_a).unwrap().mae + depth_errors(&est_b, &gt_b).unwrap().mae) / 2.0;
    assert!(!close(summed.mae, mean_of_means, 1e-3), "pixels, not images, must be averaged");
    // Merging another accumulator is the same as adding its images.
    let (mut left, mut right) = (DepthAccumulator::new(), DepthAccumulator::new());
    left.add(&est_a, &gt_a).unwrap();
    right.add(&est_b, &gt_b).unwrap();
    left.merge(&right);
    assert_eq!(left.finish().unwrap(), summed);
    assert_eq!(left.images(), 2);
    // A blank image is accepted in a sequence and changes nothing but the image count.
    acc.add(&[0.0; 3], &[1.0; 3]).unwrap();
    assert_eq!(acc.finish().unwrap(), summed);
}
