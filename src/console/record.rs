//! Stream recording from the console (key `r`): the capture thread offers every raw frame to a
//! [`Recorder`] (bounded queue, own writer thread, drops counted), so recording never slows
//! capture or the engine. Recordings go into the sessions folder as `recording-N/`, a sequence
//! folder `brushcam mosaic` replays; the status bar shows frames written and dropped.

use std::path::{Path, PathBuf};

use crate::sequence::recorder::{Recorder, DEFAULT_CAPACITY};
use crate::sequence::SequenceInfo;

use super::devices::Rig;
use super::engine_link::EngineLink;
use super::state::ConsoleState;

/// What the status bar shows while recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingStatus {
    pub dir: PathBuf,
    pub written: u64,
    pub dropped: u64,
}

/// The first `recording-N` not yet in `root`.
pub fn next_recording_dir(root: &Path) -> PathBuf {
    (1u32..)
        .map(|n| root.join(format!("recording-{n}")))
        .find(|d| !d.exists())
        .unwrap_or_else(|| root.join("recording"))
}

/// Starts or stops recording.
pub fn toggle(
    engine: Option<&EngineLink>,
    state: &mut ConsoleState,
    sessions: &Path,
    rig: &mut Rig,
) {
    let Some(engine) = engine else {
        state.error("recording needs the camera streaming");
        return;
    };
    if engine.is_recording() {
        stop(engine, state, rig);
        return;
    }
    let mode = match rig.camera.current_mode() {
        Ok(m) => m,
        Err(e) => {
            state.error(format!("cannot record: {e}"));
            return;
        }
    };
    let info = SequenceInfo {
        width: mode.width,
        height: mode.height,
        pixel_format: mode.format,
        fps: mode.frame_rates.first().copied().unwrap_or(30.0),
        px_per_mm: Some(rig.px_per_mm),
        lens: None,
    };
    let dir = next_recording_dir(sessions);
    let started = std::fs::create_dir_all(sessions)
        .map_err(|e| e.to_string())
        .and_then(|_| Recorder::start(&dir, &info, DEFAULT_CAPACITY).map_err(|e| e.to_string()));
    match started {
        Ok(rec) => {
            engine.set_recorder(Some(rec));
            state.info(format!("recording the raw stream to {}", dir.display()));
            state.recording = Some(RecordingStatus {
                dir,
                written: 0,
                dropped: 0,
            });
        }
        Err(e) => state.error(format!("cannot record: {e}")),
    }
}

/// Stops recording and says what was written (with the true poses for the simulated camera).
pub fn stop(engine: &EngineLink, state: &mut ConsoleState, rig: &Rig) {
    state.recording = None;
    let Some(rec) = engine.set_recorder(None) else {
        return;
    };
    let result = match &rig.mock {
        Some(m) => rec.finish_with_truth(|s| m.true_pose(s)),
        None => rec.finish(),
    };
    match result {
        Ok(s) => state.info(format!(
            "recorded {} frames to {} ({} dropped)",
            s.written,
            s.dir.display(),
            s.dropped
        )),
        Err(e) => state.error(format!("recording failed: {e}")),
    }
}

/// Folds the recorder's counters into the state (every tick).
pub fn refresh(engine: Option<&EngineLink>, state: &mut ConsoleState) {
    if let (Some(engine), Some(status)) = (engine, state.recording.as_mut()) {
        if let Some((written, dropped)) = engine.recording_counts() {
            status.written = written;
            status.dropped = dropped;
        }
    }
}
