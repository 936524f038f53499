//! Pose CSV files, the one writer of them all:
//! - `truth.csv` and the engine's `--poses` output: header `frame,x,y,theta,status`, one row per
//!   frame from 0, status `ok` or `lost`. Values are written in Rust's shortest round-trip form,
//!   so a file read back gives the same poses bit for bit.
//! - the scan log (`poses.csv` of a console or script save): header
//!   `frame,sequence,x,y,theta,status`, one row per processed frame with the camera's sequence
//!   number and the tracker's word (`ok`, `weak`, `lost`), fixed precision for people to read.
//!
//! Every file goes through [`crate::fsio`] (temporary, fsync, rename): a crash never leaves half
//! a pose file.

use std::fmt::Write as _;
use std::path::Path;

use super::SequenceError;
use crate::geometry::Pose;

pub const HEADER: &str = "frame,x,y,theta,status";

/// Whether the engine tracked a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseStatus {
    Ok,
    /// The track was lost: the pose is the last good one, carried over.
    Lost,
}

impl PoseStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            PoseStatus::Ok => "ok",
            PoseStatus::Lost => "lost",
        }
    }
}

/// Renders rows as CSV text.
pub fn format(rows: &[(Pose, PoseStatus)]) -> String {
    let mut out = String::with_capacity(40 * (rows.len() + 1));
    out.push_str(HEADER);
    out.push('\n');
    for (k, (p, s)) in rows.iter().enumerate() {
        let _ = writeln!(out, "{k},{},{},{},{}", p.x, p.y, p.theta, s.as_str());
    }
    out
}

/// Writes a pose CSV file.
pub fn write(path: &Path, rows: &[(Pose, PoseStatus)]) -> Result<(), SequenceError> {
    write_text(path, &format(rows))
}

/// Header of the scan log.
pub const SCAN_HEADER: &str = "frame,sequence,x,y,theta,status";

/// Renders a scan log: rows of (camera sequence number, pose, tracker word), numbered from 0.
pub fn format_scan<'a>(rows: impl IntoIterator<Item = (u64, Pose, &'a str)>) -> String {
    let rows = rows.into_iter();
    let mut out = String::with_capacity(64 * (rows.size_hint().0 + 1));
    out.push_str(SCAN_HEADER);
    out.push('\n');
    for (k, (seq, p, word)) in rows.enumerate() {
        let _ = writeln!(out, "{k},{seq},{:.4},{:.4},{:.6},{word}", p.x, p.y, p.theta);
    }
    out
}

/// Writes a scan log (see [`format_scan`]).
pub fn write_scan<'a>(
    path: &Path,
    rows: impl IntoIterator<Item = (u64, Pose, &'a str)>,
) -> Result<(), SequenceError> {
    write_text(path, &format_scan(rows))
}

fn write_text(path: &Path, text: &str) -> Result<(), SequenceError> {
    crate::fsio::write_atomic(path, text.as_bytes()).map_err(|e| SequenceError::Io {
        path: e.path,
        source: e.source,
    })
}

/// Reads a pose CSV file.
pub fn read(path: &Path) -> Result<Vec<(Pose, PoseStatus)>, SequenceError> {
    let bytes = std::fs::read(path).map_err(|e| SequenceError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    parse(&bytes, path)
}

/// Parses pose CSV bytes; `path` names the file in errors, with the 1-based line number.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Vec<(Pose, PoseStatus)>, SequenceError> {
    let err = |line: usize, message: String| SequenceError::Csv {
        path: path.to_path_buf(),
        line,
        message,
    };
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        err(line, "not UTF-8 text".into())
    })?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim().trim_start_matches('\u{feff}') == HEADER => {}
        Some((_, h)) => return Err(err(1, format!("header {h:?}, expected {HEADER:?}"))),
        None => {
            return Err(err(
                1,
                format!("empty file, expected the header {HEADER:?}"),
            ))
        }
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        if cols.len() != 5 {
            return Err(err(
                n,
                format!("{} columns, expected 5 ({HEADER})", cols.len()),
            ));
        }
        let frame: usize = cols[0]
            .parse()
            .map_err(|_| err(n, format!("frame {:?} is not a frame number", cols[0])))?;
        if frame != rows.len() {
            return Err(err(
                n,
                format!(
                    "frame {frame}, expected frame {} (one row per frame from 0)",
                    rows.len()
                ),
            ));
        }
        let num = |k: usize, name: &str| -> Result<f64, SequenceError> {
            cols[k]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(n, format!("{name} {:?} is not a finite number", cols[k])))
        };
        let pose = Pose::new(num(1, "x")?, num(2, "y")?, num(3, "theta")?);
        let status = match cols[4] {
            "ok" => PoseStatus::Ok,
            "lost" => PoseStatus::Lost,
            other => return Err(err(n, format!("status {other:?}, expected ok or lost"))),
        };
        rows.push((pose, status));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let rows = vec![
            (Pose::ORIGIN, PoseStatus::Ok),
            (
                Pose::new(1.0 / 3.0, -2.5e-7, 0.123456789012345),
                PoseStatus::Lost,
            ),
            (Pose::new(1e6, 7.0, -3.0), PoseStatus::Ok),
        ];
        let text = format(&rows);
        assert!(text.starts_with("frame,x,y,theta,status\n0,0,0,0,ok\n"));
        assert_eq!(parse(text.as_bytes(), Path::new("p.csv")).unwrap(), rows);
        // CRLF line ends and a trailing blank line are fine.
        let crlf = text.replace('\n', "\r\n") + "\r\n";
        assert_eq!(parse(crlf.as_bytes(), Path::new("p.csv")).unwrap(), rows);
    }

    #[test]
    fn scan_log_rows_and_atomic_write() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("poses.csv");
        write_scan(
            &p,
            [
                (0, Pose::ORIGIN, "ok"),
                (2, Pose::new(1.5, -2.25, 0.01), "weak"),
            ],
        )
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                SCAN_HEADER,
                "0,0,0.0000,0.0000,0.000000,ok",
                "1,2,1.5000,-2.2500,0.010000,weak"
            ]
        );
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(left.len(), 1, "no temporary left beside it");
    }

    #[test]
    fn errors_name_file_and_line() {
        let p = Path::new("run/truth.csv");
        let cases: [(&str, &str); 6] = [
            ("", "line 1"),
            ("frame,x,y\n", "header"),
            ("frame,x,y,theta,status\n0,1,2,3,ok\n2,1,2,3,ok\n", "line 3"),
            ("frame,x,y,theta,status\n0,1,2,3\n", "4 columns"),
            ("frame,x,y,theta,status\n0,1,nan,3,ok\n", "y \"nan\""),
            ("frame,x,y,theta,status\n0,1,2,3,fine\n", "status \"fine\""),
        ];
        for (text, want) in cases {
            let e = parse(text.as_bytes(), p).unwrap_err().to_string();
            assert!(
                e.contains("run/truth.csv") && e.contains(want),
                "{text:?}: {e}"
            );
        }
    }
}
