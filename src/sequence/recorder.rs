//! Stream recording: raw frames into a sequence folder (the format `brushcam mosaic` replays),
//! written by a thread of its own behind a bounded queue, so that a slow disk never holds up
//! capture. Memory is bounded by the queue (`capacity` frames); a frame offered to a full queue
//! is not recorded and counted as dropped, for the operator to see.
//!
//! [`Recorder::offer`] never blocks (the console's capture thread, `camera grab`);
//! [`Recorder::push`] waits for room, for callers that own the camera's pace (a script run on the
//! simulated scanner, which must record every frame to be reproducible).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{Sender, TrySendError};

use super::{SequenceError, SequenceInfo, SequenceWriter};
use crate::geometry::Pose;
use crate::imaging::Frame;

/// Frames queued for the writer by default: about a second of the FO323C (0.8 MB a frame).
pub const DEFAULT_CAPACITY: usize = 32;

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    pub dir: PathBuf,
    /// Frames written, in order.
    pub written: u64,
    /// Frames offered while the queue was full (or after a write error), not recorded.
    pub dropped: u64,
    /// Camera sequence numbers of the written frames (gaps: frames the camera or the queue lost).
    pub sequences: Vec<u64>,
}

/// Counters shared with the writer thread, readable while recording.
#[derive(Debug, Default)]
struct Counters {
    written: AtomicU64,
    dropped: AtomicU64,
}

/// A recording in progress.
pub struct Recorder {
    tx: Option<Sender<Frame>>,
    thread: Option<JoinHandle<Result<Vec<u64>, SequenceError>>>,
    counters: Arc<Counters>,
    dir: PathBuf,
}

impl Recorder {
    /// Creates the sequence folder (refusing one that holds frames) and starts the writer.
    pub fn start(
        dir: &Path,
        info: &SequenceInfo,
        capacity: usize,
    ) -> Result<Recorder, SequenceError> {
        let mut writer = SequenceWriter::create(dir, info)?;
        Self::spawn(dir, capacity, move |f| writer.write_frame(f).map(|_| ()))
    }

    /// The writer thread around any frame sink (the tests hold it up to fill the queue).
    fn spawn(
        dir: &Path,
        capacity: usize,
        mut write: impl FnMut(&Frame) -> Result<(), SequenceError> + Send + 'static,
    ) -> Result<Recorder, SequenceError> {
        let (tx, rx) = crossbeam_channel::bounded::<Frame>(capacity.max(1));
        let counters = Arc::new(Counters::default());
        let c = counters.clone();
        let thread = std::thread::Builder::new()
            .name("brushcam-recorder".into())
            .spawn(move || {
                let mut sequences = Vec::new();
                for frame in rx {
                    write(&frame)?;
                    sequences.push(frame.sequence);
                    c.written.fetch_add(1, Ordering::Relaxed);
                }
                Ok(sequences)
            })
            .map_err(|e| SequenceError::Io {
                path: dir.to_path_buf(),
                source: e,
            })?;
        tracing::info!(dir = %dir.display(), capacity, "recording started");
        Ok(Recorder {
            tx: Some(tx),
            thread: Some(thread),
            counters,
            dir: dir.to_path_buf(),
        })
    }

    /// Queues a frame without waiting: `false` (and counted as dropped) when the queue is full
    /// or the writer has stopped on an error.
    pub fn offer(&self, frame: Frame) -> bool {
        let Some(tx) = &self.tx else {
            return false;
        };
        match tx.try_send(frame) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues a frame, waiting for room: `false` (counted as dropped) once the writer stopped.
    pub fn push(&self, frame: Frame) -> bool {
        let ok = self.tx.as_ref().is_some_and(|tx| tx.send(frame).is_ok());
        if !ok {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }

    /// Frames written so far.
    pub fn written(&self) -> u64 {
        self.counters.written.load(Ordering::Relaxed)
    }

    /// Frames not recorded so far.
    pub fn dropped(&self) -> u64 {
        self.counters.dropped.load(Ordering::Relaxed)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes what is queued and stops; the first write error, if any.
    pub fn finish(mut self) -> Result<RecordSummary, SequenceError> {
        self.tx.take();
        let sequences = match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r?,
            Some(Err(_)) | None => {
                return Err(SequenceError::Io {
                    path: self.dir.clone(),
                    source: std::io::Error::other("the recording thread panicked"),
                })
            }
        };
        let summary = RecordSummary {
            dir: self.dir.clone(),
            written: sequences.len() as u64,
            dropped: self.dropped(),
            sequences,
        };
        tracing::info!(
            dir = %summary.dir.display(),
            written = summary.written,
            dropped = summary.dropped,
            "recording finished"
        );
        Ok(summary)
    }

    /// As [`Recorder::finish`], then `truth.csv` from the true pose of every written frame
    /// (relative to the first, as `brushcam simulate` writes it) when `truth` knows them all.
    pub fn finish_with_truth(
        self,
        truth: impl Fn(u64) -> Option<Pose>,
    ) -> Result<RecordSummary, SequenceError> {
        let summary = self.finish()?;
        let poses: Option<Vec<Pose>> = summary.sequences.iter().map(|&s| truth(s)).collect();
        if let Some(poses) = poses.filter(|p| !p.is_empty()) {
            let origin = poses[0];
            let rel: Vec<Pose> = poses.iter().map(|p| p.relative_to(origin)).collect();
            let truth_path = summary.dir.join(super::TRUTH_FILE);
            super::pose_csv::write(
                &truth_path,
                &rel.iter()
                    .map(|&p| (p, super::PoseStatus::Ok))
                    .collect::<Vec<_>>(),
            )?;
        }
        Ok(summary)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // An unfinished recording still writes what was queued.
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::PixelFormat;
    use std::time::Duration;

    fn frame(seq: u64) -> Frame {
        Frame {
            format: PixelFormat::Gray8,
            width: 8,
            height: 4,
            sequence: seq,
            timestamp: Duration::from_millis(33 * seq),
            data: vec![seq as u8; 32],
        }
    }

    fn info() -> SequenceInfo {
        SequenceInfo {
            width: 8,
            height: 4,
            pixel_format: PixelFormat::Gray8,
            fps: 30.0,
            px_per_mm: None,
            lens: None,
        }
    }

    #[test]
    fn pushed_frames_are_all_written_in_order_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let rec = Recorder::start(dir.path(), &info(), 2).unwrap();
        for s in 0..20 {
            assert!(rec.push(frame(s)));
        }
        let sum = rec
            .finish_with_truth(|s| Some(Pose::new(s as f64, 0.0, 0.0)))
            .unwrap();
        assert_eq!((sum.written, sum.dropped), (20, 0));
        assert_eq!(sum.sequences, (0..20).collect::<Vec<_>>());
        let seq = super::super::Sequence::open(dir.path()).unwrap();
        assert_eq!(seq.len(), 20);
        assert_eq!(seq.frame(7).unwrap().data, vec![7u8; 32]);
        let truth = seq.truth().unwrap().unwrap();
        assert_eq!(truth[5], Pose::new(5.0, 0.0, 0.0));
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        // A disk that does not answer until released: the writer holds the first frame.
        let (release, held) = crossbeam_channel::bounded::<()>(0);
        let rec = Recorder::spawn(dir.path(), 2, move |_| {
            let _ = held.recv();
            Ok(())
        })
        .unwrap();
        // Ten offers return while the writer is stuck (this loop would hang if they waited):
        // at most the held frame and two queued ones are taken.
        let accepted = (0..10).filter(|&s| rec.offer(frame(s))).count() as u64;
        assert!((2..=3).contains(&accepted), "{accepted}");
        assert_eq!(rec.dropped(), 10 - accepted);
        drop(release);
        let sum = rec.finish().unwrap();
        assert_eq!((sum.written, sum.dropped), (accepted, 10 - accepted));
        assert!(sum.sequences.windows(2).all(|w| w[0] < w[1]));
        // A folder with frames is never recorded over.
        let real = Recorder::start(dir.path(), &info(), 1).unwrap();
        assert!(real.push(frame(0)));
        real.finish().unwrap();
        assert!(Recorder::start(dir.path(), &info(), 1).is_err());
    }
}
