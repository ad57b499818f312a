//! A training checkpoint: one safetensors file holding the weights file as it would be
//! saved (tensor `weights_file`, U8: every check of `Weights::from_bytes` applies on
//! resume), Adam's moments (`adam.m`, `adam.v`, F32) and, in the metadata, the epoch,
//! Adam's step count and hyper-parameters, the run's settings (a resume with other
//! settings is refused, naming the first that differs) and the loss history.

use std::collections::HashMap;
#[cfg(feature = "fs")]
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde_json::{json, Value};

use super::Adam;
use crate::error::{Error, Result};
use crate::Weights;

const FORMAT: &str = "memocc-train-checkpoint";
const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub weights: Weights,
    pub adam: Adam,
    /// Epochs completed.
    pub epoch: u32,
    /// What the run was started with (data seeds, variant, sequence length, ...).
    pub settings: Value,
    /// One entry per completed epoch (losses, validation scores).
    pub history: Vec<Value>,
}

fn bad(origin: &str, problem: impl Into<String>) -> Error {
    Error::Weights { origin: format!("checkpoint {origin}"), problem: problem.into() }
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Vec<u8> {
        let weights = self.weights.to_bytes();
        let (m, v): (Vec<u8>, Vec<u8>) = (self.adam.m.iter().flat_map(|x| x.to_le_bytes()).collect(), self.adam.v.iter().flat_map(|x| x.to_le_bytes()).collect());
        let tensors = [
            ("weights_file", TensorView::new(Dtype::U8, vec![weights.len()], &weights).expect("sizes match")),
            ("adam.m", TensorView::new(Dtype::F32, vec![self.adam.m.len()], &m).expect("sizes match")),
            ("adam.v", TensorView::new(Dtype::F32, vec![self.adam.v.len()], &v).expect("sizes match")),
        ];
        let a = &self.adam;
        let state = json!({
            "epoch": self.epoch,
            "adam": { "t": a.t, "learning_rate": a.learning_rate, "beta1": a.beta1, "beta2": a.beta2, "eps": a.eps },
            "settings": self.settings,
            "history": self.history,
        });
        let metadata = HashMap::from([("format".to_string(), FORMAT.to_string()), ("version".to_string(), VERSION.to_string()), ("state".to_string(), state.to_string())]);
        safetensors::serialize(tensors, Some(metadata)).expect("in-memory tensors serialize")
    }

    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Checkpoint> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(origin, format!("not a readable safetensors file ({e}); is it truncated or corrupt?")))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| bad(origin, e.to_string()))?;
        let md = header.metadata().clone().unwrap_or_default();
        if md.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(origin, format!("metadata format is {:?}, expected {FORMAT:?} (a weights file is not a checkpoint)", md.get("format"))));
        }
        if md.get("version").map(String::as_str) != Some(&VERSION.to_string()) {
            return Err(bad(origin, format!("metadata version is {:?}, this build reads version {VERSION}", md.get("version"))));
        }
        let state: Value = md.get("state").and_then(|s| serde_json::from_str(s).ok()).ok_or_else(|| bad(origin, "metadata state is missing or not JSON"))?;
        let tensor = |name: &str, dtype: Dtype| {
            let t = st.tensor(name).map_err(|_| bad(origin, format!("missing tensor {name}")))?;
            if t.dtype() != dtype {
                return Err(bad(origin, format!("tensor {name} has dtype {}, expected {dtype}", t.dtype())));
            }
            Ok(t.data().to_vec())
        };
        let floats = |name: &str| tensor(name, Dtype::F32).map(|d| d.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect::<Vec<f32>>());
        let weights = Weights::from_bytes(&tensor("weights_file", Dtype::U8)?, &format!("{origin} (its weights)"))?;
        let (m, v) = (floats("adam.m")?, floats("adam.v")?);
        let parameters = super::Net::<f32>::from_weights(&weights).flat().len();
        if m.len() != parameters || v.len() != parameters {
            return Err(bad(origin, format!("Adam holds {} and {} moments for {parameters} parameters", m.len(), v.len())));
        }
        let number = |path: &[&str]| -> Result<f64> {
            let mut at = &state;
            for key in path {
                at = &at[*key];
            }
            at.as_f64().ok_or_else(|| bad(origin, format!("state.{} is missing or not a number", path.join("."))))
        };
        // A NaN moment or an infinite learning rate would carry on into the weights.
        if let Some(i) = m.iter().position(|x| !x.is_finite()).or_else(|| v.iter().position(|x| !(x.is_finite() && *x >= 0.0))) {
            return Err(bad(origin, format!("Adam moment {i} is {} / {}: first moments must be finite, second moments finite and >= 0", m[i], v[i])));
        }
        let adam = Adam {
            learning_rate: number(&["adam", "learning_rate"])? as f32,
            beta1: number(&["adam", "beta1"])? as f32,
            beta2: number(&["adam", "beta2"])? as f32,
            eps: number(&["adam", "eps"])? as f32,
            t: number(&["adam", "t"])? as u32,
            m,
            v,
        };
        let in_unit = |b: f32| (0.0..1.0).contains(&b);
        if !(adam.learning_rate.is_finite() && adam.learning_rate > 0.0 && in_unit(adam.beta1) && in_unit(adam.beta2) && adam.eps.is_finite() && adam.eps > 0.0) {
            return Err(bad(origin, format!("Adam's learning rate {}, betas {} and {}, eps {}: the rate and eps must be finite and > 0, the betas in [0, 1)", adam.learning_rate, adam.beta1, adam.beta2, adam.eps)));
        }
        Ok(Checkpoint {
            weights,
            adam,
            epoch: number(&["epoch"])? as u32,
            settings: state["settings"].clone(),
            history: state["history"].as_array().cloned().unwrap_or_default(),
        })
    }

    #[cfg(feature = "fs")]
    pub fn load(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Checkpoint::from_bytes(&bytes, &path.display().to_string())
    }

    /// Atomic save: a crash leaves the previous checkpoint or this one.
    #[cfg(feature = "fs")]
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::replace_with_bytes(path, &self.to_bytes())
    }

    /// Refuse to resume with other settings than the run was started with.
    pub fn check_settings(&self, settings: &Value, origin: &str) -> Result<()> {
        let (Some(had), Some(now)) = (self.settings.as_object(), settings.as_object()) else {
            return if &self.settings == settings { Ok(()) } else { Err(bad(origin, "settings differ")) };
        };
        for key in had.keys().chain(now.keys()) {
            if had.get(key) != now.get(key) {
                return Err(bad(origin, format!("was made with {key} = {}, this run has {key} = {}", had.get(key).unwrap_or(&Value::Null), now.get(key).unwrap_or(&Value::Null))));
            }
        }
        Ok(())
    }
}
