//! IIDC (DCAM) FireWire cameras through libdc1394, over the thin FFI in [`ffi`]. Bus loss (the
//! FireWire bus jams when a lamp is switched off, thesis sec. 5.2.1) is answered with a bus reset.

pub mod ffi;
mod format7;

use std::ffi::CStr;
use std::ptr;
use std::time::{Duration, Instant};

use crate::imaging::frame::{BayerPattern, Frame};

use super::super::error::{CameraError, Operation};
use super::super::feature::{AbsoluteRange, Feature, FeatureInfo, FeatureMode, FeatureModes, Unit};
use super::super::modes::{Roi, RoiLimits, TriggerCaps, TriggerSetting};
use super::super::open::CameraSpec;
use super::super::traits::{Camera, CameraIdentity, VideoMode};
use super::iidc_map as map;

/// Cameras that send their Bayer mosaic as MONO8, with the pattern their sensor has.
const RAW_BAYER_MODELS: [(&str, BayerPattern); 1] = [("FO323C", BayerPattern::Rggb)];

/// DMA ring buffers for capture.
const DMA_BUFFERS: u32 = 8;

fn error_text(code: ffi::dc1394error_t) -> String {
    // SAFETY: dc1394_error_get_string returns a static string for every code.
    let s = unsafe { ffi::dc1394_error_get_string(code) };
    if s.is_null() {
        format!("dc1394 error {code}")
    } else {
        // SAFETY: non-null, NUL-terminated static string.
        format!(
            "{} ({code})",
            unsafe { CStr::from_ptr(s) }.to_string_lossy()
        )
    }
}

/// The libdc1394 context.
struct Bus(*mut ffi::dc1394_t);

impl Bus {
    /// `None` when libdc1394 finds no FireWire stack (no `/dev/fw*`): no cameras, not an error.
    fn new() -> Option<Bus> {
        // SAFETY: plain constructor; a null result means the library could not initialise.
        let d = unsafe { ffi::dc1394_new() };
        (!d.is_null()).then_some(Bus(d))
    }
}

impl Drop for Bus {
    fn drop(&mut self) {
        // SAFETY: created by dc1394_new and freed once.
        unsafe { ffi::dc1394_free(self.0) }
    }
}

/// GUIDs of the IIDC cameras on the bus; an empty list when there is no bus or no camera.
pub fn enumerate_guids() -> Result<Vec<u64>, CameraError> {
    let Some(bus) = Bus::new() else {
        tracing::debug!("libdc1394 found no FireWire stack");
        return Ok(Vec::new());
    };
    let mut list: *mut ffi::dc1394camera_list_t = ptr::null_mut();
    // SAFETY: bus is valid; list is an out pointer freed below.
    let err = unsafe { ffi::dc1394_camera_enumerate(bus.0, &mut list) };
    if err != ffi::DC1394_SUCCESS || list.is_null() {
        // Without FireWire hardware the enumeration fails rather than returning nothing.
        tracing::debug!("IIDC enumeration: {}", error_text(err));
        return Ok(Vec::new());
    }
    // SAFETY: list is valid with `num` ids until freed.
    let guids = unsafe {
        let l = &*list;
        let ids = if l.num == 0 || l.ids.is_null() {
            Vec::new()
        } else {
            std::slice::from_raw_parts(l.ids, l.num as usize)
                .iter()
                .map(|id| id.guid)
                .collect()
        };
        ffi::dc1394_camera_free_list(list);
        ids
    };
    Ok(guids)
}

/// The cameras on the bus as specs with a description.
pub fn enumerate() -> Result<Vec<(CameraSpec, String)>, CameraError> {
    Ok(enumerate_guids()?
        .into_iter()
        .map(|g| {
            (
                CameraSpec::Iidc {
                    guid: format!("{g:016x}"),
                },
                "IIDC camera".to_string(),
            )
        })
        .collect())
}

/// An IIDC camera.
pub struct IidcCamera {
    // Field order matters: the camera is freed before the bus it lives on.
    camera: *mut ffi::dc1394camera_t,
    bus: Bus,
    id: String,
    bayer: Option<BayerPattern>,
    capturing: bool,
    first_timestamp_us: Option<u64>,
    /// Frame rate of the running stream, to number frames from their timestamps.
    fps: f64,
}

impl IidcCamera {
    /// Opens the camera with this GUID (hex), or the first on the bus when `guid` is empty.
    pub fn open(guid: &str) -> Result<Self, CameraError> {
        let label = format!("iidc:{guid}");
        let wanted = if guid.is_empty() {
            None
        } else {
            Some(
                u64::from_str_radix(guid.trim_start_matches("0x"), 16).map_err(|e| {
                    CameraError::NotConnected {
                        device: label.clone(),
                        reason: format!("bad GUID: {e}"),
                    }
                })?,
            )
        };
        let guids = enumerate_guids()?;
        let guid = match wanted {
            Some(g) if guids.contains(&g) => g,
            None if !guids.is_empty() => guids[0],
            _ => {
                return Err(CameraError::NotConnected {
                    device: label,
                    reason: format!("not on the bus ({} IIDC cameras found)", guids.len()),
                })
            }
        };
        let bus = Bus::new().ok_or_else(|| CameraError::lost(&label, "FireWire stack vanished"))?;
        // SAFETY: valid bus; a null camera means the open failed.
        let camera = unsafe { ffi::dc1394_camera_new(bus.0, guid) };
        if camera.is_null() {
            return Err(CameraError::device(
                &label,
                Operation::Open,
                "dc1394_camera_new failed",
            ));
        }
        let mut cam = IidcCamera {
            camera,
            bus,
            id: format!("{guid:016x}"),
            bayer: None,
            capturing: false,
            first_timestamp_us: None,
            fps: 30.0,
        };
        let model = cam.strings().1;
        cam.bayer = RAW_BAYER_MODELS
            .iter()
            .find(|(m, _)| model.contains(m))
            .map(|(_, p)| *p);
        Ok(cam)
    }

    fn strings(&self) -> (String, String) {
        // SAFETY: camera is valid; vendor/model are NUL-terminated strings owned by libdc1394.
        unsafe {
            let c = &*self.camera;
            let s = |p: *mut std::os::raw::c_char| {
                if p.is_null() {
                    String::new()
                } else {
                    CStr::from_ptr(p).to_string_lossy().into_owned()
                }
            };
            (s(c.vendor), s(c.model))
        }
    }

    fn check(&self, op: Operation, err: ffi::dc1394error_t) -> Result<(), CameraError> {
        if err == ffi::DC1394_SUCCESS {
            Ok(())
        } else {
            Err(CameraError::device(&self.id, op, error_text(err)))
        }
    }

    fn fop(feature: Feature) -> Operation {
        Operation::Feature(feature)
    }
}

impl Drop for IidcCamera {
    fn drop(&mut self) {
        let _ = self.stop();
        // SAFETY: camera created by dc1394_camera_new, freed once, before the bus (field order).
        unsafe { ffi::dc1394_camera_free(self.camera) };
        let _ = &self.bus;
    }
}

impl Camera for IidcCamera {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        let (vendor, model) = self.strings();
        Ok(CameraIdentity {
            backend: "iidc".into(),
            id: self.id.clone(),
            vendor,
            model,
            serial: self.id.clone(),
        })
    }

    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        let mut modes = ffi::dc1394video_modes_t {
            num: 0,
            modes: [0; 32],
        };
        // SAFETY: valid camera, out struct sized as in the header.
        let err = unsafe { ffi::dc1394_video_get_supported_modes(self.camera, &mut modes) };
        self.check(Operation::Modes, err)?;
        let mut out = Vec::new();
        for &m in &modes.modes[..(modes.num as usize).min(32)] {
            if format7::is_format7(m) {
                out.extend(self.format7_mode(m)?);
                continue;
            }
            let Some((w, h, coding)) = map::fixed_mode(m) else {
                continue;
            };
            let Some(format) = map::pixel_format(coding, self.bayer) else {
                continue;
            };
            let mut rates = ffi::dc1394framerates_t {
                num: 0,
                framerates: [0; 8],
            };
            // SAFETY: as above.
            let err =
                unsafe { ffi::dc1394_video_get_supported_framerates(self.camera, m, &mut rates) };
            let frame_rates = if err == ffi::DC1394_SUCCESS {
                rates.framerates[..(rates.num as usize).min(8)]
                    .iter()
                    .filter_map(|&r| map::framerate_fps(r))
                    .collect()
            } else {
                Vec::new()
            };
            out.push(VideoMode {
                width: w,
                height: h,
                format,
                frame_rates,
            });
        }
        Ok(out)
    }

    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        // A Format7 mode is listed at its largest image: select it with the whole sensor.
        for m in ffi::DC1394_VIDEO_MODE_FORMAT7_MIN..=ffi::DC1394_VIDEO_MODE_FORMAT7_MAX {
            if let Ok(Some(f7)) = self.format7_mode(m) {
                if f7.width == mode.width && f7.height == mode.height && f7.format == mode.format {
                    // SAFETY: valid camera; plain enum argument.
                    let err = unsafe { ffi::dc1394_video_set_mode(self.camera, m) };
                    self.check(Operation::SetMode, err)?;
                    return self.iidc_set_roi(Roi::full(mode.width, mode.height));
                }
            }
        }
        let id = (map::VIDEO_MODE_MIN..map::VIDEO_MODE_FORMAT7_0)
            .find(|&m| {
                map::fixed_mode(m).is_some_and(|(w, h, c)| {
                    w == mode.width
                        && h == mode.height
                        && map::pixel_format(c, self.bayer) == Some(mode.format)
                })
            })
            .ok_or_else(|| CameraError::not_supported(&self.id, format!("video mode {mode}")))?;
        // SAFETY: valid camera; plain enum arguments.
        let err = unsafe { ffi::dc1394_video_set_mode(self.camera, id) };
        self.check(Operation::SetMode, err)?;
        if let Some(fps) = frame_rate {
            let r = map::framerate_id(fps)
                .ok_or_else(|| CameraError::not_supported(&self.id, format!("frame rate {fps}")))?;
            // SAFETY: as above.
            let err = unsafe { ffi::dc1394_video_set_framerate(self.camera, r) };
            self.check(Operation::SetMode, err)?;
        }
        Ok(())
    }

    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        let mut m = 0u32;
        // SAFETY: valid camera, out u32.
        let err = unsafe { ffi::dc1394_video_get_mode(self.camera, &mut m) };
        self.check(Operation::Modes, err)?;
        if format7::is_format7(m) {
            return self.format7_current(m);
        }
        let (w, h, coding) = map::fixed_mode(m)
            .ok_or_else(|| CameraError::not_supported(&self.id, format!("video mode {m}")))?;
        let format = map::pixel_format(coding, self.bayer).ok_or_else(|| {
            CameraError::not_supported(&self.id, format!("colour coding {coding}"))
        })?;
        let mut r = 0u32;
        // SAFETY: as above.
        let err = unsafe { ffi::dc1394_video_get_framerate(self.camera, &mut r) };
        let frame_rates = if err == ffi::DC1394_SUCCESS {
            map::framerate_fps(r).into_iter().collect()
        } else {
            Vec::new()
        };
        Ok(VideoMode {
            width: w,
            height: h,
            format,
            frame_rates,
        })
    }

    fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        self.iidc_roi_limits()
    }

    fn roi(&mut self) -> Result<Roi, CameraError> {
        self.iidc_roi()
    }

    fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        self.iidc_set_roi(roi)
    }

    fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        self.iidc_trigger_caps()
    }

    fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        self.iidc_trigger()
    }

    fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        self.iidc_set_trigger(setting)
    }

    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        self.iidc_fire_trigger()
    }

    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let f = map::feature_id(feature);
        let op = Self::fop(feature);
        let c = self.camera;
        let (mut present, mut readable, mut abs) = (0u32, 0u32, 0u32);
        let mut modes = ffi::dc1394feature_modes_t {
            num: 0,
            modes: [0; 3],
        };
        let (mut lo, mut hi) = (0u32, 0u32);
        // SAFETY: valid camera; each call writes only its out parameters.
        unsafe {
            self.check(
                op.clone(),
                ffi::dc1394_feature_is_present(c, f, &mut present),
            )?;
            if present == 0 {
                return Ok(FeatureInfo::ABSENT);
            }
            self.check(
                op.clone(),
                ffi::dc1394_feature_is_readable(c, f, &mut readable),
            )?;
            self.check(op.clone(), ffi::dc1394_feature_get_modes(c, f, &mut modes))?;
            self.check(
                op.clone(),
                ffi::dc1394_feature_get_boundaries(c, f, &mut lo, &mut hi),
            )?;
            let _ = ffi::dc1394_feature_has_absolute_control(c, f, &mut abs);
        }
        let offered: Vec<FeatureMode> = modes.modes[..(modes.num as usize).min(3)]
            .iter()
            .filter_map(|&m| map::feature_mode_from_id(m))
            .collect();
        let absolute = if abs != 0 {
            let (mut amin, mut amax) = (0f32, 0f32);
            // SAFETY: as above.
            let err =
                unsafe { ffi::dc1394_feature_get_absolute_boundaries(c, f, &mut amin, &mut amax) };
            let unit = match feature {
                Feature::Shutter => Unit::Seconds,
                Feature::Gain | Feature::AutoExposure => Unit::Decibels,
                Feature::FrameRate => Unit::FramesPerSecond,
                Feature::Temperature => Unit::Celsius,
                Feature::Hue => Unit::Degrees,
                Feature::Saturation | Feature::Brightness => Unit::Percent,
                Feature::Iris => Unit::FNumber,
                Feature::Focus => Unit::Metres,
                _ => Unit::Ratio,
            };
            (err == ffi::DC1394_SUCCESS).then_some(AbsoluteRange {
                min: amin as f64,
                max: amax as f64,
                unit,
            })
        } else {
            None
        };
        Ok(FeatureInfo {
            present: true,
            readable: readable != 0,
            modes: FeatureModes {
                manual: offered.contains(&FeatureMode::Manual),
                auto: offered.contains(&FeatureMode::Auto),
                one_push: offered.contains(&FeatureMode::OnePush),
            },
            raw_min: lo,
            raw_max: hi,
            absolute,
        })
    }

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        let op = Self::fop(feature);
        match feature {
            Feature::WhiteBalanceUB | Feature::WhiteBalanceVR => {
                let (mut ub, mut vr) = (0u32, 0u32);
                // SAFETY: valid camera, out u32s.
                let err = unsafe {
                    ffi::dc1394_feature_whitebalance_get_value(self.camera, &mut ub, &mut vr)
                };
                self.check(op, err)?;
                Ok(if feature == Feature::WhiteBalanceUB {
                    ub
                } else {
                    vr
                })
            }
            _ => {
                let mut v = 0u32;
                // SAFETY: as above.
                let err = unsafe {
                    ffi::dc1394_feature_get_value(self.camera, map::feature_id(feature), &mut v)
                };
                self.check(op, err)?;
                Ok(v)
            }
        }
    }

    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let op = Self::fop(feature);
        let f = map::feature_id(feature);
        // SAFETY: valid camera; switching absolute control off makes the raw value count.
        let _ =
            unsafe { ffi::dc1394_feature_set_absolute_control(self.camera, f, ffi::DC1394_OFF) };
        match feature {
            Feature::WhiteBalanceUB | Feature::WhiteBalanceVR => {
                // The two values share one register: keep the other one as it is.
                let ub = if feature == Feature::WhiteBalanceUB {
                    raw
                } else {
                    self.get_raw(Feature::WhiteBalanceUB)?
                };
                let vr = if feature == Feature::WhiteBalanceVR {
                    raw
                } else {
                    self.get_raw(Feature::WhiteBalanceVR)?
                };
                // SAFETY: as above.
                let err =
                    unsafe { ffi::dc1394_feature_whitebalance_set_value(self.camera, ub, vr) };
                self.check(op, err)
            }
            _ => {
                // SAFETY: as above.
                let err = unsafe { ffi::dc1394_feature_set_value(self.camera, f, raw) };
                self.check(op, err)
            }
        }
    }

    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let mut v = 0f32;
        // SAFETY: valid camera, out f32.
        let err = unsafe {
            ffi::dc1394_feature_get_absolute_value(self.camera, map::feature_id(feature), &mut v)
        };
        self.check(Self::fop(feature), err)?;
        Ok(v as f64)
    }

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let f = map::feature_id(feature);
        let op = Self::fop(feature);
        // SAFETY: valid camera; plain arguments.
        unsafe {
            self.check(
                op.clone(),
                ffi::dc1394_feature_set_absolute_control(self.camera, f, ffi::DC1394_ON),
            )?;
            self.check(
                op,
                ffi::dc1394_feature_set_absolute_value(self.camera, f, value as f32),
            )
        }
    }

    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        let mut m = 0u32;
        // SAFETY: valid camera, out u32.
        let err =
            unsafe { ffi::dc1394_feature_get_mode(self.camera, map::feature_id(feature), &mut m) };
        self.check(Self::fop(feature), err)?;
        map::feature_mode_from_id(m).ok_or_else(|| {
            CameraError::device(&self.id, Self::fop(feature), format!("unknown mode {m}"))
        })
    }

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        // SAFETY: valid camera; plain arguments.
        let err = unsafe {
            ffi::dc1394_feature_set_mode(
                self.camera,
                map::feature_id(feature),
                map::feature_mode_id(mode),
            )
        };
        self.check(Self::fop(feature), err)
    }

    fn start(&mut self) -> Result<(), CameraError> {
        // SAFETY: valid camera; capture is stopped again in stop() / drop.
        unsafe {
            self.check(
                Operation::Start,
                ffi::dc1394_video_set_iso_speed(self.camera, ffi::DC1394_ISO_SPEED_400),
            )?;
            self.check(
                Operation::Start,
                ffi::dc1394_capture_setup(
                    self.camera,
                    DMA_BUFFERS,
                    ffi::DC1394_CAPTURE_FLAGS_DEFAULT,
                ),
            )?;
            self.capturing = true;
            self.check(
                Operation::Start,
                ffi::dc1394_video_set_transmission(self.camera, ffi::DC1394_ON),
            )?;
        }
        self.first_timestamp_us = None;
        self.fps = self
            .current_mode()
            .ok()
            .and_then(|m| m.frame_rates.first().copied())
            .unwrap_or(30.0);
        Ok(())
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        if !self.capturing {
            return Ok(());
        }
        self.capturing = false;
        // SAFETY: valid camera with capture set up.
        unsafe {
            let a = ffi::dc1394_video_set_transmission(self.camera, ffi::DC1394_OFF);
            let b = ffi::dc1394_capture_stop(self.camera);
            self.check(Operation::Stop, a)?;
            self.check(Operation::Stop, b)
        }
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        if !self.capturing {
            return Err(CameraError::NotConnected {
                device: self.id.clone(),
                reason: "not streaming".into(),
            });
        }
        let deadline = Instant::now() + timeout;
        loop {
            let mut frame: *mut ffi::dc1394video_frame_t = ptr::null_mut();
            // SAFETY: valid camera with capture set up; POLL returns a null frame when none waits.
            let err = unsafe {
                ffi::dc1394_capture_dequeue(
                    self.camera,
                    ffi::DC1394_CAPTURE_POLICY_POLL,
                    &mut frame,
                )
            };
            if err != ffi::DC1394_SUCCESS {
                // A dequeue failure is what a jammed bus looks like.
                return Err(CameraError::lost(&self.id, error_text(err)));
            }
            if frame.is_null() {
                if Instant::now() >= deadline {
                    return Err(CameraError::Timeout {
                        device: self.id.clone(),
                        operation: Operation::Frame,
                        timeout,
                    });
                }
                // libdc1394's POLL has no timeout of its own; a short nap keeps this off the CPU.
                std::thread::sleep(Duration::from_millis(1));
                continue;
            }
            // SAFETY: frame is valid until enqueued; copy out first.
            let (result, seq_frame) = unsafe {
                let f = &*frame;
                let (w, h) = (f.size[0], f.size[1]);
                let stride = f.stride as usize;
                let format = map::pixel_format(f.color_coding, self.bayer);
                let bytes = std::slice::from_raw_parts(f.image, f.image_bytes as usize);
                let out = format.map(|fmt| {
                    let row = fmt.buffer_len(w, 1);
                    let mut data = Vec::with_capacity(fmt.buffer_len(w, h));
                    for y in 0..h as usize {
                        let start = y * stride.max(row);
                        if let Some(r) = bytes.get(start..start + row) {
                            data.extend_from_slice(r);
                        }
                    }
                    (fmt, w, h, data, f.timestamp)
                });
                (out, f.id)
            };
            // SAFETY: returning the dequeued frame to the ring.
            let err = unsafe { ffi::dc1394_capture_enqueue(self.camera, frame) };
            self.check(Operation::Frame, err)?;
            let Some((format, w, h, data, ts)) = result else {
                return Err(CameraError::not_supported(
                    &self.id,
                    "colour coding of this mode",
                ));
            };
            let first = *self.first_timestamp_us.get_or_insert(ts);
            let timestamp = Duration::from_micros(ts.saturating_sub(first));
            // libdc1394 gives ring positions, not frame counts: number frames by their capture
            // time at the stream's frame rate, so a lost frame still shows as a gap.
            let _ = seq_frame;
            let sequence = (timestamp.as_secs_f64() * self.fps).round() as u64;
            return Frame::new(format, w, h, data)
                .map(|f| f.with_meta(sequence, timestamp))
                .map_err(|e| CameraError::Corrupt {
                    device: self.id.clone(),
                    sequence,
                    reason: e.to_string(),
                });
        }
    }

    fn reconnect(&mut self) -> Result<(), CameraError> {
        // The thesis' cure for a jammed bus: a bus reset (what `gscanbus` does).
        let _ = self.stop();
        // SAFETY: valid camera.
        let err = unsafe { ffi::dc1394_reset_bus(self.camera) };
        self.check(Operation::Reconnect, err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enumeration_without_cameras_is_an_empty_list() {
        // This machine has no FireWire camera: the list is empty and nothing fails.
        let guids = enumerate_guids().expect("enumeration does not fail");
        assert!(guids.is_empty(), "unexpected IIDC cameras: {guids:x?}");
        assert!(enumerate().unwrap().is_empty());
    }

    #[test]
    fn opening_without_a_camera_says_so() {
        let err = IidcCamera::open("").err().expect("no camera to open");
        assert_eq!(err.kind(), crate::device::camera::ErrorKind::NotConnected);
        assert!(err.to_string().contains("0 IIDC cameras found"), "{err}");
        let err = IidcCamera::open("zz").err().unwrap();
        assert!(err.to_string().contains("bad GUID"), "{err}");
    }
}
