//! Result files that never look complete when they are not: stale summaries are removed before
//! a run, and summaries are written under a temporary name and renamed when complete.

use std::path::Path;

use anyhow::{Context, Result};

/// Removes the files `paths` left by an earlier run, if they exist.
pub fn remove_stale(paths: &[&Path]) -> Result<()> {
    for path in paths {
        match std::fs::remove_file(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(e).with_context(|| format!("removing stale {}", path.display()));
            }
        }
    }
    Ok(())
}

/// Writes `contents` to `path` through `<path>.partial` and a rename, so that a reader never
/// sees a half-written file.
pub fn write_atomically(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    let partial = partial(path);
    std::fs::write(&partial, contents).with_context(|| format!("writing {}", partial.display()))?;
    std::fs::rename(&partial, path)
        .with_context(|| format!("renaming {} to {}", partial.display(), path.display()))
}

/// The temporary name of `path` while it is written.
pub fn partial(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_leaves_no_partial_file_and_stale_files_go() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("summary.json");
        write_atomically(&path, "{}")?;
        assert_eq!(std::fs::read_to_string(&path)?, "{}");
        assert!(!partial(&path).exists());
        remove_stale(&[&path, &dir.join("absent.json")])?;
        assert!(!path.exists());
        Ok(())
    }
}
