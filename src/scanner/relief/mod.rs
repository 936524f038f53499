//! Relief capture (issue 17): the frames of one sheet position lit by each segment in turn, and
//! what becomes of them (flat fields, photometric stereo, heights, files).
//!
//! - Stop and go ([`capture_at_rest`]): frames under the all-on light feed the still detector
//!   (phase correlation of consecutive frames); once the scanner rests, each light of the set is
//!   switched on alone and, `settle_frames` later, one frame taken; the set is checked for
//!   movement by a last all-on frame compared with the first.
//! - While moving ([`capture_strobed`]): the controller's strobe (`T`) is armed with all-on and
//!   directional patterns interleaved, and every frame's exposure steps it (the camera's strobe
//!   output on the controller's trigger input; the mock wires the same edge). All-on frames are
//!   registered to each other by phase correlation; a directional frame between two of them is
//!   placed half way ([`strobed_mosaics`]).
//!
//! Both stop-and-go captures (a set at rest, the lights' white frames) are one frame-by-frame
//! state machine ([`SetCapture`]), driven here from a camera and in the console from the
//! engine's frame tap.
//!
//! How the light and the frame stay in step on real hardware, and where it fails, is in the
//! README ("Directional light and relief").

mod stepper;

pub use stepper::{drive, Progress, SetCapture, Want};

use std::path::Path;
use std::time::Duration;

use crate::device::camera::{Camera, CameraError};
use crate::device::light::{LightController, LightError, Segment, SegmentLevels};
pub use crate::imaging::luma::{frame_luma, luma_demosaicer};
use crate::imaging::ImagingError;
use crate::relief::{
    frankot_chellappa, gradients_from_normals, phase_correlate, photometric_stereo, FlatField,
    LightDir, Observation, PsOptions, ReliefError,
};

/// Errors of a relief capture.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReliefCaptureError {
    #[error(transparent)]
    Camera(#[from] CameraError),
    #[error(transparent)]
    Light(#[from] LightError),
    #[error(transparent)]
    Imaging(#[from] ImagingError),
    #[error(transparent)]
    Relief(#[from] ReliefError),
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
    /// The scanner did not come to rest within the frames allowed.
    #[error("the scanner did not rest for {frames} frames within {waited} frames")]
    NotStill { frames: u32, waited: u32 },
    /// The scanner moved while the set was taken (first and last all-on frames differ).
    #[error("the scanner moved {moved_px:.2} px while the set was taken")]
    Moved { moved_px: f64 },
    /// A strobed run's frames do not hold a full cycle of patterns.
    #[error("{message}")]
    Strobe { message: String },
}

/// One light of a set: a segment alone, or everything on (the registration light).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetLight {
    Segment(Segment),
    AllOn,
}

/// Options of a capture.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureOptions {
    /// Level of a directional (or ring) light on its own (0..steps).
    pub level: u8,
    /// Level of each segment in the all-on frames (lower: five lights at once).
    pub all_on_level: u8,
    /// Also take the ring on its own.
    pub ring: bool,
    /// Frames discarded after each switch (a frame exposed during the switch sees both lights).
    pub settle_frames: u32,
    /// Still: this many consecutive motions under `still_px`.
    pub still_frames: u32,
    pub still_px: f64,
    /// Give up waiting for rest after this many frames.
    pub max_wait_frames: u32,
    pub frame_timeout: Duration,
}

impl Default for CaptureOptions {
    fn default() -> Self {
        CaptureOptions {
            level: 15,
            all_on_level: 4,
            ring: false,
            settle_frames: 1,
            still_frames: 3,
            still_px: 0.3,
            max_wait_frames: 300,
            frame_timeout: Duration::from_secs(2),
        }
    }
}

impl CaptureOptions {
    /// The lights of one set, in the order taken.
    pub fn lights(&self) -> Vec<Segment> {
        let mut v = Segment::SQUARE.to_vec();
        if self.ring {
            v.push(Segment::Ring);
        }
        v
    }

    /// The levels that light `light` alone (or everything, for [`SetLight::AllOn`]).
    pub fn levels(&self, light: SetLight) -> SegmentLevels {
        match light {
            SetLight::Segment(s) => SegmentLevels::only(s, self.level),
            SetLight::AllOn => {
                let l = self.all_on_level;
                SegmentLevels::new(l, l, l, l, l)
            }
        }
    }
}

/// The frames of a strobed run in order, as luma planes, each with its pattern's light.
pub type StrobedFrames = Vec<(SetLight, Vec<f32>)>;

/// The frames of one position, as linear luma planes.
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefSet {
    pub width: usize,
    pub height: usize,
    pub images: Vec<(SetLight, Vec<f32>)>,
    /// Frames the camera delivered for this set: the wait for rest, the settling, the set.
    pub frames_used: u32,
    /// Frames of the set itself (settling and directional frames, without the wait).
    pub frames_in_set: u32,
}

impl ReliefSet {
    pub fn image(&self, light: SetLight) -> Option<&[f32]> {
        self.images
            .iter()
            .find(|(l, _)| *l == light)
            .map(|(_, v)| v.as_slice())
    }
}

/// Stop and go: waits (all-on light) until the still detector says the scanner rests, then takes
/// each light of the set on its own; fails if the scanner moved meanwhile. The light is left
/// all-on. The camera must be streaming.
pub fn capture_at_rest(
    camera: &mut dyn Camera,
    light: &mut dyn LightController,
    options: &CaptureOptions,
) -> Result<ReliefSet, ReliefCaptureError> {
    let mut capture = SetCapture::at_rest(options, options.levels(SetLight::AllOn), false);
    stepper::drive(&mut capture, camera, light, options.frame_timeout)?;
    capture.into_set()
}

/// Per-light calibration: the white target under each light (flat field) and where the light is.
#[derive(Debug, Clone, PartialEq)]
pub struct LightCalibration {
    pub segment: Segment,
    pub flat: FlatField,
    /// Equivalent point source in frame pixels (z towards the camera).
    pub source: [f64; 3],
}

impl LightCalibration {
    /// The lights a calibration profile's directional step stored (empty: it has none).
    pub fn from_profile(profile: &crate::calibration::CalibrationProfile) -> Vec<LightCalibration> {
        profile
            .directional
            .iter()
            .map(|l| LightCalibration {
                segment: l.segment,
                flat: l.flat.clone(),
                source: l.source,
            })
            .collect()
    }
}

/// A relief capture calibrated by a profile's directional step: its lights, and the options the
/// sets must be taken with for its flat fields to hold (each light alone at the stored level,
/// the ring if it was calibrated). The camera's features are put back as the profile recorded
/// them; `None` when the profile has no such step.
pub fn profile_capture(
    profile: &crate::calibration::CalibrationProfile,
    camera: &mut dyn Camera,
    base: &CaptureOptions,
) -> Result<Option<(Vec<LightCalibration>, CaptureOptions)>, ReliefCaptureError> {
    use crate::device::camera::FeatureMode;
    let lights = LightCalibration::from_profile(profile);
    let Some(first) = profile.directional.first() else {
        return Ok(None);
    };
    put_back_settings(profile, |f, raw| {
        camera
            .set_feature_mode(f, FeatureMode::Manual)
            .and_then(|_| camera.set_raw(f, raw))
    });
    let options = CaptureOptions {
        level: first.level,
        ring: lights.iter().any(|l| l.segment == Segment::Ring),
        ..base.clone()
    };
    Ok(Some((lights, options)))
}

/// Puts every feature the profile recorded as settable back by its raw value through `set`
/// (manual mode, then the value), as the profile's own apply does: the lights' flat fields
/// scale with shutter and gain, and white balance weighs the channels the luma mixes. What a
/// camera refuses is logged, not fatal (a mode it lacks).
pub fn put_back_settings(
    profile: &crate::calibration::CalibrationProfile,
    mut set: impl FnMut(crate::device::camera::Feature, u32) -> Result<(), CameraError>,
) {
    for (name, v) in &profile.settings {
        let (Some(f), Some(raw)) = (crate::device::camera::Feature::from_name(name), v.raw) else {
            continue;
        };
        if !v.settable {
            continue;
        }
        if let Err(e) = set(f, raw) {
            tracing::warn!("{name}: not put back as calibrated: {e}");
        }
    }
}

/// The relief of one set: albedo (relative to the white target), normals, heights (pixels).
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefMaps {
    pub width: usize,
    pub height: usize,
    pub albedo: Vec<f32>,
    pub normals: Vec<[f32; 3]>,
    pub heights: Vec<f32>,
}

/// Photometric stereo and Frankot-Chellappa over a set's directional images, each flat-fielded
/// with its light's white frame. Lights without calibration are left out.
pub fn solve_set(
    set: &ReliefSet,
    calibration: &[LightCalibration],
) -> Result<ReliefMaps, ReliefCaptureError> {
    solve_with(set, calibration, true)
}

/// [`solve_set`]; `even`: divide each image by its light's flat field first (else they are).
fn solve_with(
    set: &ReliefSet,
    calibration: &[LightCalibration],
    even: bool,
) -> Result<ReliefMaps, ReliefCaptureError> {
    let mut corrected = Vec::new();
    let mut dirs = Vec::new();
    for c in calibration {
        let Some(img) = set.image(SetLight::Segment(c.segment)) else {
            continue;
        };
        let mut img = img.to_vec();
        if even {
            c.flat.apply(&mut img, 1.0)?;
        }
        corrected.push(img);
        dirs.push(LightDir::Point(c.source));
    }
    let obs: Vec<Observation> = corrected
        .iter()
        .zip(&dirs)
        .map(|(image, &light)| Observation { image, light })
        .collect();
    let ps = photometric_stereo(set.width, set.height, &obs, &PsOptions::default())?;
    let (p, q) = gradients_from_normals(&ps.normals, 4.0);
    let heights = frankot_chellappa(&p, &q, set.width, set.height)?;
    Ok(ReliefMaps {
        width: set.width,
        height: set.height,
        albedo: ps.albedo,
        normals: ps.normals,
        heights,
    })
}

/// Writes `albedo.png`, `height.png` (16-bit, the scale in `relief.toml`), `normals.png` (16-bit
/// RGB) and `shaded.png` into `dir`, each with px/mm.
pub fn export_maps(
    maps: &ReliefMaps,
    dir: &Path,
    px_per_mm: f64,
) -> Result<(), ReliefCaptureError> {
    export_maps_as(maps, dir, px_per_mm, "")
}

/// The files [`export_maps`] writes, in its order (a prefix before each with [`export_maps_as`]).
pub const MAP_FILES: [&str; 5] = [
    "albedo.png",
    "height.png",
    "normals.png",
    "shaded.png",
    "relief.toml",
];

/// [`export_maps`] with every file name prefixed (`mosaic-`: a strobed run's maps over its canvas).
pub fn export_maps_as(
    maps: &ReliefMaps,
    dir: &Path,
    px_per_mm: f64,
    prefix: &str,
) -> Result<(), ReliefCaptureError> {
    use crate::output::relief::save_png16;
    use crate::relief::view;
    let (w, h) = (maps.width as u32, maps.height as u32);
    let scale = Some(px_per_mm);
    let albedo: Vec<u16> = maps
        .albedo
        .iter()
        .map(|&a| (a.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16)
        .collect();
    save_png16(
        &dir.join(format!("{prefix}albedo.png")),
        w,
        h,
        1,
        &albedo,
        scale,
    )?;
    let (hs, offset, step) = view::to_u16(&maps.heights);
    save_png16(
        &dir.join(format!("{prefix}height.png")),
        w,
        h,
        1,
        &hs,
        scale,
    )?;
    save_png16(
        &dir.join(format!("{prefix}normals.png")),
        w,
        h,
        3,
        &view::normals_rgb16(&maps.normals),
        scale,
    )?;
    let shaded: Vec<u16> = view::shaded(&maps.normals)
        .iter()
        .map(|&v| (v * 65535.0 + 0.5) as u16)
        .collect();
    save_png16(
        &dir.join(format!("{prefix}shaded.png")),
        w,
        h,
        1,
        &shaded,
        scale,
    )?;
    let meta = format!(
        "# heights: h_px = offset_px + step_px * sample ({prefix}height.png); mm = px / px_per_mm\n\
         px_per_mm = {px_per_mm}\nheight_offset_px = {offset}\nheight_step_px = {step}\n\
         height_offset_mm = {}\nheight_step_mm = {}\n",
        offset / px_per_mm,
        step / px_per_mm
    );
    crate::fsio::write_atomic(&dir.join(format!("{prefix}relief.toml")), meta.as_bytes())
        .map_err(crate::output::OutputError::from)?;
    Ok(())
}

/// The strobe cycle of a moving capture: all-on before each directional light, so that every
/// directional frame sits between two registered all-on frames.
pub fn strobe_patterns(options: &CaptureOptions) -> Vec<(SetLight, SegmentLevels)> {
    let mut v = Vec::new();
    for s in options
        .lights()
        .into_iter()
        .take(firmware_protocol::MAX_PATTERNS / 2)
    {
        v.push((SetLight::AllOn, options.levels(SetLight::AllOn)));
        v.push((SetLight::Segment(s), options.levels(SetLight::Segment(s))));
    }
    v
}

/// A strobed run: arms the strobe with [`strobe_patterns`] and takes `frames` frames, frame `k`
/// lit by pattern `k` of the cycle (the camera's exposure steps the strobe). Disarms the strobe.
pub fn capture_strobed(
    camera: &mut dyn Camera,
    light: &mut dyn LightController,
    options: &CaptureOptions,
    frames: usize,
) -> Result<Vec<(SetLight, Vec<f32>)>, ReliefCaptureError> {
    let timeout = options.frame_timeout;
    capture_strobed_from(|| camera.next_frame(timeout), light, options, frames)
}

/// [`capture_strobed`] from any frame source (the console's camera handle). `next` is first
/// called once the strobe is armed, and its first frame must have been exposed after that (the
/// console stops the stream before arming, drops what was queued and starts it again in that
/// first call: a camera's first exposure after a start is the strobe's first step).
pub fn capture_strobed_from(
    mut next: impl FnMut() -> Result<crate::imaging::Frame, CameraError>,
    light: &mut dyn LightController,
    options: &CaptureOptions,
    frames: usize,
) -> Result<Vec<(SetLight, Vec<f32>)>, ReliefCaptureError> {
    let cycle = strobe_patterns(options);
    let levels: Vec<SegmentLevels> = cycle.iter().map(|c| c.1).collect();
    light.strobe(&levels)?;
    let mut dm = luma_demosaicer();
    let mut out = Vec::with_capacity(frames);
    let result = (|| {
        for k in 0..frames {
            let f = next()?;
            out.push((cycle[k % cycle.len()].0, frame_luma(&f, &mut dm)?));
        }
        Ok::<_, ReliefCaptureError>(())
    })();
    light.strobe_stop()?;
    result?;
    Ok(out)
}

/// Per-direction mosaics of a strobed run: all-on frames registered frame to frame by phase
/// correlation (translation), each directional frame placed half way between its two all-on
/// neighbours, every frame pasted (bilinear, averaged where frames overlap) onto its light's
/// canvas. Returns the canvas size, the lights, the mosaics (0 where no frame reached) and the
/// offset of each frame's origin on the canvas.
pub fn strobed_mosaics(
    frames: &[(SetLight, Vec<f32>)],
    width: usize,
    height: usize,
) -> Result<StrobedMosaics, ReliefCaptureError> {
    let all_on: Vec<usize> = (0..frames.len())
        .filter(|&i| frames[i].0 == SetLight::AllOn)
        .collect();
    if all_on.len() < 2 {
        return Err(ReliefCaptureError::Strobe {
            message: "a strobed run needs two all-on frames at least".into(),
        });
    }
    // Frame origins in the first all-on frame's coordinates.
    let mut pos = vec![None; frames.len()];
    pos[all_on[0]] = Some((0.0f64, 0.0f64));
    for pair in all_on.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let s = phase_correlate(&frames[a].1, &frames[b].1, width, height)?;
        let pa = pos[a].unwrap_or((0.0, 0.0));
        // Content moved by (dx, dy) in the frame: the scanner moved by the opposite.
        let pb = (pa.0 - s.dx, pa.1 - s.dy);
        pos[b] = Some(pb);
        for (i, p) in pos.iter_mut().enumerate().take(b).skip(a + 1) {
            let f = (i - a) as f64 / (b - a) as f64;
            *p = Some((pa.0 + f * (pb.0 - pa.0), pa.1 + f * (pb.1 - pa.1)));
        }
    }
    let placed: Vec<(usize, (f64, f64))> = pos
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| (i, p)))
        .collect();
    let (minx, miny) = placed.iter().fold((f64::MAX, f64::MAX), |(a, b), (_, p)| {
        (a.min(p.0), b.min(p.1))
    });
    let (maxx, maxy) = placed.iter().fold((f64::MIN, f64::MIN), |(a, b), (_, p)| {
        (a.max(p.0), b.max(p.1))
    });
    let cw = (maxx - minx).ceil() as usize + width;
    let ch = (maxy - miny).ceil() as usize + height;
    let mut lights: Vec<SetLight> = Vec::new();
    for (l, _) in frames {
        if !lights.contains(l) {
            lights.push(*l);
        }
    }
    let mut sum = vec![vec![0.0f32; cw * ch]; lights.len()];
    let mut wsum = vec![vec![0.0f32; cw * ch]; lights.len()];
    let mut offsets = Vec::new();
    for &(i, p) in &placed {
        let k = lights.iter().position(|l| *l == frames[i].0).unwrap_or(0);
        let (ox, oy) = (p.0 - minx, p.1 - miny);
        offsets.push((i, (ox, oy)));
        let img = &frames[i].1;
        // Canvas pixel (X, Y) is frame pixel (X - ox, Y - oy).
        let (x0, y0) = (ox.ceil() as usize, oy.ceil() as usize);
        for y in y0..(y0 + height).min(ch) {
            let fy = y as f64 - oy;
            if fy < 0.0 || fy > (height - 1) as f64 {
                continue;
            }
            for x in x0..(x0 + width).min(cw) {
                let fx = x as f64 - ox;
                if fx < 0.0 || fx > (width - 1) as f64 {
                    continue;
                }
                let (ix, iy) = (fx.floor() as usize, fy.floor() as usize);
                let (ax, ay) = ((fx - ix as f64) as f32, (fy - iy as f64) as f32);
                let (jx, jy) = ((ix + 1).min(width - 1), (iy + 1).min(height - 1));
                let v = (1.0 - ax) * (1.0 - ay) * img[iy * width + ix]
                    + ax * (1.0 - ay) * img[iy * width + jx]
                    + (1.0 - ax) * ay * img[jy * width + ix]
                    + ax * ay * img[jy * width + jx];
                sum[k][y * cw + x] += v;
                wsum[k][y * cw + x] += 1.0;
            }
        }
    }
    let mosaics = sum
        .into_iter()
        .zip(wsum)
        .map(|(s, w)| {
            s.iter()
                .zip(&w)
                .map(|(&a, &b)| if b > 0.0 { a / b } else { 0.0 })
                .collect()
        })
        .collect();
    Ok(StrobedMosaics {
        width: cw,
        height: ch,
        lights,
        mosaics,
        offsets,
    })
}

/// A set from a strobed run: the per-direction mosaics ([`strobed_mosaics`], returned too)
/// over the frame-sized window of the run's first frame (the flat fields are per frame pixel),
/// so that [`solve_set`] takes it as a set at rest. `frames` as taken, each with its pattern's
/// light.
pub fn strobed_set(
    frames: &[(SetLight, Vec<f32>)],
    width: usize,
    height: usize,
) -> Result<(ReliefSet, StrobedMosaics), ReliefCaptureError> {
    let m = strobed_mosaics(frames, width, height)?;
    let (ox, oy) = m.offsets.first().map(|o| o.1).unwrap_or((0.0, 0.0));
    let (x0, y0) = (ox.round() as usize, oy.round() as usize);
    let images = m
        .lights
        .iter()
        .zip(&m.mosaics)
        .map(|(l, mos)| {
            let mut img = vec![0.0f32; width * height];
            for y in 0..height.min(m.height.saturating_sub(y0)) {
                let src = &mos[(y + y0) * m.width + x0..];
                let n = width.min(m.width.saturating_sub(x0));
                img[y * width..y * width + n].copy_from_slice(&src[..n]);
            }
            (*l, img)
        })
        .collect();
    let n = frames.len() as u32;
    let set = ReliefSet {
        width,
        height,
        images,
        frames_used: n,
        frames_in_set: n,
    };
    Ok((set, m))
}

/// The relief of a strobed run, over its first frame's window and over its whole canvas: each
/// directional frame evened by its light's flat field before it is pasted (a pixel is seen by
/// frames at different places, each through its own part of the field), and each light placed
/// where the head was on average while that light's frames were taken. Returns the window's
/// maps, the per-light mosaics of the raw frames (for the files) and the canvas's maps (the
/// albedo, normal and height mosaics; 0 albedo and flat where no frame reached).
pub fn strobed_relief(
    frames: &[(SetLight, Vec<f32>)],
    width: usize,
    height: usize,
    calibration: &[LightCalibration],
) -> Result<(ReliefMaps, StrobedMosaics, ReliefMaps), ReliefCaptureError> {
    let mut evened = frames.to_vec();
    for (light, img) in &mut evened {
        if let SetLight::Segment(s) = light {
            if let Some(c) = calibration.iter().find(|c| c.segment == *s) {
                c.flat.apply(img, 1.0)?;
            }
        }
    }
    let (set, m) = strobed_set(&evened, width, height)?;
    // Each light where the head was on average over its frames, relative to `origin` (canvas).
    let placed = |origin: (f64, f64)| -> Vec<LightCalibration> {
        calibration
            .iter()
            .map(|c| {
                let mine: Vec<(f64, f64)> = m
                    .offsets
                    .iter()
                    .filter(|(i, _)| frames[*i].0 == SetLight::Segment(c.segment))
                    .map(|(_, o)| *o)
                    .collect();
                let n = mine.len().max(1) as f64;
                let (sx, sy) = mine.iter().fold((0.0, 0.0), |(a, b), o| (a + o.0, b + o.1));
                let (dx, dy) = if mine.is_empty() {
                    (0.0, 0.0)
                } else {
                    (sx / n - origin.0, sy / n - origin.1)
                };
                LightCalibration {
                    segment: c.segment,
                    flat: c.flat.clone(),
                    source: [c.source[0] + dx, c.source[1] + dy, c.source[2]],
                }
            })
            .collect()
    };
    let first = m.offsets.first().map(|o| o.1).unwrap_or((0.0, 0.0));
    let window = solve_with(&set, &placed((first.0.round(), first.1.round())), false)?;
    let canvas_set = ReliefSet {
        width: m.width,
        height: m.height,
        images: m
            .lights
            .iter()
            .copied()
            .zip(m.mosaics.iter().cloned())
            .filter(|(l, _)| *l != SetLight::AllOn)
            .collect(),
        frames_used: set.frames_used,
        frames_in_set: set.frames_in_set,
    };
    let canvas = solve_with(&canvas_set, &placed((0.0, 0.0)), false)?;
    // The files show what the camera saw: the raw frames' mosaics.
    let raw = strobed_mosaics(frames, width, height)?;
    Ok((window, raw, canvas))
}

/// The files a strobed run adds to the maps: each light's mosaic ([`mosaic_file`]) and the
/// maps over its canvas (`mosaic-albedo.png`, `mosaic-height.png`, `mosaic-normals.png`,
/// `mosaic-shaded.png`, `mosaic-relief.toml`). Every light there may be, for the checks made
/// before a capture.
pub fn strobed_files() -> Vec<String> {
    let mut v: Vec<String> = Segment::ALL
        .map(SetLight::Segment)
        .into_iter()
        .chain([SetLight::AllOn])
        .map(mosaic_file)
        .collect();
    for f in MAP_FILES {
        v.push(format!("mosaic-{f}"));
    }
    v
}

/// Writes what a strobed run adds to the maps into `dir` ([`strobed_files`]); the mosaics'
/// paths.
pub fn export_strobed(
    mosaics: &StrobedMosaics,
    canvas: &ReliefMaps,
    dir: &Path,
    px_per_mm: f64,
) -> Result<Vec<std::path::PathBuf>, ReliefCaptureError> {
    let written = export_mosaics(mosaics, dir, px_per_mm)?;
    export_maps_as(canvas, dir, px_per_mm, "mosaic-")?;
    Ok(written)
}

/// The file a strobed run's mosaic under `light` is written to.
pub fn mosaic_file(light: SetLight) -> String {
    match light {
        SetLight::Segment(s) => format!("mosaic-{}.png", s.name()),
        SetLight::AllOn => "mosaic-all-on.png".into(),
    }
}

/// Writes each light's mosaic of a strobed run ([`mosaic_file`]) into `dir` as a 16-bit PNG
/// with px/mm (linear: 65535 is 256 DN of the luma; 0 where no frame reached); the paths.
pub fn export_mosaics(
    m: &StrobedMosaics,
    dir: &Path,
    px_per_mm: f64,
) -> Result<Vec<std::path::PathBuf>, ReliefCaptureError> {
    let mut written = Vec::new();
    for (light, mosaic) in m.lights.iter().zip(&m.mosaics) {
        let samples: Vec<u16> = mosaic
            .iter()
            .map(|&v| (v * 256.0).round().clamp(0.0, 65535.0) as u16)
            .collect();
        let path = dir.join(mosaic_file(*light));
        crate::output::relief::save_png16(
            &path,
            m.width as u32,
            m.height as u32,
            1,
            &samples,
            Some(px_per_mm),
        )?;
        written.push(path);
    }
    Ok(written)
}

/// See [`strobed_mosaics`].
#[derive(Debug, Clone, PartialEq)]
pub struct StrobedMosaics {
    pub width: usize,
    pub height: usize,
    pub lights: Vec<SetLight>,
    pub mosaics: Vec<Vec<f32>>,
    /// (frame index, origin on the canvas).
    pub offsets: Vec<(usize, (f64, f64))>,
}

/// The simulated scanner for relief work: an FO323C over a relief sheet, its light controller's
/// trigger input wired to the camera's exposure ([`strobed_lights`](crate::device::camera::mock::strobed_lights)),
/// and a white target that can be put under the head in the sheet's place.
pub struct MockReliefRig {
    pub control: crate::device::camera::mock::MockControl,
    pub light: crate::device::light::MockLightController,
    pub sheet: std::sync::Arc<crate::sim::relief::ReliefSurface>,
    pub white: std::sync::Arc<crate::sim::relief::ReliefSurface>,
    seed: u64,
}

impl MockReliefRig {
    /// A sheet of `width` x `height` px; the camera at its centre, streaming, shutter 1.5 ms (a
    /// lone segment at full level stays in the sensor's linear range).
    pub fn new(width: u32, height: u32, seed: u64) -> Result<MockReliefRig, ReliefCaptureError> {
        use crate::device::camera::mock::MockSpec;
        use crate::device::camera::Feature;
        use crate::sim::relief::ReliefSurface;
        use std::sync::Arc;
        let sheet = Arc::new(ReliefSurface::paper_sheet(width, height, seed));
        let n = width as usize * height as usize;
        let white = Arc::new(
            ReliefSurface::from_heights(width, height, vec![0.0; n], vec![WHITE_ALBEDO; n])
                .map_err(|e| ReliefCaptureError::Strobe {
                    message: e.to_string(),
                })?,
        );
        let light = crate::device::light::MockLightController::default();
        let control = crate::device::camera::mock::MockControl::new(MockSpec::fo323c());
        let rig = MockReliefRig {
            control,
            light,
            sheet,
            white,
            seed,
        };
        rig.show(false);
        let (cx, cy) = rig.sheet.world_centre();
        rig.control
            .set_pose(crate::geometry::Pose::new(cx, cy, 0.0));
        let mut cam = rig.control.camera();
        cam.set_absolute(Feature::Shutter, 0.0015)?;
        Ok(rig)
    }

    /// Puts the white target (`true`) or the sheet under the head.
    pub fn show(&self, white: bool) {
        use crate::device::camera::mock::{relief_renderer, strobed_lights};
        use crate::sim::relief::ReliefRenderer;
        let surface = if white {
            self.white.clone()
        } else {
            self.sheet.clone()
        };
        let r = ReliefRenderer::new(
            surface,
            crate::sim::CameraModel::fo323c(),
            crate::sim::SensorModel::default(),
            self.seed,
        );
        self.control
            .set_renderer(relief_renderer(r, strobed_lights(self.light.device())));
    }
}

/// Reflectance of the simulated white target.
pub const WHITE_ALBEDO: f32 = 0.9;

/// Flat fields of each light from `frames` frames of the white target per light (the scanner at
/// rest on it), light positions fitted from them ([`crate::relief::fit_light_sources`], divided
/// by the lights' mean field so that what all share, the vignetting, drops out) or, with
/// `nominal`, taken from the light head's drawing.
pub fn calibrate_lights(
    camera: &mut dyn Camera,
    light: &mut dyn LightController,
    options: &CaptureOptions,
    frames: usize,
    nominal: Option<[[f64; 3]; 5]>,
) -> Result<Vec<LightCalibration>, ReliefCaptureError> {
    let mut capture = SetCapture::white(options, frames);
    stepper::drive(&mut capture, camera, light, options.frame_timeout)?;
    capture.into_white(nominal)
}
