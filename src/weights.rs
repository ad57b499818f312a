//! The default weights: the shipped prior file for the EmbodiedScan classes, the same
//! prior generated for any other class count.

use memocc_core::Weights;

/// assets/weights/prior-embodiedscan80.safetensors, written by `memocc weights prior`.
const SHIPPED_PRIOR: &[u8] = include_bytes!("../assets/weights/prior-embodiedscan80.safetensors");
const SHIPPED_CLASSES: u32 = 80;

/// The hand-set prior for `classes` classes.
pub fn prior(classes: u32) -> Weights {
    if classes == SHIPPED_CLASSES {
        Weights::from_bytes(SHIPPED_PRIOR, "assets/weights/prior-embodiedscan80.safetensors").expect("the shipped prior is valid")
    } else {
        Weights::prior(classes as usize + 2)
    }
}
