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
        // Listed before it exists, under the lock a signal handler takes: a handler never misses
        // a temporary that is on disk.
        let file = {
            let mut list = pending();
            list.push(tmp.clone());
            match File::create(&tmp) {
                Ok(f) => f,
                Err(e) => {
                    list.retain(|p| p != &tmp);
                    return Err(FsError::new(&tmp, e));
                }
            }
        };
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

    /// Flushes and fsyncs the temporary without putting it in place: after this only the
    /// rename of [`AtomicFile::commit`] is left, which is what [`commit_all`] relies on.
    pub fn sync(&mut self) -> Result<(), FsError> {
        let writer = self.file.as_mut().expect("file present until commit");
        writer.flush().map_err(|e| FsError::new(&self.tmp, e))?;
        writer
            .get_ref()
            .sync_all()
            .map_err(|e| FsError::new(&self.tmp, e))
    }

    /// Flushes, fsyncs, renames into place and fsyncs the folder.
    pub fn commit(self) -> Result<(), FsError> {
        let path = self.path.clone();
        self.commit_no_dir_sync()?;
        sync_parent(&path);
        Ok(())
    }

    /// As [`AtomicFile::commit`], leaving the folder's fsync to the caller (once for many files
    /// of one folder, as a checkpoint's tiles).
    pub fn commit_no_dir_sync(mut self) -> Result<(), FsError> {
        self.sync()?;
        let writer = self.file.take().expect("file present until commit");
        // Flushed by sync(): into_inner cannot fail any more, but say so if it does.
        let file = writer
            .into_inner()
            .map_err(|e| FsError::new(&self.tmp, e.into_error()))?;
        drop(file);
        if let Err(e) = std::fs::rename(&self.tmp, &self.path) {
            let _ = std::fs::remove_file(&self.tmp);
            pending().retain(|p| p != &self.tmp);
            return Err(FsError::new(&self.path, e));
        }
        pending().retain(|p| p != &self.tmp);
        Ok(())
    }
}

/// Puts several files in place together: every one is flushed and fsynced first, then each is
/// renamed, so that a failure while writing (a full disk) leaves every old file as it was, and
/// only the renames themselves, which do not need space, remain between old and new.
pub fn commit_all(mut files: Vec<AtomicFile>) -> Result<(), FsError> {
    for f in &mut files {
        f.sync()?;
    }
    for f in files {
        f.commit()?;
    }
    Ok(())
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

impl std::fmt::Debug for AtomicFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AtomicFile")
            .field("path", &self.path)
            .field("tmp", &self.tmp)
            .finish_non_exhaustive()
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

/// Removes every temporary still being written and ends the process with `code`, holding the
/// list so that no new temporary appears in between (for a SIGINT/SIGTERM handler).
pub fn remove_pending_temporaries_and_exit(code: i32) -> ! {
    let mut list = pending();
    for p in list.drain(..) {
        let _ = std::fs::remove_file(&p);
    }
    std::process::exit(code)
}

/// Writes `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FsError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| FsError::new(path, e))?;
    f.commit()
}

/// Why a set of output paths was refused before any work.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    #[error("{path}: not a file path")]
    NotAFile { path: PathBuf },
    #[error("{path}: its folder {folder} does not exist")]
    NoFolder { path: PathBuf, folder: PathBuf },
    #[error("{path}: is a folder, not a file")]
    IsFolder { path: PathBuf },
    #[error("{path}: is the input {input}; an output never replaces an input")]
    IsInput { path: PathBuf, input: PathBuf },
    #[error("{path}: is a file of the input folder {folder}; an output never replaces an input")]
    InInput { path: PathBuf, folder: PathBuf },
    #[error("{path} and {other} are the same file: every output needs its own")]
    SameOutput { path: PathBuf, other: PathBuf },
    #[error("{path} exists")]
    Exists { path: PathBuf },
}

/// What the outputs of one command are checked against.
#[derive(Debug, Default, Clone)]
pub struct Inputs<'a> {
    /// Files read (a config, a profile).
    pub files: Vec<&'a Path>,
    /// Folders read: the folder itself and every file in it (to a few levels) are inputs.
    pub folders: Vec<&'a Path>,
}

/// The path as the file system resolves it, for a path that may not exist yet: its folder made
/// canonical, and its name, or the file itself (through any symbolic link) where it exists.
fn resolved(path: &Path) -> Result<PathBuf, OutputError> {
    if let Ok(p) = std::fs::canonicalize(path) {
        return Ok(p);
    }
    let name = path.file_name().ok_or_else(|| OutputError::NotAFile {
        path: path.to_path_buf(),
    })?;
    let folder = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let dir = std::fs::canonicalize(folder).map_err(|_| OutputError::NoFolder {
        path: path.to_path_buf(),
        folder: folder.to_path_buf(),
    })?;
    if !dir.is_dir() {
        return Err(OutputError::NoFolder {
            path: path.to_path_buf(),
            folder: folder.to_path_buf(),
        });
    }
    Ok(dir.join(name))
}

/// Device and inode of an existing file (hard links and bind mounts share them).
fn identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// Identities of the files under `dir`, to `depth` folder levels (a sequence: the folder,
/// `frames/`, `white/`).
fn identities_under(dir: &Path, depth: u32, out: &mut Vec<((u64, u64), PathBuf)>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if let Some(id) = identity(&p) {
            out.push((id, p.clone()));
        }
        if depth > 0 && p.is_dir() {
            identities_under(&p, depth - 1, out);
        }
    }
}

/// Checks, before any work, that every output can be written and replaces nothing it must not:
/// each names a file in an existing, writable folder; none is an input file, an input folder or
/// a file inside one (compared by canonical path and by file identity, so symbolic and hard
/// links are seen through); no two outputs are the same file; and, unless `overwrite`, none
/// exists. `overwrite` never lifts the other rules. Returns the resolved outputs.
pub fn check_distinct_outputs(
    outputs: &[&Path],
    inputs: &Inputs<'_>,
    overwrite: bool,
) -> Result<Vec<PathBuf>, OutputError> {
    let mut resolved_outputs: Vec<PathBuf> = Vec::with_capacity(outputs.len());
    let input_files: Vec<(PathBuf, &Path)> = inputs
        .files
        .iter()
        .filter_map(|p| std::fs::canonicalize(p).ok().map(|c| (c, *p)))
        .collect();
    let input_folders: Vec<(PathBuf, &Path)> = inputs
        .folders
        .iter()
        .filter_map(|p| std::fs::canonicalize(p).ok().map(|c| (c, *p)))
        .collect();
    let mut input_ids: Option<Vec<((u64, u64), PathBuf)>> = None;
    for &out in outputs {
        let r = resolved(out)?;
        if r.is_dir() {
            return Err(OutputError::IsFolder {
                path: out.to_path_buf(),
            });
        }
        for (c, original) in input_files.iter().chain(&input_folders) {
            if &r == c {
                return Err(OutputError::IsInput {
                    path: out.to_path_buf(),
                    input: original.to_path_buf(),
                });
            }
        }
        let exists = r.exists();
        if exists {
            for (c, original) in &input_folders {
                if r.starts_with(c) {
                    return Err(OutputError::InInput {
                        path: out.to_path_buf(),
                        folder: original.to_path_buf(),
                    });
                }
            }
            // A hard link elsewhere to an input is the input all the same.
            let id = identity(&r);
            let ids = input_ids.get_or_insert_with(|| {
                let mut v = Vec::new();
                for (c, _) in &input_files {
                    if let Some(i) = identity(c) {
                        v.push((i, c.clone()));
                    }
                }
                for (c, _) in &input_folders {
                    identities_under(c, 2, &mut v);
                }
                v
            });
            if let Some((_, input)) = ids.iter().find(|(i, _)| Some(*i) == id) {
                return Err(OutputError::IsInput {
                    path: out.to_path_buf(),
                    input: input.clone(),
                });
            }
        }
        for (k, prev) in resolved_outputs.iter().enumerate() {
            let same_id = exists && identity(prev).is_some() && identity(prev) == identity(&r);
            if prev == &r || same_id {
                return Err(OutputError::SameOutput {
                    path: out.to_path_buf(),
                    other: outputs[k].to_path_buf(),
                });
            }
        }
        resolved_outputs.push(r);
    }
    // Last: an output that may not be written at all is refused as such, not as existing.
    if !overwrite {
        if let Some(k) = resolved_outputs.iter().position(|r| r.exists()) {
            return Err(OutputError::Exists {
                path: outputs[k].to_path_buf(),
            });
        }
    }
    Ok(resolved_outputs)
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
    fn commit_all_puts_every_file_in_place_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::write(&a, b"old a").unwrap();
        let mut fa = AtomicFile::create(&a).unwrap();
        let mut fb = AtomicFile::create(&b).unwrap();
        fa.write_all(b"new a").unwrap();
        fb.write_all(b"new b").unwrap();
        commit_all(vec![fa, fb]).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), b"new a");
        assert_eq!(std::fs::read(&b).unwrap(), b"new b");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn pending_temporaries_are_listed_until_committed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        let f = AtomicFile::create(&p).unwrap();
        let tmp = f.tmp.clone();
        assert!(pending().contains(&tmp), "a signal handler would remove it");
        f.commit().unwrap();
        assert!(!pending().contains(&tmp));
    }

    fn check(outputs: &[&Path], inputs: &Inputs<'_>, overwrite: bool) -> Result<(), String> {
        check_distinct_outputs(outputs, inputs, overwrite)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    #[test]
    fn outputs_never_replace_inputs_or_each_other() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let seq = d.join("seq");
        std::fs::create_dir_all(seq.join("frames")).unwrap();
        std::fs::write(seq.join("sequence.toml"), b"x").unwrap();
        std::fs::write(seq.join("frames/000005.pgm"), b"x").unwrap();
        let config = d.join("engine.toml");
        std::fs::write(&config, b"x").unwrap();
        let inputs = Inputs {
            files: vec![&config],
            folders: vec![&seq],
        };
        let out = d.join("out.png");
        let poses = d.join("poses.csv");
        check(&[&poses, &out], &inputs, false).unwrap();
        // The same output twice, spelt two ways.
        let e = check(&[&poses, &d.join("./poses.csv")], &inputs, true).unwrap_err();
        assert!(e.contains("same file"), "{e}");
        // Inputs, even with overwrite: the config, files of the sequence, the folder itself.
        for bad in [
            config.clone(),
            seq.join("sequence.toml"),
            seq.join("frames/000005.pgm"),
            seq.join("frames/../sequence.toml"),
            seq.clone(),
        ] {
            let e = check(&[&bad, &out], &inputs, true).unwrap_err();
            assert!(
                e.contains("input") || e.contains("folder"),
                "{}: {e}",
                bad.display()
            );
        }
        // A new file inside the input folder is no input.
        check(&[&seq.join("mosaic.png"), &out], &inputs, false).unwrap();
        // Links are seen through: a symbolic and a hard link to an input.
        let sym = d.join("sym.csv");
        std::os::unix::fs::symlink(seq.join("sequence.toml"), &sym).unwrap();
        let e = check(&[&sym], &inputs, true).unwrap_err();
        assert!(e.contains("input"), "{e}");
        let hard = d.join("hard.csv");
        std::fs::hard_link(seq.join("frames/000005.pgm"), &hard).unwrap();
        let e = check(&[&hard], &inputs, true).unwrap_err();
        assert!(e.contains("input"), "{e}");
        // Existing outputs need overwrite; a missing folder is named.
        std::fs::write(&out, b"operator's").unwrap();
        let e = check(&[&out], &inputs, false).unwrap_err();
        assert!(e.contains("exists"), "{e}");
        check(&[&out], &inputs, true).unwrap();
        let e = check(&[&d.join("no/such/m.png")], &inputs, false).unwrap_err();
        assert!(e.contains("no/such") && e.contains("does not exist"), "{e}");
        assert_eq!(std::fs::read(&out).unwrap(), b"operator's");
    }

    #[test]
    fn missing_folder_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("no/such/out.txt");
        let e = write_atomic(&p, b"x").unwrap_err();
        assert!(e.to_string().contains("out.txt"), "{e}");
    }
}
