//! List files: one entry per line, blank lines and `#` lines skipped. `memocc run
//! --scenes` and `memocc compare` take lists of scene folders; `memocc eval --list`
//! takes `PRED GT` pairs, so the line reading is shared and the meaning of a line is
//! the caller's.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The entries of a list file, trimmed, without blank and `#` lines.
pub fn read_list_lines(path: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
    Ok(text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')).map(String::from).collect())
}

/// A list of scene folders. A relative line is relative to the list file's folder (so
/// that a list travels with the scenes it names, whatever the working directory);
/// an absolute line is kept as it is.
pub fn read_scene_list(path: &Path) -> Result<Vec<PathBuf>> {
    let base = path.parent().unwrap_or(Path::new("."));
    // `join` keeps an absolute line as it is.
    Ok(read_list_lines(path)?.iter().map(|line| base.join(line)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_lines_follow_the_list_and_absolute_lines_stay() {
        let dir = std::env::temp_dir().join(format!("memocc-io-scene-list-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let list = dir.join("scenes.txt");
        let absolute = std::env::temp_dir().join("elsewhere").join("s9");
        std::fs::write(&list, format!("# rooms\n\n  s1  \nsub/s2\n   # indented comment\n{}\n", absolute.display())).unwrap();
        assert_eq!(read_scene_list(&list).unwrap(), vec![dir.join("s1"), dir.join("sub/s2"), absolute]);

        std::fs::write(&list, "# only comments\n\n").unwrap();
        assert!(read_scene_list(&list).unwrap().is_empty());

        let missing = dir.join("missing.txt");
        let err = read_scene_list(&missing).unwrap_err().to_string();
        assert!(err.contains("missing.txt"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
