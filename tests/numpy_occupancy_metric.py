"""Independent numpy implementation of EmbodiedScan's OccupancyMetric, for the tests.

Usage: numpy_occupancy_metric.py NUM_CLASSES GT_1.npy PRED_1.npy [GT_2.npy PRED_2.npy ...]
Prints JSON: per-entry IoU (null where skipped), the mean, and precision/recall/F1.
Written from the benchmark's definition: dense grids, 255 in the ground truth ignored,
counts summed over scenes, entry 0 = occupied vs empty, empty unions skipped, the mean
over kept entries including entry 0. Predictions of 255 (never observed) are empty.
"""
import json
import sys

import numpy as np

num_classes = int(sys.argv[1]) + 1
score = np.zeros((num_classes, 3))
correct = total = 0
for gt_path, pred_path in zip(sys.argv[2::2], sys.argv[3::2]):
    gt = np.load(gt_path).astype(np.int64)
    pred = np.load(pred_path).astype(np.int64)
    pred[pred == 255] = 0
    mask = gt != 255
    g, p = gt[mask], pred[mask]
    correct += int((g == p).sum())
    total += int(mask.sum())
    for j in range(num_classes):
        if j == 0:
            score[j] += [((g != 0) & (p != 0)).sum(), (g != 0).sum(), (p != 0).sum()]
        else:
            score[j] += [((g == j) & (p == j)).sum(), (g == j).sum(), (p == j).sum()]
iou, precision, recall, f1 = [], [], [], []
for tp, gt_count, pred_count in score:
    union = gt_count + pred_count - tp
    iou.append(None if union == 0 else tp / union)
    precision.append(None if pred_count == 0 else tp / pred_count)
    recall.append(None if gt_count == 0 else tp / gt_count)
    f1.append(None if gt_count + pred_count == 0 else 2 * tp / (gt_count + pred_count))
kept = [v for v in iou if v is not None]
print(json.dumps({"iou": iou, "mean": sum(kept) / len(kept), "precision": precision, "recall": recall,
                  "f1": f1, "accuracy": correct / total}))
