//! A mapper's whole state between two frames, as named raw arrays and a JSON object of
//! counters: what `Mapper::snapshot` takes and `Mapper::restore` puts back into a
//! mapper made with the same configuration, so that the frames after a restore give
//! exactly what they would have given without one. Raw means backend-specific (brick
//! slots as that backend handed them out, GPU buffers word for word, padding
//! included): a snapshot is for resuming, not an exchange format (that is `state()`,
//! in grid order).
//!
//! On disk (`memocc run --checkpoint-every`) a snapshot is one safetensors file: each
//! array a tensor of its name (U8, U32 or F32, one dimension), the JSON under the
//! metadata key `state`, and `format` / `version` keys; numpy and PyTorch open it.

use std::collections::{BTreeMap, HashMap};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::{Error, Result};

const FORMAT: &str = "memocc-run-checkpoint";
/// 2 (2026-12-25): the mapper's TSDF bricks sit on a lattice at its grid's corner
/// (`TsdfConfig::lattice_origin`); a version-1 file's bricks would be misplaced.
const VERSION: u32 = 2;

#[derive(Clone, Debug, PartialEq)]
pub enum Array {
    U8(Vec<u8>),
    U32(Vec<u32>),
    F32(Vec<f32>),
}

impl Array {
    fn dtype(&self) -> Dtype {
        match self {
            Array::U8(_) => Dtype::U8,
            Array::U32(_) => Dtype::U32,
            Array::F32(_) => Dtype::F32,
        }
    }

    fn len(&self) -> usize {
        match self {
            Array::U8(v) => v.len(),
            Array::U32(v) => v.len(),
            Array::F32(v) => v.len(),
        }
    }

    fn bytes(&self) -> &[u8] {
        match self {
            Array::U8(v) => v,
            Array::U32(v) => bytemuck::cast_slice(v),
            Array::F32(v) => bytemuck::cast_slice(v),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub arrays: BTreeMap<String, Array>,
    pub state: Map<String, Value>,
    /// Where it came from, for errors ("(in memory)" until loaded from a file).
    pub origin: String,
}

impl Snapshot {
    pub fn new() -> Snapshot {
        Snapshot { origin: "(in memory)".into(), ..Default::default() }
    }

    fn bad(&self, problem: impl Into<String>) -> Error {
        Error::Checkpoint { origin: self.origin.clone(), problem: problem.into() }
    }

    pub fn put(&mut self, name: &str, array: Array) {
        self.arrays.insert(name.to_string(), array);
    }

    pub fn set(&mut self, key: &str, value: impl Serialize) {
        self.state.insert(key.to_string(), serde_json::to_value(value).expect("snapshot state serializes"));
    }

    /// A state value, refused when it is missing or of another shape.
    pub fn get<T: DeserializeOwned>(&self, key: &str) -> Result<T> {
        let value = self.state.get(key).ok_or_else(|| self.bad(format!("state has no {key:?}")))?;
        serde_json::from_value(value.clone()).map_err(|e| self.bad(format!("state {key:?}: {e}")))
    }

    fn take(&mut self, name: &str, dtype: Dtype, len: Option<usize>) -> Result<Array> {
        let array = self.arrays.remove(name).ok_or_else(|| self.bad(format!("has no array {name}")))?;
        if array.dtype() != dtype {
            return Err(self.bad(format!("array {name} is {}, expected {dtype}", array.dtype())));
        }
        if let Some(len) = len.filter(|&l| l != array.len()) {
            return Err(self.bad(format!("array {name} has {} values where this mapper holds {len} (made with another configuration?)", array.len())));
        }
        Ok(array)
    }

    /// Take an array out (so a restore can move it, not copy it), checking its type
    /// and, when given, its length.
    pub fn take_f32(&mut self, name: &str, len: Option<usize>) -> Result<Vec<f32>> {
        match self.take(name, Dtype::F32, len)? {
            Array::F32(v) => Ok(v),
            _ => unreachable!("dtype checked"),
        }
    }

    pub fn take_u32(&mut self, name: &str, len: Option<usize>) -> Result<Vec<u32>> {
        match self.take(name, Dtype::U32, len)? {
            Array::U32(v) => Ok(v),
            _ => unreachable!("dtype checked"),
        }
    }

    pub fn take_u8(&mut self, name: &str, len: Option<usize>) -> Result<Vec<u8>> {
        match self.take(name, Dtype::U8, len)? {
            Array::U8(v) => Ok(v),
            _ => unreachable!("dtype checked"),
        }
    }

    /// Replace `into` with the array `name`, which must have its length.
    pub fn take_into_f32(&mut self, name: &str, into: &mut Vec<f32>) -> Result<()> {
        *into = self.take_f32(name, Some(into.len()))?;
        Ok(())
    }

    pub fn take_into_u32(&mut self, name: &str, into: &mut Vec<u32>) -> Result<()> {
        *into = self.take_u32(name, Some(into.len()))?;
        Ok(())
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let tensors = self.arrays.iter().map(|(name, a)| (name.clone(), TensorView::new(a.dtype(), vec![a.len()], a.bytes()).expect("sizes match")));
        let metadata = HashMap::from([
            ("format".to_string(), FORMAT.to_string()),
            ("version".to_string(), VERSION.to_string()),
            ("state".to_string(), Value::Object(self.state.clone()).to_string()),
        ]);
        safetensors::serialize(tensors, Some(metadata)).expect("in-memory tensors serialize")
    }

    pub fn from_bytes(bytes: &[u8], origin: &str) -> Result<Snapshot> {
        let bad = |problem: String| Error::Checkpoint { origin: origin.to_string(), problem };
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(format!("not a readable safetensors file ({e}); is it truncated or corrupt?")))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
        let md = header.metadata().clone().unwrap_or_default();
        if md.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!("metadata format is {:?}, expected {FORMAT:?}", md.get("format"))));
        }
        if md.get("version").map(String::as_str) != Some(&VERSION.to_string()) {
            return Err(bad(format!("metadata version is {:?}, this build reads version {VERSION}", md.get("version"))));
        }
        let state = match md.get("state").and_then(|s| serde_json::from_str(s).ok()) {
            Some(Value::Object(state)) => state,
            _ => return Err(bad("metadata state is missing or not a JSON object".into())),
        };
        let mut arrays = BTreeMap::new();
        for (name, t) in st.tensors() {
            let data = t.data();
            let array = match t.dtype() {
                Dtype::U8 => Array::U8(data.to_vec()),
                Dtype::U32 => Array::U32(data.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
                Dtype::F32 => Array::F32(data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
                other => return Err(bad(format!("array {name} is {other}; checkpoints hold U8, U32 and F32"))),
            };
            arrays.insert(name, array);
        }
        Ok(Snapshot { arrays, state, origin: origin.to_string() })
    }

    #[cfg(feature = "fs")]
    pub fn load(path: &std::path::Path) -> Result<Snapshot> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Snapshot::from_bytes(&bytes, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_what_does_not_fit() {
        let mut s = Snapshot::new();
        s.put("a", Array::F32(vec![1.5, -0.0, f32::NAN]));
        s.put("b", Array::U32(vec![7, u32::MAX]));
        s.put("c", Array::U8(vec![1, 2, 3]));
        s.set("frames", 12u32);
        let mut back = Snapshot::from_bytes(&s.to_bytes(), "x.safetensors").unwrap();
        assert_eq!(back.get::<u32>("frames").unwrap(), 12);
        let a = back.take_f32("a", Some(3)).unwrap();
        assert_eq!(a[..2], [1.5, -0.0]);
        assert!(a[2].is_nan());
        assert_eq!(back.take_u32("b", None).unwrap(), [7, u32::MAX]);
        let e = back.take_f32("c", None).unwrap_err().to_string();
        assert!(e.contains("x.safetensors") && e.contains("U8"), "{e}");
        let e = Snapshot::from_bytes(&s.to_bytes(), "y").unwrap().take_u32("b", Some(3)).unwrap_err().to_string();
        assert!(e.contains("2 values") && e.contains("3"), "{e}");
        assert!(back.take_u8("missing", None).is_err());
        assert!(back.get::<String>("frames").is_err());
        let bytes = s.to_bytes();
        assert!(Snapshot::from_bytes(&bytes[..bytes.len() / 2], "cut").unwrap_err().to_string().contains("truncated"));
    }
}
