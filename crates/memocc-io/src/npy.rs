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

/// Deepest bracket nesting a header may have: numpy writes 2 (the dict, the shape), a
/// structured dtype a few more.
const MAX_HEADER_NESTING: usize = 8;

/// What npyz takes on trust: it allocates the header length a file claims before
/// reading the header, its parser takes time exponential in the nesting of brackets,
/// and it multiplies the shape out unchecked (a panic in a debug build).
fn check_header(bytes: &[u8], path: &Path) -> Result<()> {
    let bad = |problem: String| Err(Error::invalid(path, problem));
    let (start, len) = match (bytes.get(6), bytes.get(8..10), bytes.get(8..12)) {
        (Some(1), Some(b), _) => (10, u16::from_le_bytes([b[0], b[1]]) as usize),
        (Some(2 | 3), _, Some(b)) => (12, u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize),
        _ => return Ok(()), // npyz refuses it
    };
    let Some(header) = bytes.get(start..start + len) else {
        return bad(format!("the .npy header claims to end at byte {}, the file holds {}: truncated or corrupt", start + len, bytes.len()));
    };
    let mut depth = 0usize;
    for &b in header {
        match b {
            b'[' | b'(' | b'{' => depth += 1,
            b']' | b')' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        if depth > MAX_HEADER_NESTING {
            return bad(format!("the .npy header nests brackets more than {MAX_HEADER_NESTING} deep: not a numpy header"));
        }
    }
    // Every bracketed group of numbers (the shape is one) must be whole numbers as
    // Python writes them, with a product that fits in 64 bits.
    let text = String::from_utf8_lossy(header);
    for group in text.split(['(', '[']).skip(1) {
        let inner = group.split([')', ']']).next().unwrap_or_default();
        let numeric = |e: &&str| !e.is_empty() && e.chars().all(|c| c.is_ascii_hexdigit() || "xXoO_+-.jJ".contains(c));
        if inner.split(',').map(str::trim).filter(numeric).map(py_int).try_fold(1u64, |n, d| n.checked_mul(d?)).is_none() {
            return bad(format!("the .npy header holds ({inner}): not whole numbers whose product fits in 64 bits"));
        }
    }
    Ok(())
}

/// A whole number as Python writes one: decimal, `0x`, `0o` or `0b`, with underscores.
fn py_int(text: &str) -> Option<u64> {
    let text = text.replace('_', "");
    let (digits, radix) = match text.get(..2) {
        Some("0x" | "0X") => (&text[2..], 16),
        Some("0o" | "0O") => (&text[2..], 8),
        Some("0b" | "0B") => (&text[2..], 2),
        _ => (&text[..], 10),
    };
    u64::from_str_radix(digits, radix).ok().filter(|_| !digits.starts_with('+'))
}

/// Read a C-order `.npy` of element type `T`: (shape, values).
pub fn read_npy<T: npyz::Deserialize>(path: &Path) -> Result<(Vec<u64>, Vec<T>)> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.into(), source })?;
    parse_npy(&bytes, path)
}

/// [`read_npy`] of bytes already read; `path` names them in errors. The shape must
/// account for the data exactly, so a header claiming a huge array is refused before
/// anything is read or allocated.
pub fn parse_npy<T: npyz::Deserialize>(bytes: &[u8], path: &Path) -> Result<(Vec<u64>, Vec<T>)> {
    check_header(bytes, path)?;
    let mut data = bytes;
    let header = npyz::NpyHeader::from_reader(&mut data).map_err(|e| Error::invalid(path, format!("not a readable .npy file: {e}")))?;
    if header.order() != npyz::Order::C {
        return Err(Error::invalid(path, "Fortran-order arrays are not supported; save with np.ascontiguousarray"));
    }
    let (shape, dtype) = (header.shape().to_vec(), header.dtype().descr());
    let item = header.dtype().num_bytes().filter(|_| !header.uses_pickled_array()).ok_or_else(|| Error::invalid(path, format!("dtype {dtype} is not a plain numeric type")))?;
    let needed = shape.iter().try_fold(item as u64, |n, &d| n.checked_mul(d));
    if needed != Some(data.len() as u64) {
        let needed = needed.map_or("more than 2^64".to_string(), |n| n.to_string());
        return Err(Error::invalid(path, format!("shape {shape:?} of {dtype} needs {needed} bytes of data, the file holds {}: truncated or corrupt", data.len())));
    }
    let values = npyz::NpyFile::with_header(header, data).into_vec::<T>().map_err(|e| Error::invalid(path, format!("dtype {dtype} does not fit: {e}")))?;
    Ok((shape, values))
}
