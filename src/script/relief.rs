//! The relief steps (issue 17) on the script's rig:
//!
//! - `relief white [level N] [ring] [frames N]`: the white target under each light alone (the
//!   lights' flat fields, their positions fitted from them), kept in the run's state. On the
//!   simulated relief sheet (`connect mock ... surface relief`) the step puts the white target
//!   under the camera in the sheet's place and the sheet back afterwards; on real devices the
//!   operator puts the target under the head first.
//! - `relief capture [ring] [level N] [frames N] [to DIR]`: a stop-and-go set at rest
//!   ([`SetCapture::at_rest`]), solved with the lights of the run's calibration profile when its
//!   directional step ran, else with the white frames of the last `relief white`; the maps
//!   ([`export_maps`]) into `DIR` (default `relief/SCRIPT/` in the work folder), never over
//!   existing maps.
//!
//! Both drive the capture's state machine frame by frame on the lockstep camera (one frame
//! granted at a time, after the controller acknowledged the last switch, so every frame is
//! exposed under the levels asked for) and leave the lights as they found them.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::calibration::CalibrationProfile;
use crate::device::camera::{CameraError, Feature, FeatureMode};
use crate::device::light::{LightController, Segment};
use crate::geometry::Pose;
use crate::imaging::Frame;
use crate::scanner::relief::{
    export_maps, solve_set, CaptureOptions, LightCalibration, SetCapture, SetLight, Want,
};

use super::rig::Rig;
use super::run::{wait_frame, Waited};
use super::ScriptError;

/// Options of `relief white`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefWhiteStep {
    /// Frames of the white target averaged per light, 1..=64.
    pub frames: usize,
    /// Level of each light alone, 1..=15 (the captures must use the same).
    pub level: u8,
    /// Also the ring on its own (for `relief capture ring`).
    pub ring: bool,
}

impl Default for ReliefWhiteStep {
    fn default() -> Self {
        ReliefWhiteStep {
            frames: 4,
            level: CaptureOptions::default().level,
            ring: false,
        }
    }
}

/// Options of `relief capture`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReliefCaptureStep {
    /// Also take the ring on its own.
    pub ring: bool,
    /// Level of each light alone; `None`: the light calibration's (another is refused: the flat
    /// fields hold for the level they were taken at).
    pub level: Option<u8>,
    /// Give up waiting for the scanner to rest after this many frames; `None`: the capture's
    /// default.
    pub frames: Option<u32>,
    /// A strobed run of this many frames while the scanner moves, instead of a set at rest.
    pub moving: Option<usize>,
    pub output: Option<PathBuf>,
}

/// The lights' calibration of the last `relief white`, kept for the captures after it.
#[derive(Debug, Clone)]
pub(crate) struct WhiteLights {
    pub lights: Vec<LightCalibration>,
    pub level: u8,
    pub size: (usize, usize),
    /// The camera's raw settings the fields were taken at (what scales or mixes the luma).
    pub settings: Vec<(Feature, u32)>,
}

/// The features whose values a light's flat field holds for: exposure and gain scale it, white
/// balance weighs the channels the luma mixes, brightness offsets and gamma bends it.
const FIELD_FEATURES: [Feature; 6] = [
    Feature::Shutter,
    Feature::Gain,
    Feature::WhiteBalanceUB,
    Feature::WhiteBalanceVR,
    Feature::Brightness,
    Feature::Gamma,
];

/// What `export_maps` writes into the output folder.
pub(crate) const MAPS: [&str; 5] = crate::scanner::relief::MAP_FILES;

/// A folder under `work_dir/relief/` that does not exist yet, named after the script.
pub(crate) fn default_output(work_dir: &Path, script: &str) -> PathBuf {
    super::calibrate::fresh_output(&work_dir.join("relief"), script)
}

/// How the steps take frames: the runner's frame timeout and its stop flag.
pub(crate) struct Driver {
    pub timeout: Duration,
    /// The runner's stop flag (a signal's number once one arrived).
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicUsize>>,
}

impl Driver {
    /// One frame granted and taken (corrupt frames skipped, each with its own credit).
    fn frame(&self, rig: &mut Rig) -> Result<Frame, ScriptError> {
        self.frame_of(&rig.camera, &rig.credits)
    }

    /// [`Driver::frame`] from the camera and the credits alone (the lights stay free to lend).
    fn frame_of(
        &self,
        camera: &crate::device::camera::CameraHandle,
        credits: &Option<(
            crossbeam_channel::Sender<()>,
            crossbeam_channel::Receiver<()>,
        )>,
    ) -> Result<Frame, ScriptError> {
        super::run::cancelled_by(self.cancel.as_deref())?;
        let deadline = Instant::now() + self.timeout;
        loop {
            if let Some((tx, _)) = credits {
                let _ = tx.send(());
            }
            match wait_frame(camera, deadline) {
                Waited::Frame(f) => return Ok(f),
                Waited::Corrupt => continue,
                Waited::Lost(reason) => {
                    if let Some((_, rx)) = credits {
                        while rx.try_recv().is_ok() {}
                    }
                    return Err(CameraError::lost("camera", reason).into());
                }
                Waited::Timeout => {
                    return Err(ScriptError::NoFrame {
                        seconds: self.timeout.as_secs_f64(),
                    })
                }
            }
        }
    }

    /// Drives `capture` to its end; the true pose of its last frame on the simulated scanner.
    /// The lights are put back as they were before, whatever the outcome.
    fn drive(&self, rig: &mut Rig, capture: &mut SetCapture) -> Result<Option<Pose>, ScriptError> {
        // Frames granted before the step and not taken would be rendered under the old lights.
        rig.drain_credits();
        let stream = rig.camera.stream();
        while stream.try_recv().is_some() {}
        let before = rig.light.get()?;
        let result = (|| -> Result<Option<Pose>, ScriptError> {
            rig.light.set_all(capture.begin())?;
            let mut pose = None;
            loop {
                let frame = self.frame(rig)?;
                if let Some(m) = &rig.mock {
                    pose = m.true_pose(frame.sequence).or(pose);
                }
                match capture.push(&frame)? {
                    Want::Frame => {}
                    Want::Lights(l) => rig.light.set_all(l)?,
                    Want::Done => return Ok(pose),
                }
            }
        })();
        let restored = rig.light.set_all(before);
        let pose = result?;
        restored?;
        Ok(pose)
    }
}

fn options(level: u8, ring: bool, driver: &Driver) -> CaptureOptions {
    CaptureOptions {
        level,
        ring,
        frame_timeout: driver.timeout,
        ..CaptureOptions::default()
    }
}

/// `relief white`: the lights' flat fields and fitted positions, and the step's message.
pub(crate) fn white(
    rig: &mut Rig,
    step: &ReliefWhiteStep,
    driver: &Driver,
) -> Result<(String, WhiteLights), ScriptError> {
    let opts = options(step.level, step.ring, driver);
    let mut capture = SetCapture::white(&opts, step.frames);
    // What the camera lacks is not recorded (and not put back).
    let settings: Vec<(Feature, u32)> = FIELD_FEATURES
        .into_iter()
        .filter_map(|f| rig.camera.get_raw(f).ok().map(|raw| (f, raw)))
        .collect();
    // The simulated relief sheet makes way for the white target meanwhile.
    let sheet = match (&rig.relief, &rig.mock) {
        (Some(relief), Some(control)) => Some((
            control.clone(),
            control.replace_renderer(relief.white_renderer()?),
        )),
        _ => {
            tracing::info!("relief white: the white target should be under the head");
            None
        }
    };
    let driven = driver.drive(rig, &mut capture);
    if let Some((control, Some(render))) = sheet {
        control.set_renderer(render);
    }
    driven?;
    let used = capture.frames_used();
    // Positions fitted from the fields (the LEDs' lines as the head's drawing has them), as the
    // calibration's directional step does: nothing here knows where the simulator put them.
    let lights = capture.into_white(None)?;
    let size = lights
        .first()
        .map_or((0, 0), |l| (l.flat.width, l.flat.height));
    let names: Vec<&str> = lights.iter().map(|l| l.segment.name()).collect();
    let msg = format!(
        "white target under {} lights alone ({}) at level {}: {} frames each, {used} frames in all; \
         flat fields of {}x{} and fitted positions kept for `relief capture`",
        lights.len(),
        names.join(", "),
        step.level,
        step.frames,
        size.0,
        size.1
    );
    Ok((
        msg,
        WhiteLights {
            lights,
            level: step.level,
            size,
            settings,
        },
    ))
}

/// Where a capture's light calibration comes from.
enum Source {
    Profile(PathBuf),
    White,
}

/// `relief capture`: the set, the maps in `output`, the step's message. `profile` is the run's
/// calibration profile (its directional table, if it has one, wins over `white`).
pub(crate) fn capture(
    rig: &mut Rig,
    step: &ReliefCaptureStep,
    output: &Path,
    profile: Option<&Path>,
    white: Option<&WhiteLights>,
    driver: &Driver,
) -> Result<String, ScriptError> {
    // The mode in force (a region of interest, a frame rate set since the rig was built).
    let mode = rig.camera.current_mode()?;
    let frame_size = (mode.width as usize, mode.height as usize);
    let fps = mode
        .frame_rates
        .first()
        .or(rig.mode.frame_rates.last())
        .copied()
        .unwrap_or(30.0)
        .max(0.1);
    let stored = match profile {
        Some(p) => {
            let loaded = CalibrationProfile::load(p).map_err(|e| ScriptError::Config {
                path: p.to_path_buf(),
                message: format!("relief capture: the calibration profile: {e}"),
            })?;
            (!loaded.directional.is_empty()).then_some((p.to_path_buf(), loaded))
        }
        None => None,
    };
    // The lights, the level they were calibrated at, the size of their fields.
    let (lights, level, size, source) = match (&stored, white) {
        (Some((path, profile)), _) => {
            let first = &profile.directional[0];
            (
                LightCalibration::from_profile(profile),
                first.level,
                (first.flat.width, first.flat.height),
                Source::Profile(path.clone()),
            )
        }
        (None, Some(w)) => (w.lights.clone(), w.level, w.size, Source::White),
        (None, None) => {
            return Err(ScriptError::Missing {
                what: format!(
                    "relief capture: no light calibration: {}run `relief white` with the white \
                     target under the head first (or `calibrate white`, whose directional step \
                     stores the lights in the profile)",
                    match profile {
                        Some(p) =>
                            format!("the profile {} has no directional table; ", p.display()),
                        None => String::new(),
                    }
                ),
            })
        }
    };
    let what = match &source {
        Source::Profile(p) => format!("the calibration profile {}", p.display()),
        Source::White => "the white frames of `relief white`".to_string(),
    };
    if size != frame_size {
        return Err(ScriptError::Missing {
            what: format!(
                "relief capture: {what} holds {}x{} light fields; the camera takes {}x{} frames",
                size.0, size.1, frame_size.0, frame_size.1
            ),
        });
    }
    if let Some(l) = step.level.filter(|&l| l != level) {
        return Err(ScriptError::Missing {
            what: format!(
                "relief capture level {l}: {what} was taken at level {level} (its flat fields hold \
                 for that level only)"
            ),
        });
    }
    if step.ring && !lights.iter().any(|l| l.segment == Segment::Ring) {
        return Err(ScriptError::Missing {
            what: format!(
                "relief capture ring: {what} has no ring light (`relief white ring` takes it)"
            ),
        });
    }
    // Maps already there are refused before the capture, not replaced after it.
    std::fs::create_dir_all(output).map_err(|e| ScriptError::Io {
        path: output.to_path_buf(),
        message: e.to_string(),
    })?;
    let outputs: Vec<PathBuf> = MAPS.iter().map(|f| output.join(f)).collect();
    let refs: Vec<&Path> = outputs.iter().map(PathBuf::as_path).collect();
    // Refused as `calibrate linearity` refuses its files: the message names the one there.
    crate::fsio::check_distinct_outputs(&refs, &crate::fsio::Inputs::default(), false).map_err(
        |e| ScriptError::Unsupported {
            what: format!("relief capture: {e}; relief maps are never overwritten"),
        },
    )?;
    let put_back = match (&stored, white) {
        (Some((_, profile)), _) => {
            put_back_profile(rig, profile);
            String::new()
        }
        (None, Some(w)) => put_back_white(rig, &w.settings),
        (None, None) => String::new(),
    };
    let mut opts = options(level, step.ring, driver);
    if let Some(n) = step.frames {
        opts.max_wait_frames = n;
    }
    let (set, pose, maps, mosaics) = match step.moving {
        None => {
            let mut capture = SetCapture::at_rest(&opts, opts.levels(SetLight::AllOn), false);
            let pose = driver.drive(rig, &mut capture)?;
            let set = capture.into_set()?;
            let maps = solve_set(&set, &lights)?;
            (set, pose, maps, None)
        }
        Some(n) => {
            let (frames, pose) = strobed(rig, &opts, n, driver)?;
            let (maps, m, canvas) = crate::scanner::relief::strobed_relief(
                &frames,
                frame_size.0,
                frame_size.1,
                &lights,
            )?;
            let set = crate::scanner::relief::ReliefSet {
                width: frame_size.0,
                height: frame_size.1,
                images: Vec::new(),
                frames_used: frames.len() as u32,
                frames_in_set: frames.len() as u32,
            };
            (set, pose, maps, Some((m, canvas)))
        }
    };
    export_maps(&maps, output, rig.px_per_mm)?;
    let mosaic_note = match &mosaics {
        Some((m, canvas)) => {
            let written = crate::scanner::relief::export_strobed(m, canvas, output, rig.px_per_mm)?;
            format!(
                "; strobed while moving: {} per-light mosaics and the albedo, normal and height \
                 mosaics of {}x{} px",
                written.len(),
                m.width,
                m.height
            )
        }
        None => String::new(),
    };
    let truth = match (&rig.relief, pose) {
        (Some(relief), Some(pose)) => {
            normals_error(&maps.normals, set.width, set.height, &relief.truth(pose))
        }
        _ => None,
    };
    // The lights the set (or the strobed run's mosaics) saw.
    let lights_used = lights
        .iter()
        .filter(|l| {
            let light = SetLight::Segment(l.segment);
            set.image(light).is_some()
                || mosaics
                    .as_ref()
                    .is_some_and(|(m, _)| m.lights.contains(&light))
        })
        .count();
    Ok(format!(
        "relief set {}: {} frames ({} in the set), {:.2} s per position at {fps} fr/s ({:.2} s \
         for the set); {lights_used} lights at level {level} solved with {what}{put_back}{}; wrote {} \
         into {}{mosaic_note}",
        if mosaics.is_some() { "while moving" } else { "at rest" },
        set.frames_used,
        set.frames_in_set,
        set.frames_used as f64 / fps,
        set.frames_in_set as f64 / fps,
        truth.map_or(String::new(), |e| format!(
            "; normals' mean error against the simulator {e:.2} deg"
        )),
        MAPS.join(", "),
        output.display()
    ))
}

/// A strobed run of `n` frames: the credits drained and the queue emptied (no frame is in flight
/// in lockstep, so the first frame granted after arming is the strobe's first step), the strobe
/// armed, frame by frame; on the simulated scanner the head glides [`GLIDE_PX`] a frame from
/// where it rests. The strobe disarmed and the lights put back whatever the outcome. The frames
/// (luma, each with its pattern's light) and the true pose of the first one.
fn strobed(
    rig: &mut Rig,
    opts: &CaptureOptions,
    n: usize,
    driver: &Driver,
) -> Result<(crate::scanner::relief::StrobedFrames, Option<Pose>), ScriptError> {
    rig.drain_credits();
    let stream = rig.camera.stream();
    while stream.try_recv().is_some() {}
    let before = rig.light.get()?;
    let mut first = None;
    if let Some(m) = rig.mock.clone() {
        let p0 = rig
            .camera
            .stats()
            .last_sequence
            .and_then(|s| m.true_pose(s))
            .unwrap_or(rig.home);
        first = Some(p0);
        let mut k0 = None;
        m.set_path(Box::new(move |k| {
            let k0 = *k0.get_or_insert(k);
            Pose::new(p0.x + GLIDE_PX * (k - k0) as f64, p0.y, p0.theta)
        }));
    }
    let (camera, credits) = (&rig.camera, &rig.credits);
    let mut error = None;
    let frames = crate::scanner::relief::capture_strobed_from(
        || match driver.frame_of(camera, credits) {
            Ok(f) => Ok(f),
            Err(e) => {
                let message = e.to_string();
                error = Some(e);
                Err(CameraError::lost("camera", message))
            }
        },
        &mut rig.light,
        opts,
        n,
    );
    if let Some(m) = &rig.mock {
        // Back where the glide ended, at rest.
        m.steer(0.0, 0.0, 0.0);
    }
    let restored = rig.light.set_all(before);
    let frames = match (frames, error) {
        (_, Some(e)) => return Err(e),
        (f, None) => f?,
    };
    restored?;
    Ok((frames, first))
}

/// How far the simulated head glides a frame during a strobed run, camera pixels.
const GLIDE_PX: f64 = 2.0;

/// The camera's features as the profile recorded them (raw values of the settable ones): its
/// lights' fields scale with shutter and gain, and white balance weighs the channels the luma
/// mixes. What the camera refuses is logged, not fatal (a mode it lacks), as the profile's own
/// apply does.
fn put_back_profile(rig: &mut Rig, profile: &CalibrationProfile) {
    crate::scanner::relief::put_back_settings(profile, |f, raw| {
        rig.camera
            .set_feature_mode(f, FeatureMode::Manual)
            .and_then(|_| rig.camera.set_raw(f, raw))
    });
}

/// The camera's features as `relief white` found them, where they changed since; the message's
/// note of what was put back (empty when nothing was).
fn put_back_white(rig: &mut Rig, settings: &[(Feature, u32)]) -> String {
    let mut changed = Vec::new();
    for &(f, raw) in settings {
        if rig.camera.get_raw(f).ok() == Some(raw) {
            continue;
        }
        match rig
            .camera
            .set_feature_mode(f, FeatureMode::Manual)
            .and_then(|_| rig.camera.set_raw(f, raw))
        {
            Ok(()) => changed.push(f.to_string()),
            Err(e) => tracing::warn!("{f}: not put back as at `relief white`: {e}"),
        }
    }
    if changed.is_empty() {
        String::new()
    } else {
        format!(" ({} put back as at `relief white`)", changed.join(", "))
    }
}

/// Mean angle between the recovered and the true normals, degrees, an 8-pixel border left out
/// (the integration's and the flat fields' edges); `None` when the sizes differ.
fn normals_error(
    normals: &[[f32; 3]],
    width: usize,
    height: usize,
    truth: &crate::sim::relief::ReliefTruth,
) -> Option<f64> {
    if (truth.width as usize, truth.height as usize) != (width, height)
        || normals.len() != width * height
        || width <= 16
        || height <= 16
    {
        return None;
    }
    let mut sum = 0.0f64;
    let mut n = 0usize;
    for y in 8..height - 8 {
        for x in 8..width - 8 {
            let (a, b) = (normals[y * width + x], truth.normals[y * width + x]);
            let dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0) as f64;
            sum += dot.acos().to_degrees();
            n += 1;
        }
    }
    Some(sum / n as f64)
}
