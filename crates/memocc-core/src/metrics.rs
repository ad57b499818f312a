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
}

impl OccupancyCounts {
    pub fn new(classes: u32) -> Self {
        let n = classes as usize + 1;
        OccupancyCounts { tp: vec![0; n], gt: vec![0; n], pred: vec![0; n] }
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
