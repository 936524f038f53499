//! `CameraHandle`: drives one camera on a device thread of its own, so that a hanging device
//! call never freezes the caller (it times out with an error naming the feature), applies the
//! camera's quirk profile to every feature call, and runs the capture loop that feeds frames into a
//! drop-oldest queue.
//!
//! Every change made through the handle (a set, a mode switch, a video-mode change, a
//! reconnect) is read back from the camera in one device-thread round trip and published to the
//! handle's [`DeviceStore`], the one place views read the camera's settings from.
//!
//! A call that times out leaves the device thread stuck inside the driver. The handle then
//! refuses further calls until `reconnect()`, which abandons the stuck thread (it ends on its own
//! once the driver returns) and reopens the camera on a fresh one.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TryRecvError};

use crate::imaging::frame::Frame;
use crate::stream::{drop_oldest, BufferPool, DropSender};

use super::error::{CameraError, ErrorKind, Operation};
use super::feature::{Feature, FeatureInfo, FeatureMode};
use super::modes::{ModeState, Roi, RoiLimits, TriggerCaps, TriggerSetting};
use super::profile::{CameraProfile, ProfileLibrary};
use super::stream::{CameraEvent, FrameStream, StatsShared, StreamStats};
use super::traits::{Camera, CameraIdentity, VideoMode};
use crate::device::state::{DeviceStore, FeatureState};

/// Spent frame buffers a handle keeps for its camera: a consumer at the frame rate gives one back
/// before the next frame is due, and the frames in flight (queues of 4) are not the pool's.
const FRAME_POOL: usize = 4;

/// Opens a camera. Called on the device thread (so backends bound to one thread work), again on
/// every reopen.
pub type Opener = Arc<dyn Fn() -> Result<Box<dyn Camera>, CameraError> + Send + Sync>;

type Job = Box<dyn FnOnce(&mut Box<dyn Camera>) + Send>;

enum Command {
    Call(Job),
    Stream(bool, Sender<Result<(), CameraError>>),
    Reconnect(Sender<Result<CameraIdentity, CameraError>>),
}

#[derive(Default)]
struct WorkerState {
    /// A call is running on the device thread.
    busy: AtomicBool,
    /// The handle gave up on this thread; it exits when its current call returns.
    abandoned: AtomicBool,
}

struct Worker {
    cmd: Sender<Command>,
    state: Arc<WorkerState>,
}

/// How to choose the quirk profile.
#[derive(Debug, Clone)]
pub enum ProfileChoice {
    /// This profile, whatever the camera says it is.
    Fixed(CameraProfile),
    /// The most specific match by vendor and model, else neutral.
    Library(ProfileLibrary),
}

/// Options for [`CameraHandle::open`].
#[derive(Debug, Clone)]
pub struct HandleOptions {
    /// Name for errors before the camera has identified itself.
    pub label: String,
    pub profile: ProfileChoice,
    /// Frames buffered for a slow consumer before the oldest is dropped.
    pub queue_capacity: usize,
}

impl Default for HandleOptions {
    fn default() -> Self {
        HandleOptions {
            label: "camera".to_string(),
            profile: ProfileChoice::Fixed(CameraProfile::neutral()),
            queue_capacity: 4,
        }
    }
}

/// One feature as the console and `camera features` show it.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureReport {
    pub feature: Feature,
    /// What the camera says.
    pub claimed: FeatureInfo,
    /// After the quirk profile.
    pub effective: FeatureInfo,
    pub raw: Option<u32>,
    pub absolute: Option<f64>,
    /// The quirk applied, if any (`summary: note`).
    pub quirk: Option<String>,
}

/// A camera on its own device thread, with quirks, timeouts, streaming and reconnect.
pub struct CameraHandle {
    opener: Opener,
    options: HandleOptions,
    profile: CameraProfile,
    identity: CameraIdentity,
    worker: Worker,
    frames_tx: Arc<DropSender<Frame>>,
    /// Spent frames' buffers, back from the consumers ([`FrameStream::recycle`]) for the camera.
    pool: BufferPool,
    stream: FrameStream,
    events_tx: Sender<CameraEvent>,
    events_rx: Receiver<CameraEvent>,
    streaming: bool,
    needs_reconnect: Option<String>,
    /// Where every read-back is published.
    store: DeviceStore,
}

/// Reads one feature back on the device thread: claimed and corrected info, values, mode.
fn read_feature(
    cam: &mut Box<dyn Camera>,
    profile: &CameraProfile,
    feature: Feature,
) -> Result<FeatureState, CameraError> {
    let claimed = cam.feature_info(feature)?;
    let info = profile.apply(feature, claimed);
    let readable = info.present && info.readable;
    let raw = if readable {
        cam.get_raw(feature).ok()
    } else {
        None
    };
    let absolute = if readable && info.absolute.is_some() {
        cam.get_absolute(feature).ok()
    } else {
        None
    };
    let mode = if info.present {
        cam.get_mode(feature).ok()
    } else {
        None
    };
    let quirk = profile.quirk(feature).map(|q| {
        if q.note.is_empty() {
            q.summary()
        } else {
            format!("{}: {}", q.summary(), q.note)
        }
    });
    Ok(FeatureState {
        feature,
        info,
        claimed,
        raw,
        absolute,
        mode,
        quirk,
    })
}

#[allow(clippy::too_many_arguments)]
fn spawn_worker(
    opener: Opener,
    pool: BufferPool,
    frames: Arc<DropSender<Frame>>,
    stats: Arc<StatsShared>,
    events: Sender<CameraEvent>,
    frame_timeout: Duration,
    open_timeout: Duration,
    label: &str,
) -> Result<(Worker, CameraIdentity), CameraError> {
    let (cmd_tx, cmd_rx) = crossbeam_channel::unbounded::<Command>();
    let (open_tx, open_rx) = crossbeam_channel::bounded(1);
    let state = Arc::new(WorkerState::default());
    let st = state.clone();
    let spawned = std::thread::Builder::new()
        .name(format!("camera {label}"))
        .spawn(move || {
            let opened = opener().and_then(|mut cam| cam.identify().map(|id| (cam, id)));
            let cam = match opened {
                Ok((mut cam, id)) => {
                    cam.use_buffer_pool(pool.clone());
                    let _ = open_tx.send(Ok(id));
                    cam
                }
                Err(e) => {
                    let _ = open_tx.send(Err(e));
                    return;
                }
            };
            device_loop(
                cam,
                opener,
                pool,
                cmd_rx,
                frames,
                stats,
                events,
                st,
                frame_timeout,
            );
        });
    if let Err(e) = spawned {
        return Err(CameraError::NotConnected {
            device: label.to_string(),
            reason: format!("cannot start device thread: {e}"),
        });
    }
    let identity = match open_rx.recv_timeout(open_timeout) {
        Ok(r) => r?,
        Err(RecvTimeoutError::Timeout) => {
            state.abandoned.store(true, Ordering::Release);
            return Err(CameraError::Timeout {
                device: label.to_string(),
                operation: Operation::Open,
                timeout: open_timeout,
            });
        }
        Err(RecvTimeoutError::Disconnected) => {
            return Err(CameraError::lost(
                label,
                "device thread ended while opening",
            ))
        }
    };
    Ok((Worker { cmd: cmd_tx, state }, identity))
}

#[allow(clippy::too_many_arguments)]
fn device_loop(
    mut cam: Box<dyn Camera>,
    opener: Opener,
    pool: BufferPool,
    cmd_rx: Receiver<Command>,
    frames: Arc<DropSender<Frame>>,
    stats: Arc<StatsShared>,
    events: Sender<CameraEvent>,
    state: Arc<WorkerState>,
    frame_timeout: Duration,
) {
    let mut streaming = false;
    let mut device = cam.identify().map(|i| i.id).unwrap_or_default();
    loop {
        if state.abandoned.load(Ordering::Acquire) {
            break;
        }
        let cmd = if streaming {
            // Wait for commands until the next frame is due where the camera says when, so a
            // call is answered at once instead of after the frame (50 calls a frame period
            // each froze the console's wizard for seconds).
            match cam.frame_wait().filter(|w| !w.is_zero()) {
                Some(wait) => match cmd_rx.recv_timeout(wait) {
                    Ok(c) => Some(c),
                    // Ask again rather than pull a frame: a camera waiting for a trigger has
                    // none due yet; a paced one answers zero now and the frame is taken.
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => break,
                },
                None => match cmd_rx.try_recv() {
                    Ok(c) => Some(c),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => break,
                },
            }
        } else {
            match cmd_rx.recv() {
                Ok(c) => Some(c),
                Err(_) => break,
            }
        };
        if let Some(cmd) = cmd {
            state.busy.store(true, Ordering::Release);
            match cmd {
                Command::Call(job) => job(&mut cam),
                Command::Stream(on, reply) => {
                    let r = if on { cam.start() } else { cam.stop() };
                    if r.is_ok() {
                        streaming = on;
                    }
                    let _ = reply.send(r);
                }
                Command::Reconnect(reply) => {
                    if streaming {
                        let _ = cam.stop();
                        streaming = false;
                    }
                    let r = match cam.reconnect() {
                        Err(e) if e.kind() == ErrorKind::NotSupported => {
                            tracing::info!(device, "no reconnect in place; reopening");
                            opener().map(|mut c| {
                                c.use_buffer_pool(pool.clone());
                                cam = c
                            })
                        }
                        other => other,
                    };
                    let r = r.and_then(|()| cam.identify());
                    if let Ok(id) = &r {
                        device = id.id.clone();
                    }
                    let _ = reply.send(r);
                }
            }
            state.busy.store(false, Ordering::Release);
            continue;
        }
        match cam.next_frame(frame_timeout) {
            Ok(frame) => {
                let expected = frame.format.buffer_len(frame.width, frame.height);
                stats.record_sequence(frame.sequence);
                if frame.data.len() != expected {
                    stats.corrupt.fetch_add(1, Ordering::Relaxed);
                    let e = CameraError::Corrupt {
                        device: device.clone(),
                        sequence: frame.sequence,
                        reason: format!(
                            "{} bytes for {}x{} {}, expected {expected}",
                            frame.data.len(),
                            frame.width,
                            frame.height,
                            frame.format
                        ),
                    };
                    tracing::warn!("{e}");
                    let _ = events.send(CameraEvent::Corrupt(e));
                    pool.recycler().give(frame.data);
                    continue;
                }
                stats
                    .delivered
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                // A frame the consumer did not take in time is spent.
                if let Some(old) = frames.send(frame) {
                    pool.recycler().give(old.data);
                }
            }
            Err(e) => match e.kind() {
                ErrorKind::Timeout => {
                    stats.frame_timeouts.fetch_add(1, Ordering::Relaxed);
                    tracing::debug!("{e}");
                }
                ErrorKind::Corrupt => {
                    stats.corrupt.fetch_add(1, Ordering::Relaxed);
                    if let CameraError::Corrupt { sequence, .. } = &e {
                        stats.record_sequence(*sequence);
                    }
                    tracing::warn!("{e}");
                    let _ = events.send(CameraEvent::Corrupt(e));
                }
                _ => {
                    // Loss or a failed capture: stop pulling frames until the caller reconnects.
                    tracing::error!("{e}");
                    streaming = false;
                    let _ = events.send(CameraEvent::Lost(e));
                }
            },
        }
    }
    if streaming {
        let _ = cam.stop();
    }
}

impl CameraHandle {
    /// Opens a camera on a new device thread and picks its quirk profile.
    pub fn open(opener: Opener, options: HandleOptions) -> Result<Self, CameraError> {
        let (tx, rx) = drop_oldest(options.queue_capacity);
        let frames_tx = Arc::new(tx);
        let stats = Arc::new(StatsShared::default());
        let (events_tx, events_rx) = crossbeam_channel::unbounded();
        // The profile (and so its timeouts) is known only once the camera has said who it is.
        let open_profile = match &options.profile {
            ProfileChoice::Fixed(p) => p.clone(),
            ProfileChoice::Library(_) => CameraProfile::neutral(),
        };
        let pool = BufferPool::new(FRAME_POOL);
        let (worker, identity) = spawn_worker(
            opener.clone(),
            pool.clone(),
            frames_tx.clone(),
            stats.clone(),
            events_tx.clone(),
            open_profile.timeouts.frame,
            open_profile.timeouts.open,
            &options.label,
        )?;
        let profile = match &options.profile {
            ProfileChoice::Fixed(p) => p.clone(),
            ProfileChoice::Library(lib) => lib.find(&identity),
        };
        tracing::info!(camera = %identity, profile = %profile.name(), "camera open");
        let mut handle = CameraHandle {
            opener,
            options,
            profile,
            identity,
            worker,
            frames_tx,
            stream: FrameStream {
                rx: Arc::new(rx),
                stats,
                recycler: pool.recycler(),
            },
            pool,
            events_tx,
            events_rx,
            streaming: false,
            needs_reconnect: None,
            store: DeviceStore::new(),
        };
        if handle.profile.timeouts.frame != open_profile.timeouts.frame {
            // Restart the device thread with the profile's frame timeout.
            handle.respawn()?;
        }
        Ok(handle)
    }

    pub fn identity(&self) -> &CameraIdentity {
        &self.identity
    }

    pub fn profile(&self) -> &CameraProfile {
        &self.profile
    }

    /// The consumer end of the frames (clone it for the engine thread).
    pub fn stream(&self) -> FrameStream {
        self.stream.clone()
    }

    pub fn stats(&self) -> StreamStats {
        self.stream.stats()
    }

    /// Device events (loss, hangs, corrupt frames, reconnects).
    pub fn events(&self) -> &Receiver<CameraEvent> {
        &self.events_rx
    }

    /// Why the handle refuses calls until `reconnect()`, if it does.
    pub fn needs_reconnect(&self) -> Option<&str> {
        self.needs_reconnect.as_deref()
    }

    fn device(&self) -> &str {
        &self.identity.id
    }

    /// Runs `f` on the device thread, waiting at most `timeout`.
    fn call<R: Send + 'static>(
        &mut self,
        operation: Operation,
        timeout: Duration,
        f: impl FnOnce(&mut Box<dyn Camera>) -> Result<R, CameraError> + Send + 'static,
    ) -> Result<R, CameraError> {
        if let Some(reason) = &self.needs_reconnect {
            return Err(CameraError::NotConnected {
                device: self.identity.id.clone(),
                reason: reason.clone(),
            });
        }
        let (tx, rx) = crossbeam_channel::bounded(1);
        let job: Job = Box::new(move |cam| {
            let _ = tx.send(f(cam));
        });
        if self.worker.cmd.send(Command::Call(job)).is_err() {
            return Err(self.thread_gone());
        }
        match rx.recv_timeout(timeout) {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => Err(self.hung(operation, timeout)),
            Err(RecvTimeoutError::Disconnected) => Err(self.thread_gone()),
        }
    }

    fn hung(&mut self, operation: Operation, timeout: Duration) -> CameraError {
        let e = CameraError::Timeout {
            device: self.identity.id.clone(),
            operation: operation.clone(),
            timeout,
        };
        self.needs_reconnect = Some(format!(
            "{operation} hung past {timeout:?}; reconnect the camera"
        ));
        tracing::error!("{e}");
        let _ = self.events_tx.send(CameraEvent::Hung(e.clone()));
        e
    }

    fn thread_gone(&mut self) -> CameraError {
        self.needs_reconnect = Some("device thread ended".to_string());
        CameraError::lost(&self.identity.id, "device thread ended")
    }

    /// What the camera claims, uncorrected.
    pub fn claimed_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let t = self.profile.feature_timeout(feature);
        self.call(Operation::Feature(feature), t, move |c| {
            c.feature_info(feature)
        })
    }

    /// What the camera claims, corrected by the quirk profile.
    pub fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let claimed = self.claimed_info(feature)?;
        Ok(self.profile.apply(feature, claimed))
    }

    pub fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        let info = self.feature_info(feature)?;
        if !info.present || !info.readable {
            return Err(CameraError::not_supported(
                self.device(),
                format!("reading {feature}"),
            ));
        }
        let t = self.profile.feature_timeout(feature);
        self.call(Operation::Feature(feature), t, move |c| c.get_raw(feature))
    }

    pub fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let info = self.feature_info(feature)?;
        if !info.present || !info.readable || info.absolute.is_none() {
            return Err(CameraError::not_supported(
                self.device(),
                format!("reading absolute {feature}"),
            ));
        }
        let t = self.profile.feature_timeout(feature);
        self.call(Operation::Feature(feature), t, move |c| {
            c.get_absolute(feature)
        })
    }

    /// Sets a raw value: range-checked against the corrected info, and verified by read-back for
    /// features the profile marks (the FO323C reports failure for a gamma set that took effect).
    pub fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let result = self.set_raw_unpublished(feature, raw);
        self.publish_after(feature, &result);
        result
    }

    /// Reads `feature` back after a change (whether or not the call said it worked: a refused
    /// or timed-out set may still have changed something) and publishes it.
    fn publish_after(&mut self, feature: Feature, result: &Result<(), CameraError>) {
        if self.needs_reconnect.is_some() {
            return;
        }
        if let Err(e) = self.read_back(feature) {
            tracing::debug!(?result, "read-back of {feature} after a set failed: {e}");
        }
    }

    /// Reads one feature back from the camera (one device-thread round trip) and publishes it.
    pub fn read_back(&mut self, feature: Feature) -> Result<FeatureState, CameraError> {
        let profile = self.profile.clone();
        let t = self.profile.feature_timeout(feature) * 4;
        let state = self.call(Operation::Feature(feature), t, move |c| {
            read_feature(c, &profile, feature)
        })?;
        self.store.publish_feature(state.clone());
        Ok(state)
    }

    /// Reads every feature back from the camera (one device-thread round trip) and publishes
    /// the present ones.
    pub fn read_back_all(&mut self) -> Result<Vec<FeatureState>, CameraError> {
        let profile = self.profile.clone();
        let t = Feature::ALL
            .iter()
            .map(|&f| self.profile.feature_timeout(f) * 4)
            .sum();
        let all = self.call(Operation::Modes, t, move |c| {
            Feature::ALL
                .iter()
                .map(|&f| read_feature(c, &profile, f))
                .collect::<Result<Vec<_>, _>>()
        })?;
        self.store.publish_features(all.clone());
        Ok(all)
    }

    /// The device-state store this handle publishes to (share it with the light controller and
    /// every view).
    pub fn store(&self) -> &DeviceStore {
        &self.store
    }

    /// Publishes to `store` from now on (a rig shares one store between its devices).
    pub fn set_store(&mut self, store: DeviceStore) {
        self.store = store;
    }

    fn set_raw_unpublished(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        info.check_raw(self.device(), feature, raw)?;
        let t = self.profile.feature_timeout(feature);
        let result = self.call(Operation::Feature(feature), t, move |c| {
            c.set_raw(feature, raw)
        });
        if !self.profile.verify_readback(feature) {
            return result;
        }
        match result {
            Ok(()) | Err(CameraError::Device { .. }) => {
                let back =
                    self.call(Operation::Feature(feature), t, move |c| c.get_raw(feature))?;
                if back == raw {
                    if let Err(e) = result {
                        tracing::warn!("{e}; read-back shows {back}, accepted by the profile");
                    }
                    Ok(())
                } else {
                    Err(CameraError::device(
                        self.device(),
                        Operation::Feature(feature),
                        format!(
                            "read back {back} after setting {raw}{}",
                            result.err().map(|e| format!(" ({e})")).unwrap_or_default()
                        ),
                    ))
                }
            }
            Err(e) => Err(e),
        }
    }

    /// Sets an absolute value, range-checked, verified by read-back where the profile says so.
    pub fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let result = self.set_absolute_unpublished(feature, value);
        self.publish_after(feature, &result);
        result
    }

    fn set_absolute_unpublished(
        &mut self,
        feature: Feature,
        value: f64,
    ) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        info.check_absolute(self.device(), feature, value)?;
        let t = self.profile.feature_timeout(feature);
        let result = self.call(Operation::Feature(feature), t, move |c| {
            c.set_absolute(feature, value)
        });
        if !self.profile.verify_readback(feature) {
            return result;
        }
        match result {
            Ok(()) | Err(CameraError::Device { .. }) => {
                let back = self.call(Operation::Feature(feature), t, move |c| {
                    c.get_absolute(feature)
                })?;
                // One raw step is the finest the camera can hit; accept anything closer than that.
                let step = info
                    .absolute
                    .map(|a| {
                        (a.max - a.min) / (info.raw_max.saturating_sub(info.raw_min).max(1)) as f64
                    })
                    .unwrap_or(0.0);
                if (back - value).abs() <= step.abs() * 0.5 + 1e-9 * value.abs().max(1.0) {
                    Ok(())
                } else {
                    Err(CameraError::device(
                        self.device(),
                        Operation::Feature(feature),
                        format!("read back {back} after setting {value}"),
                    ))
                }
            }
            Err(e) => Err(e),
        }
    }

    pub fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        let t = self.profile.feature_timeout(feature);
        self.call(Operation::Feature(feature), t, move |c| c.get_mode(feature))
    }

    /// Switches a feature's control mode, if the corrected info offers it.
    pub fn set_feature_mode(
        &mut self,
        feature: Feature,
        mode: FeatureMode,
    ) -> Result<(), CameraError> {
        let result = self.set_feature_mode_unpublished(feature, mode);
        self.publish_after(feature, &result);
        result
    }

    fn set_feature_mode_unpublished(
        &mut self,
        feature: Feature,
        mode: FeatureMode,
    ) -> Result<(), CameraError> {
        let info = self.feature_info(feature)?;
        let offered = match mode {
            FeatureMode::Manual => info.modes.manual,
            FeatureMode::Auto => info.modes.auto,
            FeatureMode::OnePush => info.modes.one_push,
        };
        if !info.present || !offered {
            return Err(CameraError::not_supported(
                self.device(),
                format!("{} mode of {feature}", mode.name()),
            ));
        }
        let t = self.profile.feature_timeout(feature);
        self.call(Operation::Feature(feature), t, move |c| {
            c.set_feature_mode(feature, mode)
        })
    }

    /// Every feature with claimed and corrected info, its values where readable, and the quirk.
    pub fn features(&mut self) -> Result<Vec<FeatureReport>, CameraError> {
        let mut out = Vec::with_capacity(Feature::ALL.len());
        for feature in Feature::ALL {
            let claimed = self.claimed_info(feature)?;
            let effective = self.profile.apply(feature, claimed);
            let readable = effective.present && effective.readable;
            let raw = if readable {
                self.get_raw(feature).ok()
            } else {
                None
            };
            let absolute = if readable && effective.absolute.is_some() {
                self.get_absolute(feature).ok()
            } else {
                None
            };
            if self.needs_reconnect.is_some() {
                // A read hung: report what we have rather than nothing.
                break;
            }
            let quirk = self.profile.quirk(feature).map(|q| {
                if q.note.is_empty() {
                    q.summary()
                } else {
                    format!("{}: {}", q.summary(), q.note)
                }
            });
            out.push(FeatureReport {
                feature,
                claimed,
                effective,
                raw,
                absolute,
                quirk,
            });
        }
        Ok(out)
    }

    pub fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        let t = self.profile.timeouts.call;
        self.call(Operation::Modes, t, |c| c.modes())
    }

    pub fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        let t = self.profile.timeouts.call;
        self.call(Operation::Modes, t, |c| c.current_mode())
    }

    pub fn set_mode(
        &mut self,
        mode: VideoMode,
        frame_rate: Option<f64>,
    ) -> Result<(), CameraError> {
        let t = self.profile.timeouts.call;
        let result = self.call(Operation::SetMode, t, move |c| {
            c.set_mode(&mode, frame_rate)
        });
        // A mode change may change what every feature offers and holds.
        if self.needs_reconnect.is_none() {
            if let Err(e) = self.read_back_all() {
                tracing::debug!("read-back after a video-mode change failed: {e}");
            }
        }
        result
    }

    /// The regions the camera accepts in its current mode (`None`: no ROI control).
    pub fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        let t = self.profile.timeouts.call;
        self.call(Operation::Modes, t, |c| c.roi_limits())
    }

    pub fn roi(&mut self) -> Result<Roi, CameraError> {
        let t = self.profile.timeouts.call;
        self.call(Operation::Modes, t, |c| c.roi())
    }

    /// Selects a region of interest, checked against the camera's bounds and unit steps first
    /// (the error names the bound broken); frames then arrive at the region's size.
    pub fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        let Some(limits) = self.roi_limits()? else {
            return Err(CameraError::not_supported(
                self.device(),
                format!("region of interest {roi} (no ROI/Format7 control)"),
            ));
        };
        limits.check(self.device(), &roi)?;
        let t = self.profile.timeouts.call;
        self.call(Operation::SetMode, t, move |c| c.set_roi(roi))
    }

    pub fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        let t = self.profile.timeouts.call;
        self.call(Operation::Modes, t, |c| c.trigger_caps())
    }

    pub fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        let t = self.profile.feature_timeout(Feature::Trigger);
        self.call(Operation::Feature(Feature::Trigger), t, |c| c.trigger())
    }

    /// Sets the trigger mode and source, checked against what the camera offers; the `trigger`
    /// feature is read back and published, so the feature table shows the change.
    pub fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        let caps = self.trigger_caps()?;
        caps.check(self.device(), &setting)?;
        let t = self.profile.feature_timeout(Feature::Trigger);
        let result = self.call(Operation::Feature(Feature::Trigger), t, move |c| {
            c.set_trigger(setting)
        });
        if self.feature_info(Feature::Trigger).is_ok_and(|i| i.present) {
            self.publish_after(Feature::Trigger, &result);
        }
        result
    }

    /// Fires the software trigger: one frame from a camera in software-trigger mode.
    pub fn fire_trigger(&mut self) -> Result<(), CameraError> {
        let t = self.profile.feature_timeout(Feature::Trigger);
        self.call(Operation::Feature(Feature::Trigger), t, |c| {
            c.fire_trigger()
        })
    }

    /// Modes, region and trigger in one snapshot (what `camera modes` and the console's modes
    /// overlay show).
    pub fn mode_state(&mut self) -> Result<ModeState, CameraError> {
        Ok(ModeState {
            modes: self.modes()?,
            current: self.current_mode()?,
            roi: self.roi()?,
            roi_limits: self.roi_limits()?,
            trigger: self.trigger()?,
            trigger_caps: self.trigger_caps()?,
        })
    }

    fn stream_cmd(&mut self, on: bool) -> Result<(), CameraError> {
        let operation = if on {
            Operation::Start
        } else {
            Operation::Stop
        };
        if let Some(reason) = &self.needs_reconnect {
            return Err(CameraError::NotConnected {
                device: self.identity.id.clone(),
                reason: reason.clone(),
            });
        }
        let (tx, rx) = crossbeam_channel::bounded(1);
        if self.worker.cmd.send(Command::Stream(on, tx)).is_err() {
            return Err(self.thread_gone());
        }
        // Stopping may wait for one frame in flight.
        let t = self.profile.timeouts.call + self.profile.timeouts.frame;
        match rx.recv_timeout(t) {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => Err(self.hung(operation, t)),
            Err(RecvTimeoutError::Disconnected) => Err(self.thread_gone()),
        }
    }

    /// Starts streaming into the frame queue.
    pub fn start(&mut self) -> Result<(), CameraError> {
        self.stream.stats.reset_sequence();
        self.stream_cmd(true)?;
        self.streaming = true;
        Ok(())
    }

    pub fn stop(&mut self) -> Result<(), CameraError> {
        self.streaming = false;
        self.stream_cmd(false)
    }

    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The next queued frame (shortcut for `stream().recv_timeout`).
    pub fn next_frame(&self, timeout: Duration) -> Result<Frame, CameraError> {
        self.stream.recv_timeout(timeout).map_err(|e| match e {
            crate::stream::RecvError::Timeout => CameraError::Timeout {
                device: self.identity.id.clone(),
                operation: Operation::Frame,
                timeout,
            },
            crate::stream::RecvError::Closed => {
                CameraError::lost(&self.identity.id, "frame queue closed")
            }
        })
    }

    /// Replaces the device thread with a fresh one that reopens the camera.
    fn respawn(&mut self) -> Result<(), CameraError> {
        self.worker.state.abandoned.store(true, Ordering::Release);
        let (worker, identity) = spawn_worker(
            self.opener.clone(),
            self.pool.clone(),
            self.frames_tx.clone(),
            self.stream.stats.clone(),
            self.events_tx.clone(),
            self.profile.timeouts.frame,
            self.profile.timeouts.open,
            &self.options.label,
        )?;
        // Dropping the old sender lets an idle old thread see the channel close and exit.
        self.worker = worker;
        self.identity = identity;
        Ok(())
    }

    /// Brings the camera back after a loss or a hang, without restarting the program: a bus
    /// reset where the backend has one, else a reopen; a thread stuck in a hung call is abandoned.
    /// Streaming resumes if it was on.
    pub fn reconnect(&mut self) -> Result<(), CameraError> {
        let mut stuck = self.worker.state.busy.load(Ordering::Acquire);
        if stuck {
            // A call that was just released finishes on its own within moments; give it that
            // chance first, because abandoning the thread races with its last act on the device
            // (seen as a stream that did not resume after a released hang under load).
            let deadline = Instant::now() + Duration::from_millis(500);
            while stuck && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(2));
                stuck = self.worker.state.busy.load(Ordering::Acquire);
            }
        }
        if stuck {
            tracing::warn!(
                device = self.device(),
                "abandoning a device thread stuck in a call"
            );
            self.respawn()?;
        } else {
            let (tx, rx) = crossbeam_channel::bounded(1);
            let sent = self.worker.cmd.send(Command::Reconnect(tx)).is_ok();
            let t = self.profile.timeouts.open;
            let result = if sent {
                match rx.recv_timeout(t) {
                    Ok(r) => r.map(Some),
                    Err(RecvTimeoutError::Timeout) => {
                        // The reconnect itself hung: fall back to a fresh thread.
                        Ok(None)
                    }
                    Err(RecvTimeoutError::Disconnected) => Ok(None),
                }
            } else {
                Ok(None)
            };
            match result? {
                Some(id) => self.identity = id,
                None => self.respawn()?,
            }
        }
        self.needs_reconnect = None;
        self.stream.stats.reset_sequence();
        self.stream.stats.reconnects.fetch_add(1, Ordering::Relaxed);
        if self.streaming {
            self.stream_cmd(true)?;
        }
        tracing::info!(camera = %self.identity, "camera reconnected");
        // A reopened camera may have come back with other settings: what it has is the truth.
        self.read_back_after_reconnect();
        let _ = self.events_tx.send(CameraEvent::Reconnected);
        Ok(())
    }

    /// Reads every feature of a reopened camera back, one call per feature: a feature whose
    /// read-back hangs (the fault that may have caused the reconnect) is left unknown and the
    /// thread stuck in it abandoned, so that one hung feature does not wedge the handle again
    /// and every other feature is still read and published.
    fn read_back_after_reconnect(&mut self) {
        let mut states = Vec::with_capacity(Feature::ALL.len());
        for &feature in Feature::ALL.iter() {
            let profile = self.profile.clone();
            let timeout = self.profile.feature_timeout(feature) * 4;
            match self.call(Operation::Feature(feature), timeout, move |c| {
                read_feature(c, &profile, feature)
            }) {
                Ok(state) => states.push(state),
                Err(e) => {
                    tracing::warn!("read-back of {feature} after the reconnect failed: {e}");
                    if self.needs_reconnect.take().is_some() {
                        if let Err(e) = self.respawn() {
                            tracing::warn!("reopening after a hung read-back failed: {e}");
                            self.needs_reconnect = Some(e.to_string());
                            break;
                        }
                        if self.streaming {
                            if let Err(e) = self.stream_cmd(true) {
                                tracing::warn!("restarting the stream failed: {e}");
                            }
                        }
                    }
                }
            }
        }
        self.store.publish_features(states);
    }
}

impl Drop for CameraHandle {
    fn drop(&mut self) {
        // The device thread ends when its command channel closes; a stuck one when its call returns.
        self.worker.state.abandoned.store(true, Ordering::Release);
    }
}
