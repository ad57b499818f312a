//! `.npy` files (numpy's format, read by `np.load`), C-order.

use std::path::Path;

use npyz::WriterBuilder;

use crate::atomic::write_atomic;
use crate::{Error, Result};

/// Write `data` with `shape` (C-order) atomically.
pub fn write_npy<T: npyz::AutoSerialize + Copy>(path: &Path, shape: &[u64], data: &[T]) -> Result<()> {
    let count: u64 = shape.iter().product();
    if count != data.len() as u64 {
        return Err(Error::invalid(path, format!("shape {shape:?} holds {count} values, got {}", data.len())));
    }
    write_atomic(path, |w| {
        let mut writer = npyz::WriteOptions::new().default_dtype().shape(shape).writer(w).begin_nd()?;
        writer.extend(data.iter().copied())?;
        writer.finish()
    })
}

/// Read a C-order `.npy` of element type `T`: (shape, values).
pub fn read_npy<T: npyz::Deserialize>(path: &Path) -> Result<(Vec<u64>, Vec<T>)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| Error::invalid(path, format!("not a readable .npy file: {e}")))?;
    if npy.order() != npyz::Order::C {
        return Err(Error::invalid(path, "Fortran-order arrays are not supported; save with np.ascontiguousarray"));
    }
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype().descr();
    let values = npy.into_vec::<T>().map_err(|e| Error::invalid(path, format!("dtype {dtype} does not fit: {e}")))?;
    Ok((shape, values))
}
