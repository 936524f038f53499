//! The simulated camera: a first-class device (the console's default) that renders the surface
//! through the scene simulator, answers its IIDC features with a sensor model, and injects faults
//! on request (dropped frames, a corrupt frame, a hang on a chosen feature, a disconnect).
//!
//! The device's state lives behind a [`MockControl`] shared with the test or console, so it
//! survives reopening (like a real camera across a bus reset) and can be steered live.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use parking_lot::{Mutex, MutexGuard};

use crate::device::light::{LightState, Segment};
use crate::geometry::Pose;
use crate::imaging::frame::{BayerPattern, Frame, PixelFormat};
use crate::sim::{
    CameraModel, FocusField, LightLevels, Renderer, SensorModel, SensorSettings, Surface,
};
use crate::stream::BufferPool;

use super::error::{CameraError, Operation};
use super::feature::{Feature, FeatureInfo, FeatureMode, LinearScale, Unit};
use super::modes::{Roi, RoiLimits, TriggerCaps, TriggerMode, TriggerSetting, TriggerSource};
use super::traits::{Camera, CameraIdentity, VideoMode};

/// Physical sensor settings the features map to (what the simulator's sensor model consumes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorState {
    pub exposure_s: f64,
    pub gain_db: f64,
    /// Red and blue channel gains relative to green.
    pub wb_red: f64,
    pub wb_blue: f64,
    pub gamma: f64,
    /// Black-level offset in digital numbers.
    pub brightness: f64,
    pub fps: f64,
    /// The lens' focus and the head's tilt (no camera feature: a ring the operator turns).
    pub focus: FocusField,
}

impl SensorState {
    /// The simulator's settings for this state.
    pub fn settings(&self) -> SensorSettings {
        SensorSettings {
            exposure_s: self.exposure_s,
            gain_db: self.gain_db,
            wb_red: self.wb_red,
            wb_blue: self.wb_blue,
            gamma: self.gamma,
            brightness: self.brightness,
        }
    }
}

/// Where the mock camera's illumination comes from: the light controller's levels, read per frame.
pub type LightSource = Arc<dyn Fn() -> LightLevels + Send + Sync>;

/// Lights that never change.
pub fn fixed_lights(levels: LightLevels) -> LightSource {
    Arc::new(move || levels)
}

/// The levels the simulated LED controller actually drives, sampled at every frame.
pub fn controller_lights(state: LightState) -> LightSource {
    Arc::new(move || LightLevels {
        north: state.intensity(Segment::North) as f64,
        east: state.intensity(Segment::East) as f64,
        south: state.intensity(Segment::South) as f64,
        west: state.intensity(Segment::West) as f64,
        ring: state.intensity(Segment::Ring) as f64,
    })
}

/// A renderer that draws the simulator's view of the surface under `lights`. Frame `n` gets the
/// simulator's noise stream `n`, so a mock run is reproducible from its seed.
pub fn sim_renderer(mut renderer: Renderer, lights: LightSource) -> RenderFn {
    Box::new(move |pose, previous, state, n| {
        renderer.set_frame_index(n);
        renderer.set_focus_field(state.focus);
        renderer.render(pose, previous, &state.settings(), &lights())
    })
}

/// [`sim_renderer`] rendering into the frame it is given, whose buffer the camera takes from
/// its pool of spent frames (no allocation per frame while consumers give frames back).
pub fn sim_render_into(mut renderer: Renderer, lights: LightSource) -> RenderIntoFn {
    Box::new(move |pose, previous, state, n, frame| {
        renderer.set_frame_index(n);
        renderer.set_focus_field(state.focus);
        renderer.render_into(pose, previous, &state.settings(), &lights(), frame)
    })
}

/// A renderer that draws a relief sheet (issue 17) under `lights`, sampled once per frame as
/// [`sim_renderer`] does; frame `n` gets the relief renderer's noise stream `n`.
pub fn relief_renderer(
    mut renderer: crate::sim::relief::ReliefRenderer,
    lights: LightSource,
) -> RenderFn {
    Box::new(move |pose, _previous, state, n| {
        renderer.set_frame_index(n);
        renderer.render(pose, &state.settings(), &lights())
    })
}

/// The controller's levels with its trigger input wired to the camera's strobe output: every
/// frame's exposure begins with an edge (the armed strobe's next pattern, nothing when none is
/// armed), then the frame sees the levels in force, as the real wiring does.
pub fn strobed_lights(device: crate::device::light::MockDevice) -> LightSource {
    let levels = controller_lights(device.light_state());
    Arc::new(move || {
        device.trigger();
        levels()
    })
}

/// Renders one frame: pose, previous pose (for motion blur), sensor state, frame number.
pub type RenderFn = Box<dyn FnMut(Pose, Option<Pose>, &SensorState, u64) -> Frame + Send>;

/// As [`RenderFn`], into the frame given (sized, format set and buffer reused as it sees fit).
pub type RenderIntoFn = Box<dyn FnMut(Pose, Option<Pose>, &SensorState, u64, &mut Frame) + Send>;

/// The device's renderer: one that returns new frames, or one that fills a pooled buffer.
enum Render {
    Owned(RenderFn),
    Into(RenderIntoFn),
}

impl Render {
    /// As a [`RenderFn`] (a pooled renderer then allocates a frame per call).
    fn into_owned(self) -> RenderFn {
        match self {
            Render::Owned(f) => f,
            Render::Into(mut f) => Box::new(move |pose, previous, state, n| {
                let mut frame = Frame {
                    format: PixelFormat::Gray8,
                    width: 0,
                    height: 0,
                    sequence: n,
                    timestamp: Duration::ZERO,
                    data: Vec::new(),
                };
                f(pose, previous, state, n, &mut frame);
                frame
            }),
        }
    }
}

/// Spent frames the simulated camera keeps for reuse when no handle gave it a pool.
const OWN_POOL: usize = 4;

/// A scripted path: the pose at a frame number.
pub type PathFn = Box<dyn FnMut(u64) -> Pose + Send>;

/// How a set call on a mock feature behaves: the ways the FO323C lies (thesis sec. 5.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetBehaviour {
    /// Takes the value and reports success.
    Honest,
    /// Reports failure and changes nothing (FO323C brightness, after a stall).
    FailNoEffect,
    /// Reports failure but the value takes effect (FO323C gamma).
    FailButApply,
}

/// One feature of the mock: what it claims, what it really does, and its value.
#[derive(Debug, Clone, PartialEq)]
pub struct MockFeature {
    /// What the camera reports (may lie).
    pub claimed: FeatureInfo,
    /// The range the device really accepts.
    pub true_min: u32,
    pub true_max: u32,
    pub value: u32,
    /// Raw-to-absolute map, where the feature has absolute control.
    pub scale: Option<LinearScale>,
    pub behaviour: SetBehaviour,
    pub mode: FeatureMode,
}

impl MockFeature {
    fn honest(info: FeatureInfo, value: u32, scale: Option<LinearScale>) -> Self {
        MockFeature {
            true_min: info.raw_min,
            true_max: info.raw_max,
            claimed: info,
            value,
            scale,
            behaviour: SetBehaviour::Honest,
            mode: FeatureMode::Manual,
        }
    }
}

/// Everything that defines a mock camera model.
pub struct MockSpec {
    pub vendor: String,
    pub model: String,
    pub serial: String,
    pub mode: VideoMode,
    pub features: BTreeMap<Feature, MockFeature>,
    /// Deliver frames at the frame rate in wall-clock time (the console); tests run unpaced.
    pub paced: bool,
    /// Where the simulated lens focuses and how the head is tilted (sharp and level by default).
    pub focus: FocusField,
}

fn abs_info(min: u32, max: u32, scale: LinearScale, unit: Unit) -> FeatureInfo {
    FeatureInfo::manual(min, max).with_absolute(
        scale.to_absolute(min),
        scale.to_absolute(max),
        unit,
    )
}

impl MockSpec {
    /// The thesis' FO323C with its three lies: white balance claimed absent but working,
    /// brightness (and hue, saturation) claimed settable but failing without effect, gamma
    /// reported failing although it takes effect.
    pub fn fo323c() -> Self {
        let mut features = BTreeMap::new();
        let shutter = LinearScale {
            offset: 0.0,
            scale: 10e-6,
        };
        features.insert(
            Feature::Shutter,
            MockFeature::honest(
                abs_info(1, 4095, shutter, Unit::Seconds),
                100,
                Some(shutter),
            ),
        );
        let gain = LinearScale {
            offset: 0.0,
            scale: 24.0 / 255.0,
        };
        features.insert(
            Feature::Gain,
            MockFeature::honest(abs_info(0, 255, gain, Unit::Decibels), 0, Some(gain)),
        );
        for wb in [Feature::WhiteBalanceUB, Feature::WhiteBalanceVR] {
            let mut f = MockFeature::honest(FeatureInfo::manual(0, 1023), 512, None);
            f.claimed = FeatureInfo::ABSENT;
            features.insert(wb, f);
        }
        let gamma = LinearScale {
            offset: 0.0,
            scale: 0.1,
        };
        let mut g = MockFeature::honest(abs_info(1, 40, gamma, Unit::Ratio), 10, Some(gamma));
        g.behaviour = SetBehaviour::FailButApply;
        features.insert(Feature::Gamma, g);
        for f in [Feature::Brightness, Feature::Hue, Feature::Saturation] {
            let mut m = MockFeature::honest(FeatureInfo::manual(0, 255), 0, None);
            m.behaviour = SetBehaviour::FailNoEffect;
            features.insert(f, m);
        }
        let fps = LinearScale {
            offset: 0.0,
            scale: 1.0,
        };
        features.insert(
            Feature::FrameRate,
            MockFeature::honest(abs_info(1, 30, fps, Unit::FramesPerSecond), 30, Some(fps)),
        );
        // The IIDC trigger feature: raw 0 free-run, 1 external, 2 software (see `TriggerMode::raw`).
        features.insert(
            Feature::Trigger,
            MockFeature::honest(FeatureInfo::manual(0, 2), 0, None),
        );
        MockSpec {
            vendor: "NET GmbH (simulated)".into(),
            model: "FO323C".into(),
            serial: "0x0030e0fe00000001".into(),
            mode: VideoMode {
                width: 1024,
                height: 768,
                format: PixelFormat::Bayer8(BayerPattern::Rggb),
                frame_rates: vec![7.5, 15.0, 30.0],
            },
            features,
            paced: false,
            focus: FocusField::SHARP,
        }
    }

    /// An honest USB webcam: 320x240 YUV420P, features on 16-bit raw scales, no absolute values.
    pub fn webcam() -> Self {
        let mut features = BTreeMap::new();
        let full = FeatureInfo::manual(0, 65535);
        features.insert(Feature::Shutter, MockFeature::honest(full, 1000, None));
        features.insert(Feature::Gain, MockFeature::honest(full, 0, None));
        features.insert(Feature::Brightness, MockFeature::honest(full, 0, None));
        features.insert(Feature::Gamma, MockFeature::honest(full, 21845, None));
        features.insert(
            Feature::WhiteBalanceUB,
            MockFeature::honest(full, 32768, None),
        );
        features.insert(
            Feature::WhiteBalanceVR,
            MockFeature::honest(full, 32768, None),
        );
        let fps = LinearScale {
            offset: 0.0,
            scale: 1.0,
        };
        features.insert(
            Feature::FrameRate,
            MockFeature::honest(abs_info(5, 30, fps, Unit::FramesPerSecond), 30, Some(fps)),
        );
        MockSpec {
            vendor: "brushcam".into(),
            model: "mock webcam".into(),
            serial: "mock-webcam-1".into(),
            mode: VideoMode {
                width: 320,
                height: 240,
                format: PixelFormat::Yuv420p,
                frame_rates: vec![5.0, 10.0, 15.0, 30.0],
            },
            features,
            paced: false,
            focus: FocusField::SHARP,
        }
    }

    /// The sensor state the feature values stand for.
    pub fn sensor_state(&self) -> SensorState {
        let value = |f: Feature| self.features.get(&f).map(|m| (m.value, m));
        let webcam = self.mode.format == PixelFormat::Yuv420p;
        let abs = |f: Feature, default: f64| -> f64 {
            value(f)
                .and_then(|(v, m)| m.scale.map(|s| s.to_absolute(v)))
                .unwrap_or(default)
        };
        let raw = |f: Feature, default: u32| value(f).map(|(v, _)| v).unwrap_or(default);
        if webcam {
            // PWC-style 16-bit controls: shutter in microseconds up to 65 ms, gain up to 12 dB,
            // white balance 32768 = neutral, gamma 21845 (1/3 of range) = 1.0, brightness up to
            // 64 DN of black level.
            SensorState {
                exposure_s: raw(Feature::Shutter, 1000).max(1) as f64 * 1e-6,
                gain_db: raw(Feature::Gain, 0) as f64 / 65535.0 * 12.0,
                wb_red: raw(Feature::WhiteBalanceVR, 32768) as f64 / 32768.0,
                wb_blue: raw(Feature::WhiteBalanceUB, 32768) as f64 / 32768.0,
                gamma: (raw(Feature::Gamma, 21845) as f64 / 21845.0).max(0.05),
                brightness: raw(Feature::Brightness, 0) as f64 / 1024.0,
                fps: abs(Feature::FrameRate, 30.0),
                focus: self.focus,
            }
        } else {
            SensorState {
                exposure_s: abs(Feature::Shutter, 1e-3),
                gain_db: abs(Feature::Gain, 0.0),
                wb_red: raw(Feature::WhiteBalanceVR, 512) as f64 / 512.0,
                wb_blue: raw(Feature::WhiteBalanceUB, 512) as f64 / 512.0,
                gamma: abs(Feature::Gamma, 1.0),
                brightness: raw(Feature::Brightness, 0) as f64 / 4.0,
                fps: abs(Feature::FrameRate, 30.0),
                focus: self.focus,
            }
        }
    }
}

/// Where the mock camera is on the surface.
enum Motion {
    Scripted(PathFn),
    Live(Pose),
}

/// Poses of the most recent frames kept for truth queries.
const TRUTH_HISTORY: usize = 4096;

struct MockDevice {
    spec: MockSpec,
    motion: Motion,
    render: Option<Render>,
    /// Where frame buffers come from (a handle's pool, given back to by the consumers).
    pool: BufferPool,
    connected: bool,
    /// Frames to skip: the sequence number advances without a frame.
    drop_next: u64,
    corrupt_next: u64,
    /// Faults scheduled by sequence number: frames to lose there, or a corrupt frame.
    scheduled_drops: BTreeMap<u64, u64>,
    scheduled_corrupt: Vec<u64>,
    hangs: HashMap<Feature, Receiver<()>>,
    streaming: bool,
    sequence: u64,
    /// Frame index on the motion path (advances with every frame, dropped or not).
    tick: u64,
    previous_pose: Option<Pose>,
    truth: VecDeque<(u64, Pose)>,
    set_calls: HashMap<Feature, u64>,
    /// When the stream started (frame timestamps count from it).
    started: Option<Instant>,
    pacer: Pacer,
    timeline: Timeline,
    /// The selected video mode's size: a centred window of the sensor (`spec.mode`), as
    /// cameras with fixed lower-resolution modes window their sensor.
    mode_size: (u32, u32),
    /// The region of interest within the selected mode; `None`: all of it.
    roi: Option<Roi>,
    trigger_source: TriggerSource,
    /// Triggers received and not yet answered with a frame (software fires, line pulses).
    pending_triggers: u64,
}

/// Smallest region the simulated sensor reads out.
const MIN_ROI: u32 = 16;

/// How often a camera waiting for a trigger looks for a line pulse between commands.
const TRIGGER_POLL: Duration = Duration::from_millis(10);

impl MockDevice {
    /// The modes offered: the sensor's own and its standard smaller windows.
    fn modes(&self) -> Vec<VideoMode> {
        let own = &self.spec.mode;
        let mut out = vec![own.clone()];
        for (w, h) in [(640, 480), (320, 240), (160, 120)] {
            if w < own.width && h < own.height {
                out.push(VideoMode {
                    width: w,
                    height: h,
                    ..own.clone()
                });
            }
        }
        out
    }

    fn roi_limits(&self) -> RoiLimits {
        // Bayer and I420 frames keep their colour layout only on even positions and sizes.
        let step = match self.spec.mode.format {
            PixelFormat::Bayer8(_) | PixelFormat::Yuv420p => 2,
            _ => 1,
        };
        RoiLimits {
            max_width: self.mode_size.0,
            max_height: self.mode_size.1,
            min_width: MIN_ROI,
            min_height: MIN_ROI,
            width_step: step,
            height_step: step,
            x_step: step,
            y_step: step,
        }
    }

    fn roi(&self) -> Roi {
        self.roi
            .unwrap_or(Roi::full(self.mode_size.0, self.mode_size.1))
    }

    /// The part of the rendered sensor frame delivered: the mode's window, then the region.
    fn sensor_window(&self) -> Roi {
        let (sw, sh) = (self.spec.mode.width, self.spec.mode.height);
        // Even offsets keep the Bayer phase of the full frame.
        let x0 = ((sw - self.mode_size.0) / 2) & !1;
        let y0 = ((sh - self.mode_size.1) / 2) & !1;
        let r = self.roi();
        Roi {
            x: x0 + r.x,
            y: y0 + r.y,
            ..r
        }
    }

    fn trigger_mode(&self) -> TriggerMode {
        self.spec
            .features
            .get(&Feature::Trigger)
            .and_then(|f| TriggerMode::from_raw(f.value))
            .unwrap_or(TriggerMode::FreeRun)
    }
}

/// Wall-clock pacing of the simulated camera: frame `tick` is due one period after the last
/// anchor's frame per tick since. The anchor moves when the frame rate changes (pacing every
/// tick at the new rate from the first frame would put the next frame in the past or far in the
/// future: the 42-66 fr/s burst after the wizard) and when the consumer fell more than a frame
/// behind (a real camera drops what nobody took; it does not burst to catch up).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Pacer {
    anchor: Option<(Instant, u64, f64)>,
}

impl Pacer {
    /// When frame `tick` is due at `fps`, the time now being `now`.
    pub(crate) fn due(&mut self, now: Instant, tick: u64, fps: f64) -> Instant {
        let period = Duration::from_secs_f64(1.0 / fps);
        if let Some((t0, k0, f0)) = self.anchor {
            if f0 == fps && tick >= k0 {
                let due = t0 + period.mul_f64((tick - k0) as f64);
                if now <= due + period {
                    return due;
                }
            }
        }
        // Start, a new rate, or too far behind: this frame now, the next a period later.
        self.anchor = Some((now, tick, fps));
        now
    }

    /// Forgets the anchor (a restarted stream paces from its first frame).
    pub(crate) fn reset(&mut self) {
        self.anchor = None;
    }
}

/// Frame timestamps that stay one period apart across frame-rate changes (a timestamp of
/// `tick / fps` jumps when the rate changes). Each timestamp is computed from the anchor of the
/// current rate, not added up frame by frame, so that rounding does not accumulate: at a steady
/// rate frame `k` is at exactly `k / fps`.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Timeline {
    /// (tick, timestamp, frames per second) of the last rate change.
    anchor: Option<(u64, Duration, f64)>,
}

impl Timeline {
    pub(crate) fn timestamp(&mut self, tick: u64, fps: f64) -> Duration {
        let (k0, t0, f0) = match self.anchor {
            Some(a) if tick >= a.0 => a,
            _ => (0, Duration::ZERO, fps),
        };
        let ts = t0 + Duration::from_secs_f64((tick - k0) as f64 / f0);
        // The gap up to this frame ran at the old rate; the next one runs at `fps`.
        self.anchor = Some(if f0 != fps {
            (tick, ts, fps)
        } else {
            (k0, t0, f0)
        });
        ts
    }
}

/// Shared control of a mock camera: fault injection, steering, truth. Clone freely.
#[derive(Clone)]
pub struct MockControl {
    device: Arc<Mutex<MockDevice>>,
}

/// Holds a feature's calls blocked until released (or dropped): a hang the test controls.
pub struct HangGate {
    feature: Feature,
    release: Option<Sender<()>>,
    control: MockControl,
}

impl HangGate {
    /// Lets the blocked calls return and stops hanging new ones.
    pub fn release(mut self) {
        self.open();
    }

    fn open(&mut self) {
        self.control.lock().hangs.remove(&self.feature);
        // Dropping the sender wakes every blocked receiver with `Disconnected`.
        self.release.take();
    }
}

impl Drop for HangGate {
    fn drop(&mut self) {
        self.open();
    }
}

impl MockControl {
    /// A mock device with the given spec, at the origin, unscripted.
    pub fn new(spec: MockSpec) -> Self {
        let (spec_w, spec_h) = (spec.mode.width, spec.mode.height);
        MockControl {
            device: Arc::new(Mutex::new(MockDevice {
                spec,
                motion: Motion::Live(Pose::ORIGIN),
                render: None,
                pool: BufferPool::new(OWN_POOL),
                connected: true,
                drop_next: 0,
                corrupt_next: 0,
                scheduled_drops: BTreeMap::new(),
                scheduled_corrupt: Vec::new(),
                hangs: HashMap::new(),
                streaming: false,
                sequence: 0,
                tick: 0,
                previous_pose: None,
                truth: VecDeque::new(),
                set_calls: HashMap::new(),
                started: None,
                pacer: Pacer::default(),
                timeline: Timeline::default(),
                mode_size: (spec_w, spec_h),
                roi: None,
                trigger_source: TriggerSource::Line(0),
                pending_triggers: 0,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, MockDevice> {
        // A fair lock (parking_lot's eventual fairness hands it over within about 0.5 ms):
        // an unpaced capture thread renders with it held and takes it again at once, and with
        // std's lock a waiter (a device job setting a feature or the pose, the UI reading the
        // exposure) was seen to wait 3.8 s on an idle machine, long enough in the end for the
        // light controller's 10 s watchdog to trip in the wizard test. No poisoning: fault
        // injection keeps working after a panicking test thread.
        self.device.lock()
    }

    /// A mock device that renders `surface` through the simulator with the camera geometry that
    /// matches `spec` (FO323C: 1024x768 Bayer; webcam: 320x240 YUV420P).
    pub fn simulated(
        spec: MockSpec,
        surface: Arc<Surface>,
        sensor: SensorModel,
        seed: u64,
        lights: LightSource,
    ) -> Self {
        let model = match spec.mode.format {
            PixelFormat::Yuv420p => CameraModel::webcam(),
            _ => CameraModel::fo323c(),
        }
        .with_format(spec.mode.format);
        let control = MockControl::new(spec);
        control.set_render_into(sim_render_into(
            Renderer::new(surface, model, sensor, seed),
            lights,
        ));
        control
    }

    /// Turns the simulated focus ring and tilts the head: the following frames are rendered with
    /// this defocus field.
    pub fn set_focus_field(&self, focus: FocusField) {
        self.lock().spec.focus = focus;
    }

    pub fn focus_field(&self) -> FocusField {
        self.lock().spec.focus
    }

    /// Sets the renderer that turns pose and sensor state into frames.
    pub fn set_renderer(&self, render: RenderFn) {
        self.lock().render = Some(Render::Owned(render));
    }

    /// Sets a renderer that fills frames whose buffers come from the camera's pool.
    pub fn set_render_into(&self, render: RenderIntoFn) {
        self.lock().render = Some(Render::Into(render));
    }

    /// Sets the renderer and hands back the one it replaces, so that a caller that swaps the
    /// scene for a while (the wizard's paper stack) puts the old one back without rebuilding it
    /// (a pooled one comes back allocating its frames: the swap is rare and short).
    pub fn replace_renderer(&self, render: RenderFn) -> Option<RenderFn> {
        self.lock()
            .render
            .replace(Render::Owned(render))
            .map(Render::into_owned)
    }

    /// Spent frame buffers waiting in the camera's pool.
    pub fn pooled_buffers(&self) -> usize {
        self.lock().pool.len()
    }

    /// Moves along a scripted path (pose per frame number).
    pub fn set_path(&self, path: PathFn) {
        self.lock().motion = Motion::Scripted(path);
    }

    /// Switches to live steering at `pose`.
    pub fn set_pose(&self, pose: Pose) {
        self.lock().motion = Motion::Live(pose);
    }

    /// Live steering: moves by (dx, dy) world pixels and turns by `dtheta` radians.
    pub fn steer(&self, dx: f64, dy: f64, dtheta: f64) {
        let mut d = self.lock();
        if let Motion::Live(p) = &mut d.motion {
            p.x += dx;
            p.y += dy;
            p.theta = crate::geometry::wrap_angle(p.theta + dtheta);
        } else {
            let current = d.previous_pose.unwrap_or(Pose::ORIGIN);
            d.motion = Motion::Live(Pose::new(
                current.x + dx,
                current.y + dy,
                current.theta + dtheta,
            ));
        }
    }

    /// True pose of the frame with this sequence number (recent frames only).
    pub fn true_pose(&self, sequence: u64) -> Option<Pose> {
        self.lock()
            .truth
            .iter()
            .find(|(s, _)| *s == sequence)
            .map(|(_, p)| *p)
    }

    /// The next `n` frames are lost (sequence numbers skip them).
    pub fn drop_frames(&self, n: u64) {
        self.lock().drop_next += n;
    }

    /// Frames `at..at + n` (by sequence number) are lost on the bus.
    pub fn schedule_drop(&self, at: u64, n: u64) {
        self.lock().scheduled_drops.insert(at, n);
    }

    /// The frame with sequence number `at` arrives with a truncated buffer.
    pub fn schedule_corrupt(&self, at: u64) {
        self.lock().scheduled_corrupt.push(at);
    }

    /// The next frame arrives with a truncated buffer.
    pub fn corrupt_next(&self) {
        self.lock().corrupt_next += 1;
    }

    /// Calls touching `feature` block until the returned gate is released.
    pub fn hang_on(&self, feature: Feature) -> HangGate {
        let (tx, rx) = crossbeam_channel::bounded(0);
        self.lock().hangs.insert(feature, rx);
        HangGate {
            feature,
            release: Some(tx),
            control: self.clone(),
        }
    }

    /// The bus jams: every call fails with `Lost` until a reconnect (bus reset).
    pub fn disconnect(&self) {
        self.lock().connected = false;
    }

    pub fn is_connected(&self) -> bool {
        self.lock().connected
    }

    /// Set calls the device received for `feature` (whatever they returned).
    pub fn set_calls(&self, feature: Feature) -> u64 {
        self.lock().set_calls.get(&feature).copied().unwrap_or(0)
    }

    /// The device's true value of a feature, bypassing its claims.
    pub fn true_value(&self, feature: Feature) -> Option<u32> {
        self.lock().spec.features.get(&feature).map(|f| f.value)
    }

    pub fn sensor_state(&self) -> SensorState {
        self.lock().spec.sensor_state()
    }

    /// An edge on the external trigger line `line`: a camera in external-trigger mode from that
    /// line exposes one frame; otherwise the pulse is ignored, as by a real camera.
    pub fn pulse_trigger_line(&self, line: u8) {
        let mut d = self.lock();
        if d.trigger_mode() == TriggerMode::External
            && d.trigger_source == TriggerSource::Line(line)
        {
            d.pending_triggers += 1;
        }
    }

    /// The camera is in a trigger mode and no trigger is waiting: no frame would come now.
    pub fn awaiting_trigger(&self) -> bool {
        let d = self.lock();
        d.trigger_mode() != TriggerMode::FreeRun && d.pending_triggers == 0
    }

    /// Triggers received and not yet answered with a frame.
    pub fn pending_triggers(&self) -> u64 {
        self.lock().pending_triggers
    }

    /// Opens a camera on this device.
    pub fn camera(&self) -> MockCamera {
        MockCamera {
            control: self.clone(),
        }
    }
}

/// A [`Camera`] on a mock device.
pub struct MockCamera {
    control: MockControl,
}

impl MockCamera {
    pub fn control(&self) -> &MockControl {
        &self.control
    }

    fn device_id(d: &MockDevice) -> String {
        d.spec.model.clone()
    }

    /// Locks the device, failing with `Lost` when disconnected and blocking first if `feature`
    /// is made to hang.
    fn enter(&self, feature: Option<Feature>) -> Result<MutexGuard<'_, MockDevice>, CameraError> {
        if let Some(f) = feature {
            let gate = self.control.lock().hangs.get(&f).cloned();
            if let Some(gate) = gate {
                tracing::debug!(feature = %f, "mock call hangs until released");
                // Blocks until the test drops the sender; no message is ever sent.
                let _ = gate.recv();
            }
        }
        let d = self.control.lock();
        if !d.connected {
            return Err(CameraError::lost(&Self::device_id(&d), "bus jammed"));
        }
        Ok(d)
    }

    fn feature(d: &mut MockDevice, feature: Feature) -> Result<&mut MockFeature, CameraError> {
        let id = Self::device_id(d);
        d.spec
            .features
            .get_mut(&feature)
            .ok_or_else(|| CameraError::not_supported(&id, format!("feature {feature}")))
    }
}

impl Camera for MockCamera {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        let d = self.enter(None)?;
        Ok(CameraIdentity {
            backend: "mock".into(),
            id: Self::device_id(&d),
            vendor: d.spec.vendor.clone(),
            model: d.spec.model.clone(),
            serial: d.spec.serial.clone(),
        })
    }

    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        Ok(self.enter(None)?.modes())
    }

    /// Selects a mode; the region of interest goes back to the whole of the new mode.
    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        let mut d = self.enter(None)?;
        let Some(own) = d
            .modes()
            .into_iter()
            .find(|m| m.width == mode.width && m.height == mode.height && m.format == mode.format)
        else {
            return Err(CameraError::not_supported(
                &Self::device_id(&d),
                format!("video mode {mode}"),
            ));
        };
        d.mode_size = (own.width, own.height);
        d.roi = None;
        if let Some(rate) = frame_rate {
            if !own.frame_rates.iter().any(|r| (r - rate).abs() < 1e-6) {
                return Err(CameraError::not_supported(
                    &Self::device_id(&d),
                    format!("frame rate {rate} in {mode}"),
                ));
            }
            if let Some(f) = d.spec.features.get_mut(&Feature::FrameRate) {
                f.value = rate.round() as u32;
            }
        }
        Ok(())
    }

    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        let d = self.enter(None)?;
        let mut mode = d.spec.mode.clone();
        let r = d.roi();
        (mode.width, mode.height) = (r.width, r.height);
        mode.frame_rates = vec![d.spec.sensor_state().fps];
        Ok(mode)
    }

    fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        Ok(Some(self.enter(None)?.roi_limits()))
    }

    fn roi(&mut self) -> Result<Roi, CameraError> {
        Ok(self.enter(None)?.roi())
    }

    fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        let mut d = self.enter(None)?;
        d.roi_limits().check(&Self::device_id(&d), &roi)?;
        d.roi = (roi != Roi::full(d.mode_size.0, d.mode_size.1)).then_some(roi);
        Ok(())
    }

    fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        let d = self.enter(None)?;
        Ok(if d.spec.features.contains_key(&Feature::Trigger) {
            TriggerCaps {
                modes: TriggerMode::ALL.to_vec(),
                sources: (0..4).map(TriggerSource::Line).collect(),
            }
        } else {
            TriggerCaps {
                modes: vec![TriggerMode::FreeRun],
                sources: Vec::new(),
            }
        })
    }

    fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        let d = self.enter(None)?;
        let mode = d.trigger_mode();
        Ok(TriggerSetting {
            mode,
            source: match mode {
                TriggerMode::Software => TriggerSource::Software,
                _ => d.trigger_source,
            },
        })
    }

    fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        let caps = self.trigger_caps()?;
        let mut d = self.enter(Some(Feature::Trigger))?;
        let id = Self::device_id(&d);
        caps.check(&id, &setting)?;
        if let Some(f) = d.spec.features.get_mut(&Feature::Trigger) {
            f.value = setting.mode.raw();
        }
        if setting.mode == TriggerMode::External {
            d.trigger_source = setting.source;
        }
        // A mode change forgets triggers that were waiting for the old one.
        d.pending_triggers = 0;
        Ok(())
    }

    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        let mut d = self.enter(Some(Feature::Trigger))?;
        if d.trigger_mode() != TriggerMode::Software {
            return Err(CameraError::device(
                &Self::device_id(&d),
                Operation::Feature(Feature::Trigger),
                format!(
                    "software trigger fired in trigger mode {}",
                    d.trigger_mode()
                ),
            ));
        }
        d.pending_triggers += 1;
        Ok(())
    }

    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let d = self.enter(None)?;
        Ok(d.spec
            .features
            .get(&feature)
            .map(|f| f.claimed)
            .unwrap_or(FeatureInfo::ABSENT))
    }

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        let mut d = self.enter(Some(feature))?;
        Ok(Self::feature(&mut d, feature)?.value)
    }

    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let mut d = self.enter(Some(feature))?;
        *d.set_calls.entry(feature).or_insert(0) += 1;
        let id = Self::device_id(&d);
        let f = Self::feature(&mut d, feature)?;
        if raw < f.true_min || raw > f.true_max {
            // What libdc1394 would hand back for a register write the camera rejects.
            return Err(CameraError::device(
                &id,
                Operation::Feature(feature),
                format!("DC1394_FAILURE (value {raw} rejected)"),
            ));
        }
        match f.behaviour {
            SetBehaviour::Honest => {
                f.value = raw;
                Ok(())
            }
            SetBehaviour::FailNoEffect => Err(CameraError::device(
                &id,
                Operation::Feature(feature),
                "DC1394_FAILURE",
            )),
            SetBehaviour::FailButApply => {
                f.value = raw;
                Err(CameraError::device(
                    &id,
                    Operation::Feature(feature),
                    "DC1394_FAILURE",
                ))
            }
        }
    }

    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let mut d = self.enter(Some(feature))?;
        let id = Self::device_id(&d);
        let f = Self::feature(&mut d, feature)?;
        match f.scale {
            Some(s) => Ok(s.to_absolute(f.value)),
            None => Err(CameraError::not_supported(
                &id,
                format!("absolute control of {feature}"),
            )),
        }
    }

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let raw = {
            let mut d = self.enter(None)?;
            let id = Self::device_id(&d);
            let f = Self::feature(&mut d, feature)?;
            match f.scale {
                Some(s) => s.to_raw(value, f.true_min, f.true_max),
                None => {
                    return Err(CameraError::not_supported(
                        &id,
                        format!("absolute control of {feature}"),
                    ))
                }
            }
        };
        self.set_raw(feature, raw)
    }

    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        let mut d = self.enter(Some(feature))?;
        Ok(Self::feature(&mut d, feature)?.mode)
    }

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        let mut d = self.enter(Some(feature))?;
        let id = Self::device_id(&d);
        let f = Self::feature(&mut d, feature)?;
        let ok = match mode {
            FeatureMode::Manual => true,
            FeatureMode::Auto => f.claimed.modes.auto,
            FeatureMode::OnePush => f.claimed.modes.one_push,
        };
        if !ok {
            return Err(CameraError::not_supported(
                &id,
                format!("{} mode of {feature}", mode.name()),
            ));
        }
        f.mode = mode;
        Ok(())
    }

    fn start(&mut self) -> Result<(), CameraError> {
        let mut d = self.enter(None)?;
        d.streaming = true;
        d.started = Some(Instant::now());
        // Pace from the current sequence so a restarted stream does not burst to catch up.
        d.pacer.reset();
        d.previous_pose = None;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        let mut d = self.enter(None)?;
        d.streaming = false;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        let mut d = self.enter(None)?;
        let id = Self::device_id(&d);
        if !d.streaming {
            return Err(CameraError::NotConnected {
                device: id,
                reason: "not streaming".into(),
            });
        }
        let state = d.spec.sensor_state();
        let fps = state.fps.max(0.1);
        let triggered = d.trigger_mode() != TriggerMode::FreeRun;
        if triggered {
            // A triggered camera exposes one frame per trigger, at once, and none without.
            if d.pending_triggers == 0 {
                return Err(CameraError::Timeout {
                    device: id,
                    operation: Operation::Frame,
                    timeout,
                });
            }
            d.pending_triggers -= 1;
        } else if d.spec.paced {
            let tick = d.tick;
            let now = Instant::now();
            let due = d.pacer.due(now, tick, fps);
            if due > now {
                let wait = due - now;
                if wait > timeout {
                    return Err(CameraError::Timeout {
                        device: id,
                        operation: Operation::Frame,
                        timeout,
                    });
                }
                drop(d);
                std::thread::sleep(wait);
                d = self.enter(None)?;
            }
        }
        // Lost frames still move the camera and use up sequence numbers.
        let seq_now = d.sequence;
        if let Some(n) = d.scheduled_drops.remove(&seq_now) {
            d.drop_next += n;
        }
        while d.drop_next > 0 {
            d.drop_next -= 1;
            let _ = next_pose(&mut d);
            d.sequence += 1;
            d.tick += 1;
        }
        let pose = next_pose(&mut d);
        let previous = d.previous_pose.replace(pose);
        let sequence = d.sequence;
        let tick = d.tick;
        d.sequence += 1;
        d.tick += 1;
        d.truth.push_back((sequence, pose));
        if d.truth.len() > TRUTH_HISTORY {
            d.truth.pop_front();
        }
        let scheduled = d.scheduled_corrupt.iter().position(|&s| s == sequence);
        let corrupt = if let Some(i) = scheduled {
            d.scheduled_corrupt.swap_remove(i);
            true
        } else if d.corrupt_next > 0 {
            d.corrupt_next -= 1;
            true
        } else {
            false
        };
        let mode = d.spec.mode.clone();
        let window = d.sensor_window();
        let timestamp = d.timeline.timestamp(tick, fps);
        let pool = d.pool.clone();
        let mut frame = match d.render.as_mut() {
            Some(Render::Owned(render)) => render(pose, previous, &state, sequence),
            Some(Render::Into(render)) => {
                let mut frame = Frame {
                    format: mode.format,
                    width: mode.width,
                    height: mode.height,
                    sequence,
                    timestamp,
                    data: pool.take(mode.format.buffer_len(mode.width, mode.height)),
                };
                render(pose, previous, &state, sequence, &mut frame);
                frame
            }
            None => {
                return Err(CameraError::device(
                    &id,
                    Operation::Frame,
                    "mock camera has no renderer",
                ))
            }
        };
        if frame.width != mode.width || frame.height != mode.height || frame.format != mode.format {
            return Err(CameraError::device(
                &id,
                Operation::Frame,
                format!(
                    "renderer made {}x{} {}, mode is {mode}",
                    frame.width, frame.height, frame.format
                ),
            ));
        }
        if window != Roi::full(mode.width, mode.height) {
            let cropped = super::modes::crop(&frame, &window).ok_or_else(|| {
                CameraError::device(
                    &id,
                    Operation::Frame,
                    format!("region {window} does not fit the {mode} sensor"),
                )
            })?;
            // The whole sensor's buffer is spent at once.
            pool.recycler()
                .give(std::mem::replace(&mut frame, cropped).data);
        }
        if corrupt {
            // A short read off the bus: the buffer is truncated.
            let half = frame.data.len() / 2;
            frame.data.truncate(half);
        }
        frame.sequence = sequence;
        frame.timestamp = timestamp;
        Ok(frame)
    }

    fn frame_wait(&mut self) -> Option<Duration> {
        let mut d = self.control.lock();
        if !d.streaming || !d.connected {
            return None;
        }
        if d.trigger_mode() != TriggerMode::FreeRun {
            // Nothing is due until a trigger comes: look again soon for a line pulse (a software
            // fire arrives as a command and ends the wait at once).
            return Some(if d.pending_triggers > 0 {
                Duration::ZERO
            } else {
                TRIGGER_POLL
            });
        }
        if !d.spec.paced {
            return None;
        }
        let fps = d.spec.sensor_state().fps.max(0.1);
        let tick = d.tick;
        let now = Instant::now();
        let due = d.pacer.due(now, tick, fps);
        Some(due.saturating_duration_since(now))
    }

    fn use_buffer_pool(&mut self, pool: BufferPool) {
        self.control.lock().pool = pool;
    }

    fn reconnect(&mut self) -> Result<(), CameraError> {
        // A bus reset clears the jam; the camera comes back idle with its settings kept.
        let mut d = self.control.lock();
        d.connected = true;
        d.streaming = false;
        Ok(())
    }
}

fn next_pose(d: &mut MockDevice) -> Pose {
    match &mut d.motion {
        Motion::Scripted(path) => path(d.tick),
        Motion::Live(p) => *p,
    }
}

#[cfg(test)]
mod pacing_tests {
    use super::*;

    /// A fake clock: the pacer is a pure function of the times it is given.
    #[test]
    fn pacing_holds_the_rate_across_rate_changes_and_never_bursts() {
        let t0 = Instant::now();
        let mut p = Pacer::default();
        let ms = |n: f64| t0 + Duration::from_secs_f64(n / 1000.0);
        // 30 fr/s from the start: frame k is due k/30 s in.
        assert_eq!(p.due(t0, 0, 30.0), t0);
        let d5 = p.due(ms(100.0), 5, 30.0);
        assert!((d5 - t0).as_secs_f64() - 5.0 / 30.0 < 1e-9);
        // 60 frames at 7.5 fr/s (a long exposure) ...
        let mut now = ms(200.0);
        let mut due = p.due(now, 6, 7.5);
        for tick in 7..66 {
            now = due;
            due = p.due(now, tick, 7.5);
            assert!((due - now).as_secs_f64() - 1.0 / 7.5 < 1e-9);
        }
        // ... then 30 fr/s again: the next frames come 1/30 s apart, not all at once to catch
        // up with tick / 30 (the burst seen after the wizard).
        now = due;
        let mut last = p.due(now, 66, 30.0);
        for tick in 67..100 {
            let d = p.due(last, tick, 30.0);
            let gap = (d - last).as_secs_f64();
            assert!((gap - 1.0 / 30.0).abs() < 1e-6, "tick {tick}: gap {gap}");
            last = d;
        }
        // A consumer 2 s late gets the frame now and the next one a period later.
        let late = last + Duration::from_secs(2);
        assert_eq!(p.due(late, 100, 30.0), late);
        let next = p.due(late, 101, 30.0);
        assert!(((next - late).as_secs_f64() - 1.0 / 30.0).abs() < 1e-6);
    }

    #[test]
    fn timestamps_stay_one_period_apart_across_rate_changes() {
        let mut t = Timeline::default();
        let mut prev = t.timestamp(0, 30.0);
        for (tick, fps) in (1..200u64).map(|k| (k, if (50..120).contains(&k) { 7.5 } else { 30.0 }))
        {
            let ts = t.timestamp(tick, fps);
            let gap = (ts - prev).as_secs_f64();
            let fps_before = if (51..121).contains(&tick) { 7.5 } else { 30.0 };
            assert!((gap - 1.0 / fps_before).abs() < 1e-6, "tick {tick}: {gap}");
            prev = ts;
        }
    }
}

#[cfg(test)]
mod pool_tests {
    use super::*;

    fn simulated_webcam(seed: u64) -> MockControl {
        let (w, h) = (400u32, 300u32);
        let n = (w * h) as usize;
        let planes =
            [0.2f32, 0.5, 0.8].map(|v| (0..n).map(|i| v + 0.1 * ((i % 7) as f32 / 7.0)).collect());
        let surface = Arc::new(Surface::from_linear_planes(w, h, planes, 1.0).unwrap());
        let control = MockControl::simulated(
            MockSpec::webcam(),
            surface,
            SensorModel::default(),
            seed,
            fixed_lights(LightLevels::default()),
        );
        control.set_pose(Pose::new(200.0, 150.0, 0.0));
        control
    }

    /// A spent frame given back is the buffer the next frame is rendered into, with nothing of
    /// the old frame left in it; a frame not given back is simply not reused.
    #[test]
    fn simulated_frames_reuse_the_buffers_given_back() {
        let pooled = simulated_webcam(3);
        let mut cam = pooled.camera();
        let pool = BufferPool::new(2);
        cam.use_buffer_pool(pool.clone());
        cam.start().unwrap();
        let fresh = simulated_webcam(3);
        let mut reference = fresh.camera();
        reference.start().unwrap();
        let t = Duration::from_secs(1);
        let first = cam.next_frame(t).unwrap();
        assert_eq!(first.data, reference.next_frame(t).unwrap().data);
        let ptr = first.data.as_ptr();
        pool.recycler().give(first.data);
        assert_eq!(pooled.pooled_buffers(), 1);
        let second = cam.next_frame(t).unwrap();
        assert_eq!(
            second.data.as_ptr(),
            ptr,
            "rendered into the buffer given back"
        );
        assert_eq!(pooled.pooled_buffers(), 0);
        // Every byte is the new frame's: the same as a camera that never reused a buffer.
        assert_eq!(second.data, reference.next_frame(t).unwrap().data);
        // Not given back: the next frame gets a buffer of its own.
        let third = cam.next_frame(t).unwrap();
        assert_ne!(third.data.as_ptr(), second.data.as_ptr());
        assert_eq!(third.data, reference.next_frame(t).unwrap().data);
    }
}
