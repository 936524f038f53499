//! The capture side of a camera: stream statistics (delivered, dropped by sequence gaps, corrupt),
//! device events (loss, hangs, reconnects) and the consumer's end of the frame queue.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::imaging::frame::Frame;
use crate::stream::{DropReceiver, RecvError, Recycler};

use super::error::CameraError;

/// Counts of one camera's stream, since it was opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StreamStats {
    /// Frames handed to the queue.
    pub delivered: u64,
    /// Frames the camera or driver lost: gaps in the sequence numbers.
    pub dropped: u64,
    /// Frames with the wrong buffer size or flagged damaged; not delivered.
    pub corrupt: u64,
    /// Frames the consumer did not take in time (evicted from the drop-oldest queue).
    pub queue_dropped: u64,
    /// Frame waits that timed out while streaming.
    pub frame_timeouts: u64,
    /// Successful reconnects.
    pub reconnects: u64,
    /// Sequence number of the last frame taken from the camera (a frame numbered above it was
    /// taken later: what separates the frames before and after a light switch).
    pub last_sequence: Option<u64>,
}

/// Something the caller should know about, outside the frame flow.
#[derive(Debug, Clone)]
pub enum CameraEvent {
    /// The device vanished while streaming; call `reconnect()`.
    Lost(CameraError),
    /// A device call hung past its timeout; the device needs a reconnect.
    Hung(CameraError),
    /// A corrupt frame was discarded.
    Corrupt(CameraError),
    /// The device is back, streaming again if it was.
    Reconnected,
}

#[derive(Default)]
pub(crate) struct StatsShared {
    pub delivered: AtomicU64,
    pub dropped: AtomicU64,
    pub corrupt: AtomicU64,
    pub frame_timeouts: AtomicU64,
    pub reconnects: AtomicU64,
    /// Last sequence number seen; reset on reconnect so a restarted counter is not a gap.
    pub last_sequence: Mutex<Option<u64>>,
}

impl StatsShared {
    /// Records a frame's sequence number and counts the gap before it.
    pub fn record_sequence(&self, seq: u64) {
        let mut last = self.last_sequence.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(prev) = *last {
            if seq > prev + 1 {
                self.dropped.fetch_add(seq - prev - 1, Ordering::Relaxed);
            }
        }
        *last = Some(seq);
    }

    pub fn reset_sequence(&self) {
        *self.last_sequence.lock().unwrap_or_else(|e| e.into_inner()) = None;
    }
}

/// The consumer end of a camera's frames: hand it to the engine thread.
#[derive(Clone)]
pub struct FrameStream {
    pub(crate) rx: Arc<DropReceiver<Frame>>,
    pub(crate) stats: Arc<StatsShared>,
    /// Back to the camera's pool of frame buffers.
    pub(crate) recycler: Recycler,
}

impl FrameStream {
    /// The oldest queued frame, waiting up to `timeout`; `None` on timeout or when the camera
    /// handle is gone.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Frame, RecvError> {
        self.rx.recv_timeout(timeout)
    }

    pub fn try_recv(&self) -> Option<Frame> {
        self.rx.try_recv()
    }

    /// Gives a spent frame's buffer back to the camera, for a frame to come (optional: a frame
    /// dropped instead is just not reused).
    pub fn recycle(&self, frame: Frame) {
        self.recycler.give(frame.data);
    }

    /// The camera's end of [`FrameStream::recycle`], for a consumer further down the line.
    pub fn recycler(&self) -> Recycler {
        self.recycler.clone()
    }

    pub fn stats(&self) -> StreamStats {
        StreamStats {
            delivered: self.stats.delivered.load(Ordering::Relaxed),
            dropped: self.stats.dropped.load(Ordering::Relaxed),
            corrupt: self.stats.corrupt.load(Ordering::Relaxed),
            queue_dropped: self.rx.dropped(),
            frame_timeouts: self.stats.frame_timeouts.load(Ordering::Relaxed),
            reconnects: self.stats.reconnects.load(Ordering::Relaxed),
            last_sequence: *self
                .stats
                .last_sequence
                .lock()
                .unwrap_or_else(|e| e.into_inner()),
        }
    }
}
