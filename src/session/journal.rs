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
    /// Every intact row, in order.
    pub rows: Vec<JournalRow>,
    /// The frame (0-based row number of the file) of each intact row: a damaged row leaves a
    /// gap rather than shifting the frames after it.
    pub frames: Vec<u64>,
    /// Rows that could not be read: (1-based line, what is wrong). Each is a lost pose.
    pub damaged: Vec<(usize, String)>,
    /// Bytes up to the end of the last whole row.
    pub valid_bytes: u64,
    /// Whether a torn last row was dropped.
    pub torn_tail: bool,
}

impl JournalContents {
    /// Rows in the file, intact or damaged (not the torn tail): the frames journalled.
    pub fn journalled(&self) -> u64 {
        (self.rows.len() + self.damaged.len()) as u64
    }
}

/// Most rows a journal is read for (about 100 bytes each): far beyond any scan, and a bound on
/// what a damaged file can make recovery allocate.
pub const MAX_ROWS: usize = 50_000_000;

/// Parses journal bytes best-effort; `path` names the file in warnings. Only the last row may be
/// torn (no newline): it is dropped. Any other malformed row is skipped and listed in
/// [`JournalContents::damaged`] with its line, and every intact row is kept.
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
        if !complete {
            // A row without its newline was being written when the process died.
            out.torn_tail = true;
            break;
        }
        if line_no > MAX_ROWS {
            out.damaged.push((
                line_no,
                format!("more than {MAX_ROWS} rows: the rest is not read"),
            ));
            break;
        }
        let parsed = std::str::from_utf8(&bytes[start..end])
            .map_err(|_| "not UTF-8".to_string())
            .and_then(parse_row);
        match parsed {
            Ok(row) => {
                out.rows.push(row);
                out.frames.push((line_no - 1) as u64);
            }
            Err(message) => {
                tracing::warn!(file = %path.display(), line = line_no, "damaged journal row: {message}");
                out.damaged.push((line_no, message));
            }
        }
        out.valid_bytes = (end + 1) as u64;
        start = end + 1;
    }
    Ok(out)
}

/// Reads a journal file. A missing journal is an error: a session always has one, so its
/// absence means every pose is lost.
pub fn read(path: &Path) -> Result<JournalContents, SessionError> {
    let bytes = std::fs::read(path).map_err(|e| SessionError::io(path, e))?;
    parse(&bytes, path)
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
    fn a_bad_row_in_the_middle_is_named_and_the_others_kept() {
        let text = b"0,1,2,0,ok\n1,1,x,0,ok\n2,1,2,0,ok\n";
        let c = parse(text, Path::new("j")).unwrap();
        assert_eq!(c.rows.len(), 2);
        assert_eq!(c.frames, vec![0, 2], "frame numbers keep the gap");
        assert_eq!(c.damaged.len(), 1);
        assert_eq!(c.damaged[0].0, 2);
        assert!(c.damaged[0].1.contains("\"x\""), "{:?}", c.damaged);
        assert_eq!(c.journalled(), 3);
        assert_eq!(c.valid_bytes, text.len() as u64);
        let c = parse(b"0,1,2,0,fine\n1,1,1,1,ok\n", Path::new("j")).unwrap();
        assert!(c.damaged[0].1.contains("status"), "{:?}", c.damaged);
        let c = parse(b"0,1,2,NaN,ok\n1,1,1,1,ok\n", Path::new("j")).unwrap();
        assert!(c.damaged[0].1.contains("finite"), "{:?}", c.damaged);
        assert_eq!(c.rows.len(), 1);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 256,
            rng_algorithm: proptest::test_runner::RngAlgorithm::ChaCha,
            ..Default::default()
        })]

        /// Any bytes: no panic, and every row accounted for exactly once (intact, damaged or
        /// the torn tail).
        #[test]
        fn any_bytes_parse_and_every_row_is_accounted(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600)) {
            let c = parse(&bytes, Path::new("j")).unwrap();
            let newlines = bytes.iter().filter(|&&b| b == b'\n').count();
            proptest::prop_assert_eq!(c.rows.len() + c.damaged.len(), newlines);
            proptest::prop_assert_eq!(c.torn_tail, !bytes.is_empty() && bytes.last() != Some(&b'\n'));
            proptest::prop_assert_eq!(c.frames.len(), c.rows.len());
        }

        /// Written rows with one byte flipped: every row but the one hit reads back exactly.
        #[test]
        fn one_flipped_byte_costs_at_most_its_row(n in 1usize..20, at in 0usize..10_000, bit in 0u8..8) {
            let rows: Vec<JournalRow> = (0..n as u64).map(row).collect();
            let mut text = Vec::new();
            for r in &rows {
                text.extend_from_slice(format!("{},{},{},{},{}\n", r.sequence, r.pose.x, r.pose.y, r.pose.theta, status_word(r.status)).as_bytes());
            }
            let at = at % text.len();
            if text[at] == b'\n' || text[at] ^ (1 << bit) == b'\n' {
                return Ok(());
            }
            text[at] ^= 1 << bit;
            let hit = text[..at].iter().filter(|&&b| b == b'\n').count();
            let c = parse(&text, Path::new("j")).unwrap();
            for (r, &f) in c.rows.iter().zip(&c.frames) {
                if f as usize != hit {
                    proptest::prop_assert_eq!(*r, rows[f as usize]);
                }
            }
            proptest::prop_assert!(c.rows.len() + 1 >= n);
            proptest::prop_assert_eq!(c.journalled(), n as u64);
        }
    }
}
