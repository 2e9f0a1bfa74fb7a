//! An episode's output folder, held by one run at a time.
//!
//! A run takes an exclusive lock on `<folder>/.pgcem.lock` (an advisory `flock`,
//! released by the kernel when the process ends, however it ends) before it
//! removes an earlier run's outputs or writes its own, so two runs never mix
//! their files in one folder: the second is refused with one line naming the
//! first. The lock file holds the pid of its run and is removed when the run ends.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Name of the lock file inside a locked output folder.
pub const LOCK_FILE: &str = ".pgcem.lock";

/// Why an output folder cannot be taken.
#[derive(Debug, thiserror::Error)]
pub enum OutDirError {
    #[error(
        "output folder {path} is in use by another run (pid {pid}); wait for it to end or pick another --out"
    )]
    InUse { path: PathBuf, pid: String },
    #[error("cannot lock output folder {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// An output folder this run holds until it is dropped.
#[derive(Debug)]
pub struct OutDir {
    path: PathBuf,
    lock: Option<File>,
}

impl OutDir {
    /// Creates `path` if needed and takes its lock; fails at once if a live run holds it.
    pub fn lock(path: impl Into<PathBuf>) -> Result<Self, OutDirError> {
        let path = path.into();
        let io = |source| OutDirError::Io { path: path.clone(), source };
        std::fs::create_dir_all(&path).map_err(io)?;
        let lock_path = path.join(LOCK_FILE);
        loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&lock_path)
                .map_err(io)?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let mut pid = String::new();
                    let _ = file.read_to_string(&mut pid);
                    let pid = if pid.trim().is_empty() { "unknown".into() } else { pid.trim().to_owned() };
                    return Err(OutDirError::InUse { path, pid });
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
            }
            // The run before us may have removed the file between our open and our
            // lock: then we hold a lock on a file nobody else can see. Start again.
            let same_file = match (file.metadata(), std::fs::metadata(&lock_path)) {
                (Ok(held), Ok(named)) => held.ino() == named.ino() && held.dev() == named.dev(),
                _ => false,
            };
            if !same_file {
                continue;
            }
            file.set_len(0).map_err(io)?;
            write!(file, "{}", std::process::id()).map_err(io)?;
            return Ok(Self { path, lock: Some(file) });
        }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutDir {
    /// Removes the lock file while the lock is still held, then releases it.
    fn drop(&mut self) {
        if let Some(file) = self.lock.take() {
            let _ = std::fs::remove_file(self.path.join(LOCK_FILE));
            drop(file);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_folder_is_refused_and_free_again_once_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        let first = OutDir::lock(&out).unwrap();
        assert_eq!(std::fs::read_to_string(out.join(LOCK_FILE)).unwrap(), std::process::id().to_string());
        let e = OutDir::lock(&out).unwrap_err();
        assert!(
            matches!(&e, OutDirError::InUse { pid, .. } if *pid == std::process::id().to_string()),
            "{e}"
        );
        assert!(e.to_string().contains("is in use by another run"), "{e}");
        drop(first);
        assert!(!out.join(LOCK_FILE).exists(), "the lock file goes with its run");
        let again = OutDir::lock(&out).unwrap();
        assert_eq!(again.path(), out.as_path());
    }

    #[test]
    fn a_stale_lock_file_of_a_dead_run_does_not_block() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LOCK_FILE), "999999").unwrap();
        let held = OutDir::lock(dir.path()).unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap(),
            std::process::id().to_string()
        );
        drop(held);
    }
}
