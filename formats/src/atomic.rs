//! Whole-file writes through a temporary file in the same folder and a rename: a reader
//! never sees a torn or shorter file, and a failed write (a full disk) leaves the
//! previous version and no temporary behind.

use crate::error::FileError;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `path` with `.tmp` appended (`map.bin` → `map.bin.tmp`).
fn temporary(path: &Path) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    PathBuf::from(tmp)
}

fn write_through(path: &Path, bytes: &[u8], durable: bool) -> Result<(), FileError> {
    let tmp = temporary(path);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| FileError::Io { path: p, source }
    };
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            if durable { f.sync_all() } else { Ok(()) }
        })
        .map_err(io(&tmp))
        .and_then(|()| std::fs::rename(&tmp, path).map_err(io(path)));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Replaces `path` with `bytes` atomically (the data may still sit in the page cache).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_through(path, bytes, false)
}

/// As [`write_atomic`], with the data synced to the disk before the rename (the map,
/// whose loss would cost the most).
pub fn write_atomic_durable(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_through(path, bytes, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("rvipe-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic_durable(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!temporary(&p).exists());
        // Into a folder that does not exist: an error naming the temporary, nothing left.
        let missing = dir.join("no/such/file");
        let e = write_atomic(&missing, b"x").unwrap_err();
        assert!(e.to_string().contains("file.tmp"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
