//! One epoch of training (every training sequence once, in an order drawn from the seed
//! and the epoch, an Adam step after each) and the validation scores, deterministic for
//! a seed on one machine (the gradient sums in a fixed order).

use serde_json::{json, Value};

use super::{backward, decode_labels, forward, Adam, Net, Sequence, Setup, IGNORE};
use crate::metrics::{OccupancyCounts, IGNORED};
use crate::Result;

/// SplitMix64: the epoch's shuffle.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The order of `count` sequences in `epoch` (Fisher-Yates).
pub fn epoch_order(count: usize, seed: u64, epoch: u32) -> Vec<usize> {
    let mut state = seed ^ (epoch as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut order: Vec<usize> = (0..count).collect();
    for i in (1..count).rev() {
        order.swap(i, (splitmix(&mut state) % (i as u64 + 1)) as usize);
    }
    order
}

/// Train on every sequence once; `after(done, loss)` after each. The mean loss.
pub fn train_epoch(net: &mut Net<f32>, adam: &mut Adam, setup: &Setup, sequences: &[Sequence], seed: u64, epoch: u32, mut after: impl FnMut(usize, f64)) -> f64 {
    let mut total = 0.0;
    for (done, &s) in epoch_order(sequences.len(), seed, epoch).iter().enumerate() {
        let unrolled = forward(net, setup, &sequences[s]);
        let grad = backward(net, setup, &sequences[s], &unrolled);
        adam.step(net, &grad);
        total += unrolled.loss();
        after(done + 1, unrolled.loss());
    }
    total / sequences.len().max(1) as f64
}

/// Mean loss over `sequences`, and the mIoU (EmbodiedScan's, geometry included) of the
/// memory each ends with, over the voxels it saw that have a target.
pub fn validate(net: &Net<f32>, setup: &Setup, sequences: &[Sequence], classes: u32) -> Result<(f64, f64)> {
    let mut counts = OccupancyCounts::new(classes);
    let mut total = 0.0;
    for seq in sequences {
        let unrolled = forward(net, setup, seq);
        total += unrolled.loss();
        let last = seq.steps.len().saturating_sub(1);
        let confidence = if seq.steps.is_empty() { seq.c0.clone() } else { unrolled.confidence_after(last).to_vec() };
        let predicted = decode_labels(net, &unrolled.memory, &confidence, classes as usize);
        let truth: Vec<u8> = seq.target.iter().zip(&confidence).map(|(&t, &c)| if t == IGNORE || !(c > 0.0) { IGNORED } else { t as u8 }).collect();
        counts.add(&truth, &predicted)?;
    }
    Ok((total / sequences.len().max(1) as f64, counts.mean_iou()))
}

/// The history entry after `epoch` epochs (0: the starting weights, no training loss).
pub fn epoch_record(epoch: u32, train_loss: Option<f64>, validation: Option<(f64, f64)>) -> Value {
    json!({
        "epoch": epoch,
        "train_loss": train_loss,
        "val_loss": validation.map(|v| v.0),
        "val_miou": validation.map(|v| v.1),
    })
}
