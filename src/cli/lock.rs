//! Exclusive locks on directories: two processes must never write one run or study directory.

use std::fs::{File, TryLockError};
use std::path::Path;

use anyhow::Context;

/// Holds `path` locked for as long as the returned file lives (the lock goes with the process,
/// however it ends). If another process holds it, fails with `busy`.
pub fn lock_file(path: &Path, busy: impl FnOnce() -> String) -> anyhow::Result<File> {
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(TryLockError::WouldBlock) => Err(anyhow::anyhow!(busy())),
        Err(TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("locking {}", path.display()))
        }
    }
}
