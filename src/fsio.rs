//! Crash-safe file output, shared by every writer in the crate: a file is written to a temporary
//! beside its final path, fsynced, renamed into place and its folder fsynced, so a reader only ever
//! sees the old file or the whole new one. A temporary that is dropped uncommitted (an error, a
//! panic) is removed; temporaries still open when the process is told to stop are removed by
//! [`remove_pending_temporaries`], which a front-end's signal handler calls.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// An I/O failure on a named file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct FsError {
    pub path: PathBuf,
    #[source]
    pub source: io::Error,
}

impl FsError {
    pub fn new(path: &Path, source: io::Error) -> Self {
        FsError {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Temporaries of this process not yet committed or removed.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
static NEXT: AtomicU64 = AtomicU64::new(0);

fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    // A panic while the list was held leaves it consistent (push/retain only): keep using it.
    PENDING.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every temporary still being written (for a signal handler before exit). Returns how
/// many were removed.
pub fn remove_pending_temporaries() -> usize {
    let mut list = pending();
    let n = list.len();
    for p in list.drain(..) {
        let _ = std::fs::remove_file(&p);
    }
    n
}

/// The temporary's name: hidden, in the same folder (so the rename is atomic), unique per process
/// and call, and ending in `.partial` so that a leftover is recognisable.
fn temporary_for(path: &Path) -> Result<PathBuf, FsError> {
    let name = path.file_name().ok_or_else(|| {
        FsError::new(
            path,
            io::Error::new(io::ErrorKind::InvalidInput, "not a file path"),
        )
    })?;
    let mut tmp = std::ffi::OsString::from(".");
    tmp.push(name);
    tmp.push(format!(
        ".{}.{}.partial",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    Ok(path.with_file_name(tmp))
}

/// A file being written through a temporary; [`AtomicFile::commit`] puts it in place, dropping it
/// uncommitted removes the temporary.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path`; the folder must exist.
    pub fn create(path: &Path) -> Result<Self, FsError> {
        let tmp = temporary_for(path)?;
        let file = File::create(&tmp).map_err(|e| FsError::new(&tmp, e))?;
        pending().push(tmp.clone());
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(BufWriter::with_capacity(1 << 16, file)),
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes, fsyncs, renames into place and fsyncs the folder.
    pub fn commit(mut self) -> Result<(), FsError> {
        let writer = self.file.take().expect("file present until commit");
        let file = writer
            .into_inner()
            .map_err(|e| FsError::new(&self.tmp, e.into_error()))?;
        file.sync_all().map_err(|e| FsError::new(&self.tmp, e))?;
        drop(file);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| FsError::new(&self.path, e))?;
        pending().retain(|p| p != &self.tmp);
        sync_parent(&self.path);
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.file
            .as_mut()
            .expect("file present until commit")
            .write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file
            .as_mut()
            .expect("file present until commit")
            .flush()
    }
}

impl io::Seek for AtomicFile {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.file
            .as_mut()
            .expect("file present until commit")
            .seek(pos)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
            pending().retain(|p| p != &self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FsError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| FsError::new(path, e))?;
    f.commit()
}

/// Fsyncs the folder holding `path` so that a rename into it survives a power cut (best effort:
/// not every file system lets a folder be opened for that).
fn sync_parent(path: &Path) {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".partial"))
            .collect()
    }

    #[test]
    fn commit_replaces_whole_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        std::fs::write(&p, b"old").unwrap();
        write_atomic(&p, b"new contents").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new contents");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn dropped_uncommitted_keeps_the_old_file_and_removes_the_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        std::fs::write(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
            assert_eq!(leftovers(dir.path()).len(), 1);
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn missing_folder_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("no/such/out.txt");
        let e = write_atomic(&p, b"x").unwrap_err();
        assert!(e.to_string().contains("out.txt"), "{e}");
    }
}
