//! The EmbodiedScan occupancy metric on cases counted by hand.

use memocc_core::metrics::{dense_ground_truth, OccupancyCounts};

#[test]
fn hand_counted_scene() {
    // Two classes. Voxel: ground truth / prediction.
    // v0: 1/1  v1: 1/2  v2: 2/2  v3: 0/1  v4: 0/0  v5: 2/0  v6: 255/1 (ignored)
    let gt = [1, 1, 2, 0, 0, 2, 255];
    let pred = [1, 2, 2, 1, 0, 0, 1];
    let mut c = OccupancyCounts::new(2);
    c.add(&gt, &pred).unwrap();
    // Geometry: gt occupied {0,1,2,5}, pred occupied {0,1,2,3}: tp 3, union 5.
    // Class 1: gt {0,1}, pred {0,3}: tp 1, union 3. Class 2: gt {2,5}, pred {1,2}: tp 1, union 3.
    assert_eq!(c.tp, vec![3, 1, 1]);
    assert_eq!(c.gt, vec![4, 2, 2]);
    assert_eq!(c.pred, vec![4, 2, 2]);
    assert_eq!(c.iou(), vec![Some(3.0 / 5.0), Some(1.0 / 3.0), Some(1.0 / 3.0)]);
    assert!((c.mean_iou() - (0.6 + 2.0 / 3.0) / 3.0).abs() < 1e-12);
}

#[test]
fn empty_classes_are_skipped_and_counts_sum_over_scenes() {
    let mut c = OccupancyCounts::new(3);
    // Scene A: class 1 perfect, one voxel; class 3 absent everywhere.
    c.add(&[1, 0], &[1, 0]).unwrap();
    // Scene B: class 2 predicted where gt is class 1.
    c.add(&[1, 0, 0], &[2, 0, 0]).unwrap();
    // Summed: geometry tp 2 / union 2; class 1 tp 1 / union 2; class 2 tp 0 / union 1; class 3 skipped.
    assert_eq!(c.iou(), vec![Some(1.0), Some(0.5), Some(0.0), None]);
    assert!((c.mean_iou() - 0.5).abs() < 1e-12, "mean over kept entries, entry 0 included: {}", c.mean_iou());
    // Averaging per scene would give a different number: the metric must not.
    let (mut a, mut b) = (OccupancyCounts::new(3), OccupancyCounts::new(3));
    a.add(&[1, 0], &[1, 0]).unwrap();
    b.add(&[1, 0, 0], &[2, 0, 0]).unwrap();
    assert!(((a.mean_iou() + b.mean_iou()) / 2.0 - c.mean_iou()).abs() > 0.05);
}

#[test]
fn unobserved_counts_as_empty_and_unknown_class_as_occupied_only() {
    let mut c = OccupancyCounts::new(2);
    // pred 255 (never observed) = empty; pred 3 (= K + 1, occupied, class unknown).
    c.add(&[1, 2, 0], &[255, 3, 3]).unwrap();
    assert_eq!(c.tp, vec![1, 0, 0]);
    assert_eq!(c.gt, vec![2, 1, 1]);
    assert_eq!(c.pred, vec![2, 0, 0]);
}

#[test]
fn dense_ground_truth_from_rows_and_mask() {
    let rows = [[0, 0, 1, 5], [1, 1, 0, 2]];
    let dense = dense_ground_truth([2, 2, 2], &rows, None).unwrap();
    assert_eq!(dense, vec![0, 5, 0, 0, 0, 0, 2, 0]);
    let mask = [true, true, false, true, true, true, true, false];
    let masked = dense_ground_truth([2, 2, 2], &rows, Some(&mask)).unwrap();
    assert_eq!(masked, vec![0, 5, 255, 0, 0, 0, 2, 255]);
    assert!(dense_ground_truth([2, 2, 2], &[[2, 0, 0, 1]], None).unwrap_err().to_string().contains("outside"));
    assert!(dense_ground_truth([2, 2, 2], &rows, Some(&mask[..3])).is_err());
}

#[test]
fn precision_recall_f1_dice_and_accuracy_by_hand() {
    // Class 1: gt {0,1,2}, pred {0,1,3}: tp 2 -> precision 2/3, recall 2/3, F1 = Dice = 2/3.
    // Class 2: gt {3}, pred {2}: tp 0 -> all 0.
    let mut c = OccupancyCounts::new(2);
    c.add(&[1, 1, 1, 2, 0], &[1, 1, 2, 1, 0]).unwrap();
    let s = c.scores();
    assert_eq!((s[1].precision, s[1].recall, s[1].f1, s[1].dice), (Some(2.0 / 3.0), Some(2.0 / 3.0), Some(2.0 / 3.0), Some(2.0 / 3.0)));
    assert_eq!((s[2].precision, s[2].recall, s[2].f1), (Some(0.0), Some(0.0), Some(0.0)));
    // Geometry: all four occupied voxels predicted occupied.
    assert_eq!((s[0].precision, s[0].recall), (Some(1.0), Some(1.0)));
    assert_eq!(c.accuracy(), 3.0 / 5.0);
    let mut merged = OccupancyCounts::new(2);
    merged.merge(&c);
    merged.merge(&c);
    assert_eq!(merged.tp, vec![8, 4, 0]);
    assert_eq!(merged.accuracy(), 3.0 / 5.0);
}

#[test]
fn error_propagation_and_flicker_by_hand() {
    use memocc_core::metrics::ContinuousEval;
    // Four voxels, truth [1, 1, 2, 0]. Step 0 sees voxels 0-2; step 1 sees 0-3.
    let mut e = ContinuousEval::new(2, vec![1, 1, 2, 0]);
    e.step(&[2, 1, 1, 255], &[true, true, true, false]).unwrap(); // 0 and 2 wrong, 3 unobserved
    e.step(&[1, 1, 1, 0], &[true, true, true, true]).unwrap(); // 0 fixed, 2 still wrong
    // Wrong at t-1 and visible at t: voxels 0 and 2 (3 was unobserved, not wrong); still wrong: 2.
    assert_eq!((e.wrong_before, e.still_wrong), (2, 1));
    assert_eq!(e.error_propagation_rate(), 0.5);
    // Observed at both steps: 0, 1, 2; changed: 0.
    assert_eq!((e.observed_pairs, e.changed), (3, 1));
    assert!((e.flicker() - 1.0 / 3.0).abs() < 1e-12);
    // Step 1 mIoU over the OR of the masks (all four voxels): geometry 3/3... recomputed.
    let mut c = OccupancyCounts::new(2);
    c.add(&[1, 1, 2, 0], &[1, 1, 1, 0]).unwrap();
    assert_eq!(e.miou_per_step[1], c.mean_iou());
    assert!(e.step(&[0; 3], &[true; 3]).is_err());
}

#[test]
fn a_changed_truth_scores_each_step_against_the_scene_as_it_was() {
    use memocc_core::metrics::ContinuousEval;
    // Voxel 0 holds class 1 until an object moves away before step 2 (truth 0 after);
    // voxel 1 is always class 2.
    let mut e = ContinuousEval::new(2, vec![1, 2]);
    e.step(&[1, 2], &[true, true]).unwrap();
    e.step(&[1, 1], &[true, true]).unwrap(); // voxel 1 flickers to a wrong label
    e.change_truth(vec![0, 2]).unwrap();
    e.step(&[0, 1], &[true, true]).unwrap(); // voxel 0 follows the move; voxel 1 still wrong
    // Wrong at t-1 (judged by the truth of t-1) and seen at t: voxel 1 at steps 1 -> 2
    // only; voxel 0's label 1 at step 1 was right then, so it is no error that survived.
    assert_eq!((e.wrong_before, e.still_wrong), (1, 1));
    // Pairs: step 0 -> 1 both voxels (voxel 1 changed); step 1 -> 2 voxel 1 only, since
    // voxel 0's truth changed and its label change is the map following the scene.
    assert_eq!((e.observed_pairs, e.changed), (3, 1));
    assert_eq!(e.miou_per_step.len(), 3);
    assert!(e.change_truth(vec![0]).is_err(), "a truth of another size is refused");
}
