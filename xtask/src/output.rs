//! Result files a user can trust, for every command that writes:
//!
//! - **One run at a time per output.** [`OutputDir::lock`] takes an exclusive lock on
//!   `<dir>/.xtask.lock` (an advisory `flock`, released by the kernel when the process ends, even
//!   when it is killed, so a crashed run never leaves a stale lock); a second run into the same
//!   folder is refused at once with exit code 1. A single output file (`morris sample --out F`)
//!   is locked the same way through `.F.lock` beside it.
//! - **Nothing stale looks current.** With the lock held and before anything runs, a command
//!   removes every file it is about to write (and the leftovers of interrupted writes; `square`
//!   and `faults` remove their report first and the files of each case once every case is
//!   checked), so after a refused input, a failure or an interruption the folder holds only this
//!   run's complete files, and no summary. A case folder that this run does not write (left by
//!   an earlier run with other cases, such as `faults --case A` after a full run) is named in
//!   the report as not from this run (`cases::earlier_folders`).
//! - **No file is half-written.** Every file is written as `<stem>.partial.<ext>` and renamed
//!   when complete ([`write_atomically`], [`with_partial`], [`AtomicFile`]); the summary or
//!   report is written last, so its presence says the run finished.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Component, Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};

use crate::text;

/// The name of the lock file of an output folder.
pub const LOCK_FILE: &str = ".xtask.lock";

/// An exclusive lock on an output (a folder, or one file), held until dropped.
#[derive(Debug)]
pub struct Lock {
    _file: File,
}

impl Lock {
    /// Locks `lock_path` (created if absent, never removed: removing a lock file would let two
    /// runs lock two different files of the same name). `what` names the output in the error.
    fn acquire(lock_path: &Path, what: &Path) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(lock_path)
            .with_context(|| format!("creating the lock file {}", lock_path.display()))?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(anyhow!(
                "{} is being written by another run of cargo xtask (it holds the lock {}); wait for it to finish or choose another output",
                what.display(),
                lock_path.display()
            )),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("locking {}", lock_path.display()))
            }
        }
    }

    /// Locks the single output file `path` through `.<name>.lock` in its folder (created).
    pub fn file(path: &Path) -> Result<Self> {
        let dir = parent(path);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut name = std::ffi::OsString::from(".");
        name.push(path.file_name().unwrap_or_default());
        name.push(".lock");
        Self::acquire(&dir.join(name), path)
    }
}

/// The folder of `path` (`.` for a bare file name).
fn parent(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// An output folder, created and locked for this run.
#[derive(Debug)]
pub struct OutputDir {
    dir: PathBuf,
    _lock: Lock,
}

impl OutputDir {
    /// Creates `dir` if needed and locks it (see the module documentation).
    pub fn lock(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let lock = Lock::acquire(&dir.join(LOCK_FILE), dir)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            _lock: lock,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The path of the file `name` in the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The subfolder of a case: `name` must be one plain folder name (see [`check_folder_name`]);
    /// created if absent.
    pub fn case_dir(&self, name: &str) -> Result<PathBuf> {
        check_folder_name(name)?;
        let dir = self.dir.join(name);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(dir)
    }
}

/// Checks that a case's `name` is a single plain folder name: not empty, not `.` or `..`, no
/// separator and no control character, so that `out.join(name)` stays inside `out`.
pub fn check_folder_name(name: &str) -> Result<()> {
    let mut components = Path::new(name).components();
    let plain = matches!(components.next(), Some(Component::Normal(c)) if c == name)
        && components.next().is_none();
    if !plain || name.contains(['/', '\\']) || name.chars().any(char::is_control) {
        bail!(
            "`name` \"{}\" is not a plain folder name (not `.` or `..`, no separators or control characters): it names the case's output folder",
            text::name(name)
        );
    }
    Ok(())
}

/// Removes the files `paths` left by an earlier run, and their partial versions, if they exist.
pub fn remove_stale(paths: &[&Path]) -> Result<()> {
    for path in paths {
        for p in [path.to_path_buf(), partial(path)] {
            match std::fs::remove_file(&p) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e).with_context(|| format!("removing stale {}", p.display()));
                }
            }
        }
    }
    Ok(())
}

/// Removes the files of `dir` whose names start with `prefix` and end with `suffix` (the
/// per-parameter or per-metric files of an earlier run, whose names this run may not repeat),
/// and their partial versions.
pub fn remove_stale_matching(dir: &Path, prefix: &str, suffix: &str) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", dir.display())),
    };
    let partial_suffix = format!(".partial{suffix}");
    for entry in entries {
        let entry = entry.with_context(|| format!("reading {}", dir.display()))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let ours = name.starts_with(prefix)
            && (name.ends_with(suffix) || name.ends_with(&partial_suffix))
            && entry.file_type().is_ok_and(|t| t.is_file());
        if ours {
            remove_stale(&[&entry.path()])?;
        }
    }
    Ok(())
}

/// Writes `contents` to `path` through its partial name and a rename, so that a reader never
/// sees a half-written file.
pub fn write_atomically(path: &Path, contents: impl AsRef<[u8]>) -> Result<()> {
    with_partial(path, |partial| {
        std::fs::write(partial, contents.as_ref())
            .with_context(|| format!("writing {}", partial.display()))
    })
}

/// Runs `write` on the partial name of `path` and renames the result to `path`; if `write`
/// fails, the partial file is removed and the error returned.
pub fn with_partial<T>(path: &Path, write: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
    let partial = partial(path);
    match write(&partial) {
        Ok(value) => {
            std::fs::rename(&partial, path)
                .with_context(|| format!("renaming {} to {}", partial.display(), path.display()))?;
            Ok(value)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

/// The temporary name of `path` while it is written: `.partial` before the extension
/// (`summary.partial.json`), so that writers that choose the format by extension (PNG) work.
pub fn partial(path: &Path) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default();
    let mut name = stem.to_os_string();
    name.push(".partial");
    if let Some(ext) = path.extension() {
        name.push(".");
        name.push(ext);
    }
    path.with_file_name(name)
}

/// A file being written under its partial name; [`AtomicFile::commit`] flushes it and renames it
/// to its final name. Dropped without a commit, it removes the partial file.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    partial: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let partial = partial(path);
        let file =
            File::create(&partial).with_context(|| format!("creating {}", partial.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            writer: Some(BufWriter::new(file)),
        })
    }

    /// Flushes the file and gives it its final name.
    pub fn commit(mut self) -> Result<()> {
        let writer = self.writer.take().context("file already committed")?;
        let file = writer
            .into_inner()
            .map_err(|e| anyhow!("writing {}: {}", self.partial.display(), e.error()))?;
        file.sync_all()
            .with_context(|| format!("writing {}", self.partial.display()))?;
        std::fs::rename(&self.partial, &self.path).with_context(|| {
            format!(
                "renaming {} to {}",
                self.partial.display(),
                self.path.display()
            )
        })
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match &mut self.writer {
            Some(w) => w.write(buf),
            None => Err(std::io::Error::other("file already committed")),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.writer {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("xtask-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn atomic_write_leaves_no_partial_file_and_stale_files_go() -> Result<()> {
        let dir = temp("atomic");
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("summary.json");
        write_atomically(&path, "{}")?;
        assert_eq!(std::fs::read_to_string(&path)?, "{}");
        assert!(!partial(&path).exists());
        assert_eq!(partial(&path), dir.join("summary.partial.json"));
        std::fs::write(partial(&path), "half")?;
        remove_stale(&[&path, &dir.join("absent.json")])?;
        assert!(!path.exists() && !partial(&path).exists());
        // A failed write leaves neither the file nor its partial version.
        let failed = with_partial(&path, |p| -> Result<()> {
            std::fs::write(p, "half")?;
            bail!("the run failed")
        });
        assert!(failed.is_err() && !path.exists() && !partial(&path).exists());
        // An abandoned AtomicFile removes its partial file; a committed one is complete.
        let mut file = AtomicFile::create(&path)?;
        file.write_all(b"abc")?;
        drop(file);
        assert!(!path.exists() && !partial(&path).exists());
        let mut file = AtomicFile::create(&path)?;
        file.write_all(b"abc")?;
        file.commit()?;
        assert_eq!(std::fs::read_to_string(&path)?, "abc");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn stale_files_matching_a_pattern_go_and_others_stay() -> Result<()> {
        let dir = temp("matching");
        std::fs::create_dir_all(&dir)?;
        for name in [
            "oat_a.png",
            "oat_b.partial.png",
            "oat_c.csv",
            "notes.png",
            "oat.png",
        ] {
            std::fs::write(dir.join(name), "x")?;
        }
        remove_stale_matching(&dir, "oat_", ".png")?;
        let mut left: Vec<String> = std::fs::read_dir(&dir)?
            .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect::<std::io::Result<_>>()?;
        left.sort();
        assert_eq!(left, ["notes.png", "oat.png", "oat_c.csv"]);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn a_locked_folder_refuses_a_second_run_until_released() -> Result<()> {
        let dir = temp("lock");
        let first = OutputDir::lock(&dir)?;
        let second = OutputDir::lock(&dir).expect_err("locked twice");
        assert!(
            second.to_string().contains("another run") && second.to_string().contains(LOCK_FILE),
            "{second}"
        );
        drop(first);
        let again = OutputDir::lock(&dir)?;
        let file = dir.join("design.csv");
        let held = Lock::file(&file)?;
        assert!(Lock::file(&file).is_err());
        drop((held, again));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn case_names_are_plain_folder_names() {
        for good in ["nominal", "end_stop", "a.b", "ünï"] {
            assert!(check_folder_name(good).is_ok(), "{good}");
        }
        for bad in [
            "", ".", "..", "a/b", "../x", "/abs", "a\\b", "a\0b", "tab\t",
        ] {
            let e = check_folder_name(bad).expect_err(bad).to_string();
            assert!(!e.contains('\0'), "{e}");
        }
    }
}
