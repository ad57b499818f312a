//! The default weights: for the modes with learned gates and the EmbodiedScan classes the
//! shipped trained weights (`memocc train`, README "Training": gates, a head and the
//! bank's key layer), else the hand-set prior (no head: the baselines decode as they are
//! defined, by the evidence argmax) with the trained key layer, since bank keys come from
//! the observation whatever the mode, so a bank serves every mode; `--weights prior` asks
//! for the bare prior, a path for a file (used as given, by any mode).

use std::path::Path;

use anyhow::Result;
use memocc_core::{FusionMode, Weights};

/// assets/weights/prior-embodiedscan80.safetensors, written by `memocc weights prior`.
const SHIPPED_PRIOR: &[u8] = include_bytes!("../assets/weights/prior-embodiedscan80.safetensors");
/// assets/weights/trained-embodiedscan80.safetensors, written by README "Training"'s command.
const SHIPPED_TRAINED: &[u8] = include_bytes!("../assets/weights/trained-embodiedscan80.safetensors");
const SHIPPED_CLASSES: u32 = 80;

/// The hand-set prior for `classes` classes.
pub fn prior(classes: u32) -> Weights {
    if classes == SHIPPED_CLASSES {
        Weights::from_bytes(SHIPPED_PRIOR, "assets/weights/prior-embodiedscan80.safetensors").expect("the shipped prior is valid")
    } else {
        Weights::prior(classes as usize + 2)
    }
}

/// The shipped trained weights for a mode with learned gates and the EmbodiedScan
/// classes; for the other modes there, the prior with the trained key layer; else the prior.
pub fn default_weights(fusion: FusionMode, classes: u32) -> Weights {
    if classes != SHIPPED_CLASSES {
        return prior(classes);
    }
    let trained = Weights::from_bytes(SHIPPED_TRAINED, "assets/weights/trained-embodiedscan80.safetensors").expect("the shipped trained weights are valid");
    if fusion.uses_gates() {
        trained
    } else {
        Weights { key: trained.key, ..prior(classes) }
    }
}

/// `--weights`: None for the default of `fusion` (the prior for feature inputs, whose
/// channels the trained weights do not read), `prior`, or a safetensors file.
pub fn choose(choice: Option<&str>, fusion: FusionMode, classes: u32, features: bool) -> Result<Weights> {
    Ok(match choice {
        None if features => prior(classes),
        None => default_weights(fusion, classes),
        Some("prior") => prior(classes),
        Some(path) => Weights::load(Path::new(path))?,
    })
}
