//! Files that are replaced whole or not at all (weights, banks): write a temporary file
//! in the same folder, fsync it, rename it over the target, fsync the folder.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};

use crate::{Error, Result};

/// The folder a file lives in ("." for a bare name).
pub(crate) fn folder(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.into(), source }
}

/// Replace `path` with what `write` puts in the temporary file it is given (`write`
/// must fsync it). On any error the temporary file is removed and `path` is untouched.
pub fn replace_file(path: &Path, write: impl FnOnce(&Path) -> std::io::Result<()>) -> Result<()> {
    // Unique per process and per save, so two threads saving one path do not collide.
    static SAVES: AtomicU32 = AtomicU32::new(0);
    let name = path.file_name().ok_or_else(|| io(path)(std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name")))?;
    let dir = folder(path);
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(".tmp-{}-{}", std::process::id(), SAVES.fetch_add(1, Ordering::Relaxed)));
    let tmp = dir.join(tmp_name);
    // The new file keeps the old one's permissions (a bank shared by a group stays so).
    let keep_permissions = |tmp: &Path| match std::fs::metadata(path) {
        Ok(old) => std::fs::set_permissions(tmp, old.permissions()),
        Err(_) => Ok(()),
    };
    if let Err(e) = write(&tmp).and_then(|()| keep_permissions(&tmp)).and_then(|()| std::fs::rename(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(path)(e));
    }
    // The rename is durable only once the folder's entry is on disk.
    #[cfg(unix)]
    std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(io(dir))?;
    Ok(())
}

/// [`replace_file`] with `bytes`.
pub fn replace_with_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    replace_file(path, |tmp| {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })
}
