//! The bank file (docs/ARCHITECTURE.md section 5): safetensors with `keys [M, Dk] f32`,
//! `stamps [M] u64` and `tokens [M, Dm] f32`, in that order in the data, plus JSON
//! metadata (format, version, grid, channels, key and token layout, capacity, scene ids).
//! Any safetensors reader opens it (`safetensors.torch.load_file` included).
//!
//! - Loading checks the header, names, dtypes and shapes against the metadata, the
//!   version, and that every key is finite and unit norm; it names the problem and
//!   never touches the file. Tokens are not read: the file is memory-mapped and a token
//!   is decoded (and checked) when a hit asks for it, so a million-entry bank needs
//!   memory for its keys alone.
//! - Saving never loses the previous bank: `<name>.tmp-<pid>-<n>` in the same folder,
//!   fsync, rename over the bank, fsync the folder. A crash leaves the old bank or the
//!   new one; the orphaned temporary is removed by the next update.
//! - [`update`] is the one way processes change a shared bank: it takes an exclusive
//!   advisory lock (flock via `fs4`) on the sidecar `<name>.lock`, reloads the bank,
//!   applies the change and saves, so two writers serialise instead of overwriting
//!   each other's entries. The lock lives on a sidecar because the bank itself is
//!   replaced by rename, and a lock on the replaced inode would guard nothing.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use memmap2::Mmap;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use super::keys::KeySource;
use super::{search, Bank, BankLayout, Token};
use crate::{Error, GridSpec, Result};

pub const FORMAT: &str = "memocc-bank";
pub const FORMAT_VERSION: u32 = 1;
const NAMES: [&str; 3] = ["keys", "stamps", "tokens"];

/// The tokens of a loaded file, read on demand.
#[derive(Clone, Debug)]
pub(crate) struct MappedTokens {
    map: Arc<Mmap>,
    /// Byte offset of the tokens tensor in the file.
    offset: usize,
    row_len: usize,
    pub origin: String,
}

impl MappedTokens {
    fn bytes(&self, row: usize) -> &[u8] {
        let start = self.offset + row * self.row_len * 4;
        &self.map[start..start + self.row_len * 4]
    }
    /// Decoded per 4 bytes, never cast: the data may sit at any alignment.
    pub fn row(&self, row: usize) -> Vec<f32> {
        self.bytes(row).chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    }
}

#[derive(Serialize, Deserialize)]
struct GridJson {
    min: [f32; 3],
    voxel: f32,
    dims: [u32; 3],
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// The sidecar lock file of a bank.
pub fn lock_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    path.with_file_name(name)
}

use crate::atomic::folder;

impl Bank {
    /// Load and validate a bank file. See the module docs for what is checked.
    pub fn load(path: &Path) -> Result<Bank> {
        let origin = path.display().to_string();
        let bad = |problem: String| Error::Bank { origin: origin.clone(), problem };
        let file = File::open(path).map_err(io(path))?;
        let len = file.metadata().map_err(io(path))?.len();
        if len < 8 {
            return Err(bad(format!("{len} bytes is too short to be a safetensors file (truncated?)")));
        }
        // SAFETY: memocc never modifies a bank file in place (saves write a new file and
        // rename it over), so the mapped bytes do not change under us; the map keeps
        // the old inode alive after a rename. A foreign program truncating the file in
        // place could still make a later token read fault: that is the documented
        // price of not reading every token at load.
        let map = unsafe { Mmap::map(&file) }.map_err(io(path))?;
        let (header_len, header) = SafeTensors::read_metadata(&map[..])
            .map_err(|e| bad(format!("not a readable safetensors file ({e}); is it truncated or corrupt?")))?;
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
        let layout = BankLayout {
            grid: GridSpec { min: g.min, voxel: g.voxel, dims: g.dims },
            channels: parse("channels")? as u32,
            key_cells: triple("key_cells")?,
            key_dim: parse("key_dim")? as usize,
            key_source: match md.get("learned_key") {
                Some(text) => KeySource::Learned { fingerprint: u64::from_str_radix(text.trim().trim_start_matches("0x"), 16).map_err(|_| bad(format!("metadata learned_key = {text:?} is not a hexadecimal fingerprint")))? },
                None => KeySource::Gaussian { seed: parse("projection_seed")? },
            },
            token_factor: triple("token_factor")?,
        };
        if layout.grid.validate().is_err() || layout.channels == 0 || layout.key_dim == 0 || layout.key_dim > super::MAX_KEY_DIM || layout.key_cells.contains(&0) || layout.token_factor.contains(&0) {
            return Err(bad(format!("metadata describes an impossible layout: {layout:?}")));
        }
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
        let data_start = 8 + header_len;
        let mut spans = BTreeMap::new();
        for (name, dtype, shape) in [("keys", Dtype::F32, vec![m, dk]), ("stamps", Dtype::U64, vec![m]), ("tokens", Dtype::F32, vec![m, dm])] {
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
            spans.insert(name, (data_start + info.data_offsets.0, data_start + info.data_offsets.1));
        }
        if capacity == 0 {
            return Err(bad("capacity 0: a bank holds at least one entry".to_string()));
        }
        if m > capacity {
            return Err(bad(format!("{m} entries, more than its capacity {capacity}")));
        }
        let (ks, ke) = spans["keys"];
        let keys: Vec<f32> = map[ks..ke].chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        for (i, key) in keys.chunks_exact(dk.max(1)).enumerate() {
            if let Some(j) = key.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("entry {i} ({}): key value {j} is {}", scene_ids[i], key[j])));
            }
            let norm = super::keys::dot(key, key).sqrt();
            if !((norm - 1.0).abs() <= search::NORM_TOLERANCE) {
                return Err(bad(format!("entry {i} ({}): key norm is {norm}, keys must be unit vectors", scene_ids[i])));
            }
        }
        let (ss, se) = spans["stamps"];
        let stamps: Vec<u64> = map[ss..se].chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))).collect();
        let index = search::Index::from_keys(&keys, dk);
        let map = Arc::new(map);
        let mapped = MappedTokens { map, offset: spans["tokens"].0, row_len: dm, origin };
        let clock = stamps.iter().copied().max().unwrap_or(0);
        Ok(Bank { layout, capacity, keys, index, stamps, scene_ids, tokens: (0..m).map(Token::Mapped).collect(), mapped: Some(mapped), clock })
    }

    /// Load `path` if it exists, else an empty bank; either way it must fit `layout`.
    pub fn open_or_new(path: &Path, layout: &BankLayout, capacity: usize) -> Result<Bank> {
        if !path.exists() {
            return Ok(Bank::new(layout.clone(), capacity));
        }
        let bank = Bank::load(path)?;
        bank.layout.check_same(layout, &path.display().to_string())?;
        Ok(bank)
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

    /// Atomic save (module docs). Streams the tensors, copying mapped tokens straight
    /// from the old file, so saving a large bank needs no second copy in memory.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::replace_file(path, |tmp| self.write_to(tmp))
    }

    fn write_to(&self, tmp: &Path) -> std::io::Result<()> {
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
        let mut w = BufWriter::with_capacity(1 << 22, File::create(tmp)?);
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
                Token::Mapped(row) => w.write_all(self.mapped.as_ref().expect("mapped tokens come with their map").bytes(*row))?,
                Token::Owned(t) => {
                    for v in t.iter() {
                        w.write_all(&v.to_le_bytes())?;
                    }
                }
            }
        }
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()
    }
}

/// Compact JSON text: safetensors metadata values are strings.
fn text<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("plain data always serializes")
}

/// An exclusive hold on a bank: the advisory lock on its sidecar, released on drop.
pub struct BankLock {
    file: File,
}

impl BankLock {
    /// Block until this process holds the bank's lock.
    pub fn acquire(path: &Path) -> Result<BankLock> {
        let lock = lock_path(path);
        let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock).map_err(io(&lock))?;
        fs4::FileExt::lock(&file).map_err(io(&lock))?;
        Ok(BankLock { file })
    }
}

impl Drop for BankLock {
    fn drop(&mut self) {
        // Closing the file releases the lock too; unlocking first says so explicitly.
        let _ = fs4::FileExt::unlock(&self.file);
    }
}

/// Temporaries left by writers that died mid-save. Only called under the lock, when no
/// other memocc writer can be between its create and its rename.
fn remove_orphans(path: &Path) {
    let (Some(name), Ok(entries)) = (path.file_name(), std::fs::read_dir(folder(path))) else { return };
    let prefix = format!("{}.tmp-", name.to_string_lossy());
    for entry in entries.flatten() {
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Read-modify-write under the lock: load the bank as it is now (or start an empty one
/// with `layout` and `capacity` when there is no file), apply `change`, save. The
/// change sees every entry other processes saved before it got the lock. A bank that
/// does not load, or does not fit `layout`, is refused and left untouched.
pub fn update<T>(path: &Path, layout: &BankLayout, capacity: usize, change: impl FnOnce(&mut Bank) -> Result<T>) -> Result<T> {
    let _lock = BankLock::acquire(path)?;
    remove_orphans(path);
    let mut bank = Bank::open_or_new(path, layout, capacity)?;
    let out = change(&mut bank)?;
    bank.save(path)?;
    Ok(out)
}

/// [`update`] for a bank whose layout is whatever the file says (the `memocc bank`
/// maintenance commands): the file must exist.
pub fn update_existing<T>(path: &Path, change: impl FnOnce(&mut Bank) -> Result<T>) -> Result<T> {
    let _lock = BankLock::acquire(path)?;
    remove_orphans(path);
    let mut bank = Bank::load(path)?;
    let out = change(&mut bank)?;
    bank.save(path)?;
    Ok(out)
}
