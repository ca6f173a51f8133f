//! Atomic file output: write to a temporary name in the same directory, sync, rename.
//! A failed or interrupted write never leaves a partial file under the final name.
//! Also [`read_text`] (from `reentry_metrology::text`), the one way an input file is read
//! into a string: its errors name the file (and the line of invalid UTF-8), it stops at a
//! size cap, refuses a NUL byte (a binary file or a device such as `/dev/zero`) and drops
//! a UTF-8 byte-order mark. Parsing is the job of the module that owns the format.

use reentry_metrology::error::{Error, Result};
use std::io::Write;
use std::path::Path;

pub use reentry_metrology::text::{MAX_TEXT_BYTES, read_text, read_text_capped, read_text_from};

/// An exclusive advisory lock (`flock`) on a folder, held until dropped. The system
/// releases it when the process dies, so a `kill -9` leaves no stale lock.
#[derive(Debug)]
pub struct DirLock {
    _dir: std::fs::File,
}

/// Lock the folder `dir` for one writer; another process holding it is refused at once
/// with a message naming the folder.
pub fn lock_dir(dir: &Path) -> Result<DirLock> {
    let f = std::fs::File::open(dir)
        .map_err(|e| Error::io(format!("opening {} to lock it", dir.display()), e))?;
    match f.try_lock() {
        Ok(()) => Ok(DirLock { _dir: f }),
        Err(std::fs::TryLockError::WouldBlock) => Err(Error::Config(format!(
            "{} is being written by another reentry process (it holds the folder's lock): \
             wait until it has finished, or write to another folder",
            dir.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(Error::io(format!("locking {}", dir.display()), e))
        }
    }
}

/// Create the output folder `dir` (and its parents); a path that exists as a file is
/// refused by name instead of the system's "File exists".
pub fn create_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::Config(format!(
            "--out {}: is a file, not a folder: give a folder to write into",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(format!("creating {}", dir.display()), e))
}

/// Write `bytes` to `path` atomically (temporary file + fsync + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::Config(format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    // Errors name the target (the temporary name means nothing to the operator).
    let ctx = |what: &str| format!("{what} {}", path.display());
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(ctx("creating"), e))?;
    let res = f
        .write_all(bytes)
        .and_then(|()| f.sync_all())
        .map_err(|e| Error::io(ctx("writing"), e));
    drop(f);
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(format!("renaming to {}", path.display()), e)
    })
}

/// Write a value as pretty JSON (with a trailing newline), atomically.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut s = serde_json::to_string_pretty(value)
        .map_err(|e| Error::Config(format!("serialising {}: {e}", path.display())))?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_and_replaces_without_leftovers() -> Result<()> {
        let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
        let p = dir.path().join("a.json");
        write_atomic(&p, b"one")?;
        write_atomic(&p, b"two")?;
        let got = std::fs::read(&p).map_err(|e| Error::io("read", e))?;
        assert_eq!(got, b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .map_err(|e| Error::io("readdir", e))?
            .filter_map(|e| e.ok())
            .collect();
        assert_eq!(names.len(), 1);
        Ok(())
    }
}
