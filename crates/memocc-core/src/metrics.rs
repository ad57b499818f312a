//! Evaluation as the EmbodiedScan benchmark scores it (`OccupancyMetric`): dense ground
//! truth from `occupancy.npy` rows, voxels outside the visibility mask set to 255 and
//! ignored, counts summed over the whole dataset (not averaged per scene), entry 0 the
//! geometric IoU (occupied vs empty), entries with a zero union skipped, and the mean
//! taken over every entry kept, entry 0 included.

use crate::{Error, Result};

/// Ground-truth label meaning "outside the visibility mask: ignore".
pub const IGNORED: u8 = 255;

/// A dense label grid from EmbodiedScan `(ix, iy, iz, label)` rows: 0 where no row is,
/// 255 where `visible` (if given) is false.
pub fn dense_ground_truth(dims: [u32; 3], rows: &[[i64; 4]], visible: Option<&[bool]>) -> Result<Vec<u8>> {
    let n = dims.iter().map(|&d| d as usize).product();
    let mut dense = vec![0u8; n];
    for (r, row) in rows.iter().enumerate() {
        let inside = (0..3).all(|a| row[a] >= 0 && row[a] < dims[a] as i64);
        if !inside || !(0..=254).contains(&row[3]) {
            return Err(Error::Config(format!("occupancy row {r} {row:?} lies outside a {dims:?} grid or has a label outside 0..=254")));
        }
        dense[((row[0] as usize * dims[1] as usize) + row[1] as usize) * dims[2] as usize + row[2] as usize] = row[3] as u8;
    }
    if let Some(mask) = visible {
        if mask.len() != n {
            return Err(Error::Config(format!("visibility mask has {} voxels, the grid {n}", mask.len())));
        }
        for (d, &m) in dense.iter_mut().zip(mask) {
            if !m {
                *d = IGNORED;
            }
        }
    }
    Ok(dense)
}

/// True positives, ground-truth and predicted counts per entry 0..=K (entry 0: geometry).
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyCounts {
    pub tp: Vec<u64>,
    pub gt: Vec<u64>,
    pub pred: Vec<u64>,
    /// Voxels inside the mask whose predicted label equals the true one, and all of them.
    pub correct: u64,
    pub evaluated: u64,
}

/// Per-entry scores derived from the counts (None where undefined: nothing predicted
/// for precision, nothing true for recall, neither for F1).
#[derive(Clone, Debug, PartialEq)]
pub struct EntryScores {
    pub iou: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// F1 of the voxel sets; for sets it equals the Dice coefficient 2|A∩B| / (|A|+|B|).
    pub f1: Option<f64>,
    pub dice: Option<f64>,
}

impl OccupancyCounts {
    pub fn new(classes: u32) -> Self {
        let n = classes as usize + 1;
        OccupancyCounts { tp: vec![0; n], gt: vec![0; n], pred: vec![0; n], correct: 0, evaluated: 0 }
    }

    pub fn classes(&self) -> u32 {
        self.tp.len() as u32 - 1
    }

    /// Add one scene. `pred` is memocc's dense labels: 255 ("never observed") is absent
    /// from a prediction's occupancy rows, so it counts as empty; K + 1 ("occupied,
    /// unknown class") counts as occupied but matches no class.
    pub fn add(&mut self, gt: &[u8], pred: &[u8]) -> Result<()> {
        if gt.len() != pred.len() {
            return Err(Error::Config(format!("ground truth has {} voxels, the prediction {}", gt.len(), pred.len())));
        }
        let k = self.classes() as usize;
        for (&g, &p) in gt.iter().zip(pred) {
            if g == IGNORED {
                continue;
            }
            let p = if p == IGNORED { 0 } else { p };
            self.evaluated += 1;
            self.correct += (g == p) as u64;
            let (g_occ, p_occ) = (g != 0, p != 0);
            self.tp[0] += (g_occ && p_occ) as u64;
            self.gt[0] += g_occ as u64;
            self.pred[0] += p_occ as u64;
            if (1..=k).contains(&(g as usize)) {
                self.gt[g as usize] += 1;
                self.tp[g as usize] += (g == p) as u64;
            }
            if (1..=k).contains(&(p as usize)) {
                self.pred[p as usize] += 1;
            }
        }
        Ok(())
    }

    /// Sum another set of counts into this one (counts add over scenes).
    pub fn merge(&mut self, other: &OccupancyCounts) {
        for j in 0..self.tp.len().min(other.tp.len()) {
            self.tp[j] += other.tp[j];
            self.gt[j] += other.gt[j];
            self.pred[j] += other.pred[j];
        }
        self.correct += other.correct;
        self.evaluated += other.evaluated;
    }

    /// Precision, recall, F1 and Dice per entry (entry 0: occupied vs empty).
    pub fn scores(&self) -> Vec<EntryScores> {
        let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
        self.iou()
            .into_iter()
            .enumerate()
            .map(|(j, iou)| {
                let (tp, gt, pred) = (self.tp[j], self.gt[j], self.pred[j]);
                let dice = ratio(2 * tp, gt + pred);
                EntryScores { iou, precision: ratio(tp, pred), recall: ratio(tp, gt), f1: dice, dice }
            })
            .collect()
    }

    /// Macro average of a score over the entries where it is defined (entry 0 included,
    /// as the mean IoU).
    pub fn macro_average(&self, score: impl Fn(&EntryScores) -> Option<f64>) -> f64 {
        let kept: Vec<f64> = self.scores().iter().filter_map(score).collect();
        kept.iter().sum::<f64>() / kept.len().max(1) as f64
    }

    /// Share of evaluated voxels whose label is right.
    pub fn accuracy(&self) -> f64 {
        self.correct as f64 / self.evaluated.max(1) as f64
    }

    /// IoU per entry, None where the union is empty (EmbodiedScan skips those).
    pub fn iou(&self) -> Vec<Option<f64>> {
        (0..self.tp.len())
            .map(|j| {
                let union = self.gt[j] + self.pred[j] - self.tp[j];
                (union > 0).then(|| self.tp[j] as f64 / union as f64)
            })
            .collect()
    }

    /// The reported mean: over every entry with a non-empty union, entry 0 included.
    pub fn mean_iou(&self) -> f64 {
        let kept: Vec<f64> = self.iou().into_iter().flatten().collect();
        if kept.is_empty() {
            f64::NAN
        } else {
            kept.iter().sum::<f64>() / kept.len() as f64
        }
    }
}

/// 2D segmentation counts, summed over images (not averaged per image): per class
/// 1..=K the true positives, ground-truth and predicted pixels, over the pixels whose
/// ground truth is not void (0). Index 0 of the vectors is void and stays 0.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentationCounts {
    pub tp: Vec<u64>,
    pub gt: Vec<u64>,
    pub pred: Vec<u64>,
    /// Non-void ground-truth pixels predicted right, and all non-void ones.
    pub correct: u64,
    pub evaluated: u64,
}

impl SegmentationCounts {
    pub fn new(classes: u32) -> Self {
        let n = classes as usize + 1;
        SegmentationCounts { tp: vec![0; n], gt: vec![0; n], pred: vec![0; n], correct: 0, evaluated: 0 }
    }

    pub fn classes(&self) -> u32 {
        self.tp.len() as u32 - 1
    }

    /// Add one image. A ground-truth id above K is an error (the wrong label space, or
    /// raw ids that needed a table); a predicted 0 or id above K on a labelled pixel is
    /// simply wrong, counted for no class.
    pub fn add(&mut self, gt: &[u16], pred: &[u16]) -> Result<()> {
        if gt.len() != pred.len() {
            return Err(Error::Config(format!("ground truth has {} pixels, the prediction {}", gt.len(), pred.len())));
        }
        let k = self.classes() as usize;
        if let Some(&bad) = gt.iter().find(|&&g| g as usize > k) {
            return Err(Error::Config(format!("ground-truth id {bad} is outside the {k} classes of the label space")));
        }
        for (&g, &p) in gt.iter().zip(pred) {
            if g == 0 {
                continue;
            }
            let (g, p) = (g as usize, p as usize);
            self.evaluated += 1;
            self.gt[g] += 1;
            if (1..=k).contains(&p) {
                self.pred[p] += 1;
            }
            if g == p {
                self.tp[g] += 1;
                self.correct += 1;
            }
        }
        Ok(())
    }

    /// Scores per class (index 0: void, all None). IoU is None where neither side has
    /// the class; precision None where it is never predicted, recall where never true.
    pub fn scores(&self) -> Vec<EntryScores> {
        let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
        (0..self.tp.len())
            .map(|j| {
                let (tp, gt, pred) = (self.tp[j], self.gt[j], self.pred[j]);
                let union = gt + pred - tp;
                let dice = ratio(2 * tp, gt + pred);
                EntryScores { iou: ratio(tp, union), precision: ratio(tp, pred), recall: ratio(tp, gt), f1: dice, dice }
            })
            .collect()
    }

    /// Macro average over the classes present on either side (non-empty union); an
    /// undefined precision or recall there (never predicted, never true) counts as 0, so
    /// a class that is missed or hallucinated lowers the mean instead of vanishing.
    pub fn macro_average(&self, score: impl Fn(&EntryScores) -> Option<f64>) -> Option<f64> {
        let kept: Vec<f64> = self.scores().iter().filter(|s| s.iou.is_some()).map(|s| score(s).unwrap_or(0.0)).collect();
        (!kept.is_empty()).then(|| kept.iter().sum::<f64>() / kept.len() as f64)
    }

    pub fn mean_iou(&self) -> Option<f64> {
        self.macro_average(|s| s.iou)
    }

    /// Share of non-void ground-truth pixels predicted right.
    pub fn pixel_accuracy(&self) -> Option<f64> {
        (self.evaluated > 0).then(|| self.correct as f64 / self.evaluated as f64)
    }
}

/// Continuous evaluation over a sequence (docs/ARCHITECTURE.md section 8): the occupancy metric at
/// every step over the OR of the visibility masks so far, the error propagation rate and
/// the flicker. Feed the labels after each step with that step's visibility mask.
#[derive(Clone, Debug)]
pub struct ContinuousEval {
    classes: u32,
    truth: Vec<u8>,
    /// The truth of the previous step, when the scene changed since.
    truth_before: Option<Vec<u8>>,
    /// Voxels whose truth has changed (moved objects): a label change there is no flicker.
    changed_truth: Vec<bool>,
    seen_so_far: Vec<bool>,
    previous: Option<Vec<u8>>,
    /// mIoU after each step.
    pub miou_per_step: Vec<f64>,
    /// Voxels visible at t that were observed and wrong at t-1 (denominator), and those
    /// still wrong at t.
    pub wrong_before: u64,
    pub still_wrong: u64,
    /// Observed voxels at t-1 and t whose truth is static (denominator), and how many changed label.
    pub observed_pairs: u64,
    pub changed: u64,
}

impl ContinuousEval {
    /// `truth`: dense labels without a mask (0 empty, 1..=K classes).
    pub fn new(classes: u32, truth: Vec<u8>) -> Self {
        let n = truth.len();
        ContinuousEval { classes, truth, truth_before: None, changed_truth: vec![false; n], seen_so_far: vec![false; n], previous: None, miou_per_step: Vec::new(), wrong_before: 0, still_wrong: 0, observed_pairs: 0, changed: 0 }
    }

    /// The scene changes before the next step (objects moved, `memocc synth --moves`):
    /// score from it on against `truth`. The step's errors before are judged by the old
    /// truth, and voxels whose truth changed no longer count in the flicker.
    pub fn change_truth(&mut self, truth: Vec<u8>) -> Result<()> {
        if truth.len() != self.truth.len() {
            return Err(Error::Config(format!("a new truth of {} voxels for a {}-voxel scene", truth.len(), self.truth.len())));
        }
        for ((c, &a), &b) in self.changed_truth.iter_mut().zip(&self.truth).zip(&truth) {
            *c |= a != b;
        }
        self.truth_before = Some(std::mem::replace(&mut self.truth, truth));
        Ok(())
    }

    pub fn step(&mut self, labels: &[u8], visible: &[bool]) -> Result<()> {
        let n = self.truth.len();
        if labels.len() != n || visible.len() != n {
            return Err(Error::Config(format!("step has {} labels and {} mask voxels for a {n}-voxel truth", labels.len(), visible.len())));
        }
        let as_pred = |l: u8| if l == IGNORED { 0 } else { l };
        if let Some(prev) = &self.previous {
            let truth_prev = self.truth_before.as_ref().unwrap_or(&self.truth);
            for i in 0..n {
                // Only errors the map had made count: a voxel never observed before is
                // absent, not wrong.
                let wrong_prev = prev[i] != IGNORED && as_pred(prev[i]) != truth_prev[i];
                if visible[i] && wrong_prev {
                    self.wrong_before += 1;
                    self.still_wrong += (as_pred(labels[i]) != self.truth[i]) as u64;
                }
                // Where the truth stays put, every label change of an observed voxel is
                // flicker.
                if prev[i] != IGNORED && labels[i] != IGNORED && !self.changed_truth[i] {
                    self.observed_pairs += 1;
                    self.changed += (prev[i] != labels[i]) as u64;
                }
            }
        }
        for (s, &v) in self.seen_so_far.iter_mut().zip(visible) {
            *s |= v;
        }
        let masked: Vec<u8> = self.truth.iter().zip(&self.seen_so_far).map(|(&t, &s)| if s { t } else { IGNORED }).collect();
        let mut counts = OccupancyCounts::new(self.classes);
        counts.add(&masked, labels)?;
        self.miou_per_step.push(counts.mean_iou());
        self.previous = Some(labels.to_vec());
        self.truth_before = None;
        Ok(())
    }

    /// Lower is better: the share of errors that survive a new view of the voxel.
    pub fn error_propagation_rate(&self) -> f64 {
        self.still_wrong as f64 / self.wrong_before.max(1) as f64
    }

    pub fn flicker(&self) -> f64 {
        self.changed as f64 / self.observed_pairs.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segmentation_counts_match_a_hand_count() {
        // Two 2x3 images, K = 3. Image 1: gt [1 1 2 / 2 0 3], pred [1 2 2 / 2 1 0].
        // Image 2: gt [3 3 3 / 1 0 0], pred [3 3 1 / 1 2 5].
        let mut c = SegmentationCounts::new(3);
        c.add(&[1, 1, 2, 2, 0, 3], &[1, 2, 2, 2, 1, 0]).unwrap();
        c.add(&[3, 3, 3, 1, 0, 0], &[3, 3, 1, 1, 2, 5]).unwrap();
        // Void pixels (3 of them) are ignored with whatever was predicted there.
        assert_eq!(c.evaluated, 9);
        // class 1: gt 3 (img1 two, img2 one), pred 3 (img1 one, img2 two), tp 2.
        // class 2: gt 2, pred 3 (img1 three), tp 2. class 3: gt 4, pred 2, tp 2.
        assert_eq!((c.tp.clone(), c.gt.clone(), c.pred.clone()), (vec![0, 2, 2, 2], vec![0, 3, 2, 4], vec![0, 3, 3, 2]));
        assert_eq!(c.correct, 6);
        let s = c.scores();
        assert!(s[0].iou.is_none());
        assert_eq!(s[1].iou, Some(2.0 / 4.0));
        assert_eq!(s[2].iou, Some(2.0 / 3.0));
        assert_eq!(s[3].iou, Some(2.0 / 4.0));
        assert_eq!((s[2].precision, s[2].recall, s[2].f1), (Some(2.0 / 3.0), Some(1.0), Some(4.0 / 5.0)));
        assert_eq!(s[3].dice, Some(4.0 / 6.0));
        let miou = c.mean_iou().unwrap();
        assert!((miou - (0.5 + 2.0 / 3.0 + 0.5) / 3.0).abs() < 1e-12);
        assert_eq!(c.pixel_accuracy(), Some(6.0 / 9.0));
        // Ids outside the label space in the ground truth are refused.
        assert!(c.add(&[4], &[1]).unwrap_err().to_string().contains("outside the 3 classes"));
        // A class never predicted has precision 0 in the macro mean.
        let mut m = SegmentationCounts::new(2);
        m.add(&[1, 2], &[1, 1]).unwrap();
        assert_eq!(m.macro_average(|s| s.precision), Some((0.5 + 0.0) / 2.0));
    }
}
