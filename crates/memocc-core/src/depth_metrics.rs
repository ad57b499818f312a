//! Depth-map errors (docs/ARCHITECTURE.md section 8): RMSE, MAE and REL (mean `|e - g| / g`, the
//! "Abs Rel" of the monocular-depth literature, Eigen et al. 2014) over the pixels valid
//! in both maps. Depths are metres, already divided by the dataset's scale.
//!
//! A pixel is valid when its depth is finite and above 0: the readers turn a dataset's
//! "no reading" codes (0, 65535 raw) into 0, so both invalid conventions meet here.
//! Over a sequence the sums run over all pixels of all images, not a mean of per-image
//! means (the same rule as the occupancy metric: counts summed over the dataset), so an
//! image with few valid pixels weighs as little as it says.

use crate::{Error, Result};

/// Errors over `pixels` valid pixels; metres, REL unitless.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthErrors {
    pub rmse: f64,
    pub mae: f64,
    /// Mean of `|e - g| / g`.
    pub rel: f64,
    pub pixels: usize,
}

fn valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Sums of squared, absolute and relative errors over many images, in f64 (a sequence
/// has 10^9 pixels: f32 sums would lose the small errors). Sums add, so images may be
/// accumulated on separate threads and merged (in a fixed order, for repeatable bits).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DepthAccumulator {
    sum_sq: f64,
    sum_abs: f64,
    sum_rel: f64,
    pixels: usize,
    images: usize,
}

impl DepthAccumulator {
    pub fn new() -> DepthAccumulator {
        DepthAccumulator::default()
    }

    /// Add one image pair (same pixel order); returns how many of its pixels were valid
    /// in both. An image with no valid pixel is accepted here (a sequence may hold a
    /// blank frame); [`finish`](Self::finish) refuses a total of zero.
    pub fn add(&mut self, est: &[f32], gt: &[f32]) -> Result<usize> {
        if est.len() != gt.len() {
            return Err(Error::Config(format!("depth maps differ in size: {} estimated pixels, {} ground-truth pixels", est.len(), gt.len())));
        }
        let mut part = DepthAccumulator { images: 1, ..DepthAccumulator::default() };
        for (&e, &g) in est.iter().zip(gt) {
            if !(valid(e) && valid(g)) {
                continue;
            }
            let (e, g) = (e as f64, g as f64);
            let abs = (e - g).abs();
            part.sum_sq += abs * abs;
            part.sum_abs += abs;
            part.sum_rel += abs / g;
            part.pixels += 1;
        }
        self.merge(&part);
        Ok(part.pixels)
    }

    /// Fold in sums gathered elsewhere (another thread's images).
    pub fn merge(&mut self, other: &DepthAccumulator) {
        self.sum_sq += other.sum_sq;
        self.sum_abs += other.sum_abs;
        self.sum_rel += other.sum_rel;
        self.pixels += other.pixels;
        self.images += other.images;
    }

    /// Images added so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Pixels valid in both, so far.
    pub fn pixels(&self) -> usize {
        self.pixels
    }

    /// The errors over every valid pixel added; refuses none.
    pub fn finish(&self) -> Result<DepthErrors> {
        if self.pixels == 0 {
            return Err(Error::Config(format!(
                "no pixel is valid (finite and > 0) in both depth maps over {} image(s): check the depth scales",
                self.images
            )));
        }
        let n = self.pixels as f64;
        Ok(DepthErrors { rmse: (self.sum_sq / n).sqrt(), mae: self.sum_abs / n, rel: self.sum_rel / n, pixels: self.pixels })
    }
}

/// The errors of one estimated depth map against its ground truth (same size, same
/// pixel order), over the pixels valid in both; refuses different sizes and no valid pixel.
pub fn depth_errors(est: &[f32], gt: &[f32]) -> Result<DepthErrors> {
    let mut acc = DepthAccumulator::new();
    acc.add(est, gt)?;
    acc.finish()
}
