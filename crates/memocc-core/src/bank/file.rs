//! The bank file (docs/ARCHITECTURE.md section 5): safetensors with `keys [M, Dk] f32`,
//! `stamps [M] u64` and `tokens [M, Dm] f32`, in that order in the data, plus JSON
//! metadata (format, version, grid, channels, key and token layout, capacity, scene ids).
//! Any safetensors reader opens it (`safetensors.torch.load_file` included).
//!
//! - Loading checks the header, names, dtypes and shapes against the metadata, the
//!   version, and that every key is finite and unit norm; it names the problem and
//!   never touches the file. Tokens are not read: [`Bank::load`] keeps the file open
//!   and a token is read (and checked) when a hit asks for it, under a shared lock
//!   (disk.rs), so a million-entry bank needs memory for its keys alone. [`Bank::from_bytes`] makes the same checks
//!   on bytes already in memory (a browser's fetch); [`Bank::to_bytes`] is what a save
//!   writes.
//! - Saving never loses the previous bank: `<name>.tmp-<pid>-<n>` in the same folder,
//!   fsync, rename over the bank, fsync the folder. A crash leaves the old bank or the
//!   new one; the orphaned temporary is removed by the next update.
//! - [`update`] is the one way processes change a shared bank: it takes an exclusive
//!   advisory lock (flock via `fs4`) on the sidecar `<name>.lock`, reloads the bank,
//!   applies the change and saves, so two writers serialise instead of overwriting
//!   each other's entries. The lock lives on a sidecar because the bank itself is
//!   replaced by rename, and a lock on the replaced inode would guard nothing.
//!
//! Load, save and update take paths and need the feature `fs` (crate docs, "Files").

use std::collections::BTreeMap;
use std::fmt;
use std::borrow::Cow;
use std::io::Write;
use std::sync::Arc;

use safetensors::tensor::Metadata;
use safetensors::Dtype;
use serde::{Deserialize, Serialize};

use super::keys::KeySource;
use super::{search, Bank, BankConfig, BankLayout, Token};
use crate::{Error, GridSpec, Result};

pub const FORMAT: &str = "memocc-bank";
pub const FORMAT_VERSION: u32 = 1;
const NAMES: [&str; 3] = ["keys", "stamps", "tokens"];
/// The largest header read (safetensors' own limit).
const MAX_HEADER: u64 = 100_000_000;

#[cfg(feature = "fs")]
mod disk;
#[cfg(feature = "fs")]
pub use disk::{lock_path, resolve, update, update_existing, BankLock};

/// Where a loaded bank's bytes are: handed over whole, or in its file, read span by
/// span (the tokens only when a hit asks for one).
pub(crate) enum Stored {
    Bytes(Vec<u8>),
    #[cfg(feature = "fs")]
    File(disk::BankFile),
}

impl Stored {
    fn len(&self) -> u64 {
        match self {
            Stored::Bytes(b) => b.len() as u64,
            #[cfg(feature = "fs")]
            Stored::File(f) => f.len(),
        }
    }

    /// `len` bytes from byte `start` (checked against the length by the caller).
    fn read(&self, start: u64, len: usize) -> Result<Cow<'_, [u8]>> {
        match self {
            Stored::Bytes(b) => Ok(Cow::Borrowed(&b[start as usize..start as usize + len])),
            #[cfg(feature = "fs")]
            Stored::File(f) => f.read(start, len).map(Cow::Owned),
        }
    }
}

impl fmt::Debug for Stored {
    // Not the bytes themselves: a bank's tokens run to gigabytes.
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{} bytes", self.len())
    }
}

/// The tokens of a loaded bank, read on demand.
#[derive(Clone, Debug)]
pub(crate) struct StoredTokens {
    stored: Arc<Stored>,
    /// Byte offset of the tokens tensor in the file.
    offset: u64,
    row_len: usize,
    pub origin: String,
}

impl StoredTokens {
    fn bytes(&self, row: usize) -> Result<Cow<'_, [u8]>> {
        let row_bytes = self.row_len * 4;
        self.stored.read(self.offset + (row * row_bytes) as u64, row_bytes)
    }
    /// Decoded per 4 bytes, never cast: the data may sit at any alignment.
    pub fn row(&self, row: usize) -> Result<Vec<f32>> {
        Ok(self.bytes(row)?.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
    }
}

#[derive(Serialize, Deserialize)]
struct GridJson {
    min: [f32; 3],
    voxel: f32,
    dims: [u32; 3],
}

/// Refuses what cannot even hold a safetensors header's length.
fn check_length(len: u64, origin: &str) -> Result<()> {
    if len < 8 {
        return Err(Error::Bank { origin: origin.to_string(), problem: format!("{len} bytes is too short to be a safetensors file (truncated?)") });
    }
    Ok(())
}

impl Bank {
    /// Validate and take a bank file's bytes, as [`Bank::load`] does a file's (module
    /// docs); `origin` names them in errors.
    pub fn from_bytes(bytes: Vec<u8>, origin: &str) -> Result<Bank> {
        Bank::parse(Stored::Bytes(bytes), origin.to_string())
    }

    /// Everything but the tokens is read here: the header, the keys and the stamps.
    fn parse(stored: Stored, origin: String) -> Result<Bank> {
        let bad = |problem: String| Error::Bank { origin: origin.clone(), problem };
        let file_len = stored.len();
        check_length(file_len, &origin)?;
        let header_len = u64::from_le_bytes(stored.read(0, 8)?[..].try_into().expect("8 bytes"));
        if header_len > MAX_HEADER || 8 + header_len > file_len {
            return Err(bad(format!("not a readable safetensors file (a header of {header_len} bytes in a file of {file_len}); is it truncated or corrupt?")));
        }
        let header_len = header_len as usize;
        let header_bytes = stored.read(8, header_len)?;
        let header: Metadata = std::str::from_utf8(&header_bytes)
            .map_err(|e| e.to_string())
            .and_then(|text| serde_json::from_str(text).map_err(|e| e.to_string()))
            .map_err(|e| bad(format!("not a readable safetensors file (its header: {e}); is it truncated or corrupt?")))?;
        let md = header.metadata().clone().unwrap_or_default();
        let get = |key: &str| md.get(key).map(String::as_str).ok_or_else(|| bad(format!("metadata has no {key:?}; not a memocc bank?")));
        if get("format")? != FORMAT {
            return Err(bad(format!("metadata format is {:?}, expected {FORMAT:?}", get("format")?)));
        }
        if get("version")?.trim() != FORMAT_VERSION.to_string() {
            return Err(bad(format!("metadata version is {:?}, this build reads version {FORMAT_VERSION}", get("version")?)));
        }
        let json = |key: &str| -> Result<serde_json::Value> {
            serde_json::from_str(get(key)?).map_err(|e| bad(format!("metadata {key} is not valid JSON: {e}")))
        };
        let parse = |key: &str| -> Result<u64> { get(key)?.trim().parse().map_err(|_| bad(format!("metadata {key} = {:?} is not a whole number", md[key]))) };
        let g: GridJson = serde_json::from_value(json("grid")?).map_err(|e| bad(format!("metadata grid: {e}")))?;
        let triple = |key: &str| -> Result<[u32; 3]> { serde_json::from_value(json(key)?).map_err(|e| bad(format!("metadata {key}: {e} (expected [x, y, z])"))) };
        let key_source = match md.get("learned_key") {
            Some(text) => KeySource::Learned { fingerprint: u64::from_str_radix(text.trim().trim_start_matches("0x"), 16).map_err(|_| bad(format!("metadata learned_key = {text:?} is not a hexadecimal fingerprint")))? },
            None => KeySource::Gaussian { seed: parse("projection_seed")? },
        };
        // The checks of a layout memocc makes, the axes first: `GridSpec::validate`'s
        // product of three u32 can wrap.
        if g.dims.iter().any(|&d| d > 65_535) {
            return Err(bad(format!("metadata grid {:?} has an axis over 65535 voxels", g.dims)));
        }
        let config = BankConfig { key_cells: triple("key_cells")?, key_dim: parse("key_dim")? as usize, key_source, token_factor: triple("token_factor")?, ..BankConfig::default() };
        let layout = BankLayout::new(GridSpec { min: g.min, voxel: g.voxel, dims: g.dims }, parse("channels")? as u32, &config)
            .map_err(|e| bad(format!("metadata describes an impossible layout: {e}")))?;
        let capacity = parse("capacity")? as usize;
        let scene_ids: Vec<String> = serde_json::from_value(json("scene_ids")?).map_err(|e| bad(format!("metadata scene_ids: {e} (expected a list of strings)")))?;

        let mut names: Vec<String> = header.tensors().into_keys().collect();
        names.sort();
        let expected: Vec<&str> = {
            let mut n = NAMES.to_vec();
            n.sort();
            n
        };
        if names.iter().map(|s| s.as_str()).collect::<Vec<_>>() != expected {
            return Err(bad(format!("tensors {names:?}; a bank holds exactly {NAMES:?}")));
        }
        let m = scene_ids.len();
        let (dk, dm) = (layout.key_dim, layout.token_len());
        let data_start = 8 + header_len as u64;
        let mut spans = BTreeMap::new();
        for (name, dtype, shape, size) in [("keys", Dtype::F32, vec![m, dk], 4), ("stamps", Dtype::U64, vec![m], 8), ("tokens", Dtype::F32, vec![m, dm], 4)] {
            let info = header.info(name).expect("names checked above");
            if info.dtype != dtype {
                return Err(bad(format!("tensor {name} has dtype {}, expected {dtype}", info.dtype)));
            }
            if info.shape != shape {
                return Err(bad(format!(
                    "tensor {name} has shape {:?}, expected {shape:?} ({m} scene ids, Dk = {dk}, Dm = {dm} = C {} x token cells {:?})",
                    info.shape,
                    layout.channels,
                    layout.token_dims()
                )));
            }
            let (start, end) = info.data_offsets;
            if end < start || (end - start) as u64 != shape.iter().product::<usize>() as u64 * size {
                return Err(bad(format!("tensor {name} spans bytes {start}..{end}, not the {} its shape {shape:?} needs", shape.iter().product::<usize>() * size as usize)));
            }
            spans.insert(name, (data_start + start as u64, data_start + end as u64));
        }
        // As safetensors requires: the tensors tile the data, which ends the file.
        let mut tiles: Vec<(u64, u64)> = spans.values().copied().collect();
        tiles.sort_unstable();
        let tiled = tiles.windows(2).all(|w| w[0].1 == w[1].0) && tiles[0].0 == data_start;
        if !tiled || tiles[2].1 != file_len {
            return Err(bad(format!("not a readable safetensors file: the tensors' data ({tiles:?}) does not fill bytes {data_start}..{file_len} exactly; is it truncated?")));
        }
        if capacity == 0 {
            return Err(bad("capacity 0: a bank holds at least one entry".to_string()));
        }
        if m > capacity {
            return Err(bad(format!("{m} entries, more than its capacity {capacity}")));
        }
        let span = |name: &str| -> Result<Cow<'_, [u8]>> {
            let (start, end) = spans[name];
            stored.read(start, (end - start) as usize)
        };
        let keys: Vec<f32> = span("keys")?.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        for (i, key) in keys.chunks_exact(dk.max(1)).enumerate() {
            if let Some(j) = key.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("entry {i} ({}): key value {j} is {}", scene_ids[i], key[j])));
            }
            let norm = super::keys::dot(key, key).sqrt();
            if !((norm - 1.0).abs() <= search::NORM_TOLERANCE) {
                return Err(bad(format!("entry {i} ({}): key norm is {norm}, keys must be unit vectors", scene_ids[i])));
            }
        }
        let stamps: Vec<u64> = span("stamps")?.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))).collect();
        let index = search::Index::from_keys(&keys, dk);
        let tokens_at = spans["tokens"].0;
        let stored = StoredTokens { stored: Arc::new(stored), offset: tokens_at, row_len: dm, origin };
        let clock = stamps.iter().copied().max().unwrap_or(0);
        Ok(Bank { layout, capacity, keys, index, stamps, scene_ids, tokens: (0..m).map(Token::Stored).collect(), stored: Some(stored), clock })
    }

    fn metadata(&self) -> BTreeMap<&'static str, String> {
        let l = &self.layout;
        let key_source = match l.key_source {
            KeySource::Gaussian { seed } => ("projection_seed", seed.to_string()),
            KeySource::Learned { fingerprint } => ("learned_key", format!("{fingerprint:#018x}")),
        };
        BTreeMap::from([
            key_source,
            ("format", FORMAT.to_string()),
            ("version", FORMAT_VERSION.to_string()),
            ("grid", text(&GridJson { min: l.grid.min, voxel: l.grid.voxel, dims: l.grid.dims })),
            ("channels", l.channels.to_string()),
            ("key_cells", text(&l.key_cells)),
            ("key_dim", l.key_dim.to_string()),
            ("token_factor", text(&l.token_factor)),
            ("token_dims", text(&l.token_dims())),
            ("capacity", self.capacity.to_string()),
            ("scene_ids", text(&self.scene_ids)),
            (
                "description",
                "memocc long-term memory bank (LmeB): keys = normalize(projection (gaussian from projection_seed, or the weights' learned lmeb.key layer named by learned_key) of the visibility-masked observation pooled over key_cells), \
                 tokens = memory average-pooled by token_factor (channel-major), stamps = logical last-use clock"
                    .to_string(),
            ),
        ])
    }

    /// The file [`Bank::save`] writes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        self.write(&mut out).expect("writing to memory does not fail");
        out
    }

    /// Streams the tensors, copying stored tokens straight from the old file, so saving
    /// a large bank needs no second copy in memory.
    fn write(&self, w: &mut impl Write) -> std::io::Result<()> {
        let (m, dk, dm) = (self.len(), self.layout.key_dim, self.layout.token_len());
        let sizes = [m * dk * 4, m * 8, m * dm * 4];
        let mut header = BTreeMap::new();
        header.insert("__metadata__".to_string(), serde_json::json!(self.metadata()));
        let mut offset = 0;
        for (name, (dtype, shape), size) in [("keys", ("F32", vec![m, dk])), ("stamps", ("U64", vec![m])), ("tokens", ("F32", vec![m, dm]))]
            .into_iter()
            .zip(sizes)
            .map(|((n, s), z)| (n, s, z))
        {
            header.insert(name.to_string(), serde_json::json!({ "dtype": dtype, "shape": shape, "data_offsets": [offset, offset + size] }));
            offset += size;
        }
        let mut json = serde_json::to_vec(&header).expect("strings and numbers always serialize");
        // Padded with spaces to 8 bytes, as safetensors does, so the data is aligned.
        json.resize(json.len().next_multiple_of(8), b' ');
        w.write_all(&(json.len() as u64).to_le_bytes())?;
        w.write_all(&json)?;
        for k in &self.keys {
            w.write_all(&k.to_le_bytes())?;
        }
        for s in &self.stamps {
            w.write_all(&s.to_le_bytes())?;
        }
        for token in &self.tokens {
            match token {
                Token::Stored(row) => {
                    let stored = self.stored.as_ref().expect("stored tokens come with their store");
                    w.write_all(&stored.bytes(*row).map_err(std::io::Error::other)?)?
                }
                Token::Owned(t) => {
                    for v in t.iter() {
                        w.write_all(&v.to_le_bytes())?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// Compact JSON text: safetensors metadata values are strings.
fn text<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("plain data always serializes")
}
