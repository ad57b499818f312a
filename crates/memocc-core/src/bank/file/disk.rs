//! The bank file on disk (feature `fs`): load, atomic save, and read-modify-write under
//! the sidecar lock (the parent module's docs). A path that is a symbolic link means the
//! file it names ([`resolve`]).
//!
//! Reads hold a shared lock on the sidecar: loading (header, keys, stamps) and each
//! token a hit reads later, by a positioned read from the file opened at load. A memocc
//! writer, here or on another host of a network filesystem, takes the exclusive lock,
//! so it cannot replace the file while a read is under way, and a read that fails
//! anyway (a file replaced by something else: NFS's stale handle) is an error of that
//! token's retrieval, not a fault as with a memory map.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use super::Stored;
use crate::atomic::folder;
use crate::bank::{Bank, BankLayout};
use crate::{Error, Result};

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// The sidecar lock file of a bank (of the file a link names: [`resolve`]).
pub fn lock_path(path: &Path) -> PathBuf {
    let path = resolve(path).unwrap_or_else(|_| path.to_path_buf());
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    path.with_file_name(name)
}

/// The file a bank path names: a symbolic link followed to its target (a relative one
/// from the link's folder; chains too), so that every link to one bank takes the same
/// lock and a save replaces the target, leaving the link a link. Any other path (a
/// file, or one that does not exist yet) is itself.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    let mut at = path.to_path_buf();
    // Linux's own limit on a chain of links.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&at) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let target = std::fs::read_link(&at).map_err(io(&at))?;
                at = if target.is_absolute() { target } else { folder(&at).join(target) };
            }
            _ => return Ok(at),
        }
    }
    Err(Error::Io { path: path.to_path_buf(), source: std::io::Error::other("more than 40 symbolic links in a chain") })
}

impl Bank {
    /// Load and validate a bank file (module docs): everything but the tokens is read.
    pub fn load(path: &Path) -> Result<Bank> {
        let file = BankFile::open(path)?;
        let _shared = file.shared_lock();
        Bank::parse(Stored::File(file), path.display().to_string())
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

    /// Atomic save (module docs), streamed, so a large bank needs no second copy in memory.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::atomic::replace_file(&resolve(path)?, |tmp| {
            let mut w = BufWriter::with_capacity(1 << 22, File::create(tmp)?);
            self.write(&mut w)?;
            w.into_inner().map_err(|e| e.into_error())?.sync_all()
        })
    }
}

/// A bank file opened for reading: its length at open, and its sidecar lock.
pub(crate) struct BankFile {
    file: File,
    len: u64,
    lock: PathBuf,
    path: PathBuf,
}

impl BankFile {
    fn open(path: &Path) -> Result<BankFile> {
        let file = File::open(path).map_err(io(path))?;
        let len = file.metadata().map_err(io(path))?.len();
        Ok(BankFile { file, len, lock: lock_path(path), path: path.to_path_buf() })
    }

    pub(crate) fn len(&self) -> u64 {
        self.len
    }

    /// `len` bytes at `start`, under the shared lock.
    pub(crate) fn read(&self, start: u64, len: usize) -> Result<Vec<u8>> {
        let _shared = self.shared_lock();
        let mut bytes = vec![0; len];
        read_at(&self.file, &mut bytes, start).map_err(io(&self.path))?;
        Ok(bytes)
    }

    /// The shared lock on the sidecar while it lives; none when this process holds the
    /// exclusive one (its own update reading the bank: flock would wait on itself) or
    /// when the sidecar cannot be opened (a bank in a folder this user cannot write).
    fn shared_lock(&self) -> Option<File> {
        if exclusive_holds().iter().any(|held| held == &self.lock) {
            return None;
        }
        let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&self.lock).or_else(|_| File::open(&self.lock)).ok()?;
        fs4::FileExt::lock_shared(&file).ok()?;
        Some(file)
    }
}

/// A positioned read that leaves the file's cursor alone (so a shared `File` needs no lock).
#[cfg(unix)]
fn read_at(file: &File, bytes: &mut [u8], start: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, bytes, start)
}

#[cfg(windows)]
fn read_at(file: &File, mut bytes: &mut [u8], mut start: u64) -> std::io::Result<()> {
    while !bytes.is_empty() {
        match std::os::windows::fs::FileExt::seek_read(file, bytes, start)? {
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => (bytes, start) = (&mut bytes[n..], start + n as u64),
        }
    }
    Ok(())
}

/// The sidecars this process holds exclusively (a `BankLock` alive).
fn exclusive_holds() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    static HELD: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    HELD.lock().unwrap_or_else(|e| e.into_inner())
}

/// An exclusive hold on a bank: the advisory lock on its sidecar, released on drop.
pub struct BankLock {
    file: File,
    lock: PathBuf,
}

impl BankLock {
    /// Block until this process holds the bank's lock.
    pub fn acquire(path: &Path) -> Result<BankLock> {
        let lock = lock_path(path);
        let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock).map_err(io(&lock))?;
        fs4::FileExt::lock(&file).map_err(io(&lock))?;
        exclusive_holds().push(lock.clone());
        Ok(BankLock { file, lock })
    }
}

impl Drop for BankLock {
    fn drop(&mut self) {
        let mut held = exclusive_holds();
        if let Some(i) = held.iter().position(|h| h == &self.lock) {
            held.swap_remove(i);
        }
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
    let path = &resolve(path)?;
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
    let path = &resolve(path)?;
    let _lock = BankLock::acquire(path)?;
    remove_orphans(path);
    let mut bank = Bank::load(path)?;
    let out = change(&mut bank)?;
    bank.save(path)?;
    Ok(out)
}
