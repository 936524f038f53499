//! The pose journal: one text row per processed frame, `sequence,x,y,theta,status`, appended as the
//! scan runs and fsynced every few rows. Floats are written in Rust's shortest round-trip form so
//! a journal read back gives the poses bit for bit. A crash can tear only the last row; reading
//! drops it (and reopening for append cuts it off) rather than failing the whole recovery.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::geometry::Pose;
use crate::mosaic::TrackStatus;

use super::SessionError;

/// One journalled frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JournalRow {
    /// Camera sequence number of the frame.
    pub sequence: u64,
    pub pose: Pose,
    pub status: TrackStatus,
}

fn status_word(s: TrackStatus) -> &'static str {
    match s {
        TrackStatus::Ok => "ok",
        TrackStatus::Weak => "weak",
        TrackStatus::Lost => "lost",
    }
}

/// Appends rows to a journal file.
pub struct PoseJournal {
    path: PathBuf,
    out: BufWriter<File>,
    fsync_every: u32,
    unsynced: u32,
    line: String,
}

impl PoseJournal {
    /// A new, empty journal (an existing file is refused: it is someone's scan).
    pub fn create(path: &Path, fsync_every: u32) -> Result<Self, SessionError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| SessionError::io(path, e))?;
        Ok(Self::over(path, file, fsync_every))
    }

    /// Reopens a journal for appending after its first `valid_bytes` bytes (a torn last row
    /// beyond them is cut off).
    pub fn append(path: &Path, fsync_every: u32, valid_bytes: u64) -> Result<Self, SessionError> {
        let file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| SessionError::io(path, e))?;
        file.set_len(valid_bytes)
            .map_err(|e| SessionError::io(path, e))?;
        let mut j = Self::over(path, file, fsync_every);
        use std::io::Seek;
        j.out
            .get_mut()
            .seek(std::io::SeekFrom::End(0))
            .map_err(|e| SessionError::io(path, e))?;
        Ok(j)
    }

    fn over(path: &Path, file: File, fsync_every: u32) -> Self {
        PoseJournal {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(16 * 1024, file),
            fsync_every: fsync_every.max(1),
            unsynced: 0,
            line: String::with_capacity(96),
        }
    }

    /// Appends one row; every `fsync_every` rows the journal is flushed and fsynced.
    pub fn append_row(&mut self, row: &JournalRow) -> Result<(), SessionError> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = writeln!(
            self.line,
            "{},{},{},{},{}",
            row.sequence,
            row.pose.x,
            row.pose.y,
            row.pose.theta,
            status_word(row.status)
        );
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|e| SessionError::io(&self.path, e))?;
        self.unsynced += 1;
        if self.unsynced >= self.fsync_every {
            self.sync()?;
        }
        Ok(())
    }

    /// Flushes and fsyncs what was appended.
    pub fn sync(&mut self) -> Result<(), SessionError> {
        self.out
            .flush()
            .map_err(|e| SessionError::io(&self.path, e))?;
        self.out
            .get_ref()
            .sync_data()
            .map_err(|e| SessionError::io(&self.path, e))?;
        self.unsynced = 0;
        Ok(())
    }
}

impl Drop for PoseJournal {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// A journal as read back.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JournalContents {
    pub rows: Vec<JournalRow>,
    /// Bytes up to the end of the last whole row.
    pub valid_bytes: u64,
    /// Whether a torn last row was dropped.
    pub torn_tail: bool,
}

/// Parses journal bytes; `path` names the file in errors. Only the last row may be torn (no
/// newline, or cut inside a field); any other malformed row is an error naming its line.
pub fn parse(bytes: &[u8], path: &Path) -> Result<JournalContents, SessionError> {
    let mut out = JournalContents::default();
    let mut start = 0usize;
    let mut line_no = 0usize;
    while start < bytes.len() {
        line_no += 1;
        let (end, complete) = match bytes[start..].iter().position(|&b| b == b'\n') {
            Some(i) => (start + i, true),
            None => (bytes.len(), false),
        };
        let parsed = std::str::from_utf8(&bytes[start..end])
            .map_err(|_| "not UTF-8".to_string())
            .and_then(parse_row);
        match (parsed, complete) {
            (Ok(row), true) => {
                out.rows.push(row);
                out.valid_bytes = (end + 1) as u64;
            }
            // A row without its newline was being written when the process died.
            (_, false) => {
                out.torn_tail = true;
                break;
            }
            (Err(message), true) => {
                return Err(SessionError::Journal {
                    path: path.to_path_buf(),
                    line: line_no,
                    message,
                })
            }
        }
        start = end + 1;
    }
    Ok(out)
}

/// Reads a journal file (missing: empty).
pub fn read(path: &Path) -> Result<JournalContents, SessionError> {
    match std::fs::read(path) {
        Ok(bytes) => parse(&bytes, path),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(JournalContents::default()),
        Err(e) => Err(SessionError::io(path, e)),
    }
}

fn parse_row(line: &str) -> Result<JournalRow, String> {
    let fields: Vec<&str> = line.split(',').collect();
    if fields.len() != 5 {
        return Err(format!(
            "expected 5 fields (sequence,x,y,theta,status), found {}",
            fields.len()
        ));
    }
    let sequence = fields[0]
        .parse::<u64>()
        .map_err(|_| format!("sequence {:?} is not a whole number", fields[0]))?;
    let num = |i: usize, name: &str| -> Result<f64, String> {
        let v = fields[i]
            .parse::<f64>()
            .map_err(|_| format!("{name} {:?} is not a number", fields[i]))?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("{name} {v} is not finite"))
        }
    };
    let pose = Pose::new(num(1, "x")?, num(2, "y")?, num(3, "theta")?);
    let status = match fields[4] {
        "ok" => TrackStatus::Ok,
        "weak" => TrackStatus::Weak,
        "lost" => TrackStatus::Lost,
        other => return Err(format!("status {other:?} is not ok, weak or lost")),
    };
    Ok(JournalRow {
        sequence,
        pose,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(k: u64) -> JournalRow {
        JournalRow {
            sequence: k * 2,
            pose: Pose::new(k as f64 * 0.1 + 1e-9, -(k as f64) / 3.0, 0.001 * k as f64),
            status: if k.is_multiple_of(3) {
                TrackStatus::Weak
            } else {
                TrackStatus::Ok
            },
        }
    }

    #[test]
    fn rows_round_trip_bit_for_bit_and_a_torn_tail_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("poses.journal");
        let mut j = PoseJournal::create(&path, 4).unwrap();
        for k in 0..10 {
            j.append_row(&row(k)).unwrap();
        }
        drop(j);
        let back = read(&path).unwrap();
        assert_eq!(back.rows, (0..10).map(row).collect::<Vec<_>>());
        assert!(!back.torn_tail);
        // Tear the file inside the last row: only that row goes.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 4]).unwrap();
        let torn = read(&path).unwrap();
        assert_eq!(torn.rows.len(), 9);
        assert!(torn.torn_tail);
        // Appending after the tear continues cleanly.
        let mut j = PoseJournal::append(&path, 1, torn.valid_bytes).unwrap();
        j.append_row(&row(42)).unwrap();
        drop(j);
        let again = read(&path).unwrap();
        assert_eq!(again.rows.len(), 10);
        assert_eq!(again.rows[9], row(42));
        assert!(!again.torn_tail);
    }

    #[test]
    fn a_bad_row_in_the_middle_names_its_line() {
        let text = b"0,1,2,0,ok\n1,1,x,0,ok\n2,1,2,0,ok\n";
        let e = parse(text, Path::new("j")).unwrap_err();
        assert!(e.to_string().starts_with("j, line 2:"), "{e}");
        let e = parse(b"0,1,2,0,fine\n1,1,1,1,ok\n", Path::new("j")).unwrap_err();
        assert!(e.to_string().contains("status"), "{e}");
        let e = parse(b"0,1,2,NaN,ok\n1,1,1,1,ok\n", Path::new("j")).unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
    }
}
