//! The bank file on disk (feature `fs`): load through a memory map, atomic save, and
//! read-modify-write under the sidecar lock (the parent module's docs). A path that is
//! a symbolic link means the file it names ([`resolve`]).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use super::{check_length, FileBytes};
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
    /// Load and validate a bank file. See the module docs for what is checked.
    pub fn load(path: &Path) -> Result<Bank> {
        let origin = path.display().to_string();
        let file = File::open(path).map_err(io(path))?;
        check_length(file.metadata().map_err(io(path))?.len(), &origin)?;
        // SAFETY: memocc never modifies a bank file in place (saves write a new file and
        // rename it over), so the mapped bytes do not change under us; the map keeps
        // the old inode alive after a rename. A foreign program truncating the file in
        // place could still make a later token read fault: that is the documented
        // price of not reading every token at load.
        let map = unsafe { Mmap::map(&file) }.map_err(io(path))?;
        Bank::parse(FileBytes::Mapped(map), origin)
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
