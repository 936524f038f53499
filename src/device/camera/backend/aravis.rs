//! GenICam cameras (GigE Vision, USB3 Vision) through Aravis. Cameras are opened by address only:
//! Aravis' device discovery broadcasts on every network interface, so it is never used here.
//! Features map to SFNC names with legacy fallbacks ([`super::genicam_map`]).

use std::net::IpAddr;
use std::time::Duration;

use aravis::prelude::*;

use crate::imaging::frame::Frame;

use super::super::error::{CameraError, Operation};
use super::super::feature::{Feature, FeatureInfo, FeatureMode, FeatureModes};
use super::super::modes::{
    Roi, RoiLimits, TriggerCaps, TriggerMode, TriggerSetting, TriggerSource,
};
use super::super::traits::{Camera, CameraIdentity, VideoMode};
use super::genicam_map::{self, GenicamMap};

/// Stream buffers queued with Aravis: enough to ride out a slow consumer for a few frames.
const STREAM_BUFFERS: usize = 8;

/// A GenICam camera opened through Aravis.
pub struct AravisCamera {
    camera: aravis::Camera,
    address: String,
    stream: Option<aravis::Stream>,
    first_timestamp_ns: Option<u64>,
}

fn gerr(address: &str, operation: Operation, e: glib::Error) -> CameraError {
    CameraError::device(address, operation, e.to_string())
}

use aravis::glib;

impl AravisCamera {
    /// Opens the GigE Vision camera at `address` from the local interface that reaches it (the
    /// loopback interface for a loopback address), with no discovery.
    pub fn open_gige(address: &str) -> Result<Self, CameraError> {
        let ip: IpAddr = address.parse().map_err(|e| CameraError::NotConnected {
            device: address.to_string(),
            reason: format!("not an IP address ({e}); open GigE cameras by address"),
        })?;
        if !ip.is_loopback() {
            // Which local interface reaches a remote camera is a routing question; Aravis answers
            // it by probing, which we do not do without an explicit local address.
            return Self::open_gige_from(address, None);
        }
        Self::open_gige_from(address, Some(address))
    }

    /// Opens the camera at `address` through the local interface address `local` (or, without
    /// one, Aravis' own open-by-name, which locates the interface for that address).
    pub fn open_gige_from(address: &str, local: Option<&str>) -> Result<Self, CameraError> {
        let open = Operation::Open;
        let camera = match local {
            Some(local) => {
                let dev = gio::InetAddress::from_string(address).ok_or_else(|| {
                    CameraError::device(address, open.clone(), "bad device address")
                })?;
                let iface = gio::InetAddress::from_string(local).ok_or_else(|| {
                    CameraError::device(address, open.clone(), "bad interface address")
                })?;
                let device = aravis::GvDevice::new(&iface, &dev)
                    .map_err(|e| gerr(address, open.clone(), e))?;
                aravis::Camera::with_device(&device).map_err(|e| gerr(address, open.clone(), e))?
            }
            None => aravis::Camera::new(Some(address)).map_err(|e| gerr(address, open, e))?,
        };
        Ok(AravisCamera {
            camera,
            address: address.to_string(),
            stream: None,
            first_timestamp_ns: None,
        })
    }

    fn op(feature: Feature) -> Operation {
        Operation::Feature(feature)
    }

    fn available(&self, node: &str) -> bool {
        self.camera.is_feature_available(node).unwrap_or(false)
    }

    fn map(&self, feature: Feature) -> Result<GenicamMap, CameraError> {
        genicam_map::genicam_map(feature)
            .ok_or_else(|| CameraError::not_supported(&self.address, format!("feature {feature}")))
    }

    fn select(&self, map: &GenicamMap, feature: Feature) -> Result<(), CameraError> {
        if let Some((selector, entry)) = map.selector {
            self.camera
                .set_string(selector, entry)
                .map_err(|e| gerr(&self.address, Self::op(feature), e))?;
        }
        Ok(())
    }

    /// The first float node and the first integer node this camera has for a feature.
    fn nodes(&self, map: &GenicamMap) -> (Option<&'static str>, Option<&'static str>) {
        let float = map.float_nodes.iter().copied().find(|n| self.available(n));
        let int = map.int_nodes.iter().copied().find(|n| self.available(n));
        (float, int)
    }

    fn fail(&self, feature: Feature, e: glib::Error) -> CameraError {
        gerr(&self.address, Self::op(feature), e)
    }

    /// The GenICam `TriggerSource` entries this camera offers, as brushcam sources.
    fn trigger_sources(&self) -> Result<Vec<TriggerSource>, CameraError> {
        let names = self
            .camera
            .dup_available_trigger_sources()
            .map_err(|e| self.fail(Feature::Trigger, e))?;
        Ok(names
            .iter()
            .filter_map(|n| source_from_genicam(n))
            .collect())
    }
}

/// `Line0` -> line 0, `Software` -> software; other entries (counters, actions) are not used.
fn source_from_genicam(name: &str) -> Option<TriggerSource> {
    if name == "Software" {
        return Some(TriggerSource::Software);
    }
    name.strip_prefix("Line")
        .and_then(|n| n.parse().ok())
        .map(TriggerSource::Line)
}

fn source_to_genicam(source: TriggerSource) -> String {
    match source {
        TriggerSource::Line(n) => format!("Line{n}"),
        TriggerSource::Software => "Software".to_string(),
    }
}

impl Camera for AravisCamera {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        let op = Operation::Identify;
        let a = &self.address;
        Ok(CameraIdentity {
            backend: "aravis".into(),
            id: a.clone(),
            vendor: self
                .camera
                .vendor_name()
                .map_err(|e| gerr(a, op.clone(), e))?
                .to_string(),
            model: self
                .camera
                .model_name()
                .map_err(|e| gerr(a, op.clone(), e))?
                .to_string(),
            serial: self
                .camera
                .device_serial_number()
                .map(|s| s.to_string())
                .unwrap_or_default(),
        })
    }

    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        let op = Operation::Modes;
        let (_, _, w, h) = self
            .camera
            .region()
            .map_err(|e| gerr(&self.address, op.clone(), e))?;
        let formats = self
            .camera
            .dup_available_pixel_formats()
            .map_err(|e| gerr(&self.address, op.clone(), e))?;
        let rates = self
            .camera
            .frame_rate_bounds()
            .map(|(lo, hi)| vec![lo, hi])
            .unwrap_or_default();
        Ok(formats
            .into_iter()
            .filter_map(|code| genicam_map::pixel_format_from_pfnc(code as u32))
            .map(|format| VideoMode {
                width: w as u32,
                height: h as u32,
                format,
                frame_rates: rates.clone(),
            })
            .collect())
    }

    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        let op = Operation::SetMode;
        let name = genicam_map::pfnc_name(mode.format).ok_or_else(|| {
            CameraError::not_supported(&self.address, format!("pixel format {}", mode.format))
        })?;
        let a = &self.address;
        self.camera
            .set_pixel_format_from_string(name)
            .map_err(|e| gerr(a, op.clone(), e))?;
        self.camera
            .set_region(0, 0, mode.width as i32, mode.height as i32)
            .map_err(|e| gerr(a, op.clone(), e))?;
        if let Some(rate) = frame_rate {
            self.camera
                .set_frame_rate(rate)
                .map_err(|e| gerr(a, op.clone(), e))?;
        }
        Ok(())
    }

    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        let op = Operation::Modes;
        let a = &self.address;
        let (_, _, w, h) = self.camera.region().map_err(|e| gerr(a, op.clone(), e))?;
        let code = self
            .camera
            .pixel_format()
            .map_err(|e| gerr(a, op.clone(), e))?;
        let format = genicam_map::pixel_format_from_pfnc(code.raw()).ok_or_else(|| {
            CameraError::not_supported(a, format!("pixel format 0x{:08x}", code.raw()))
        })?;
        let rate = self.camera.frame_rate().ok();
        Ok(VideoMode {
            width: w as u32,
            height: h as u32,
            format,
            frame_rates: rate.into_iter().collect(),
        })
    }

    fn roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        let a = &self.address;
        let e = |e| gerr(a, Operation::Modes, e);
        let (wmin, wmax) = self.camera.width_bounds().map_err(e)?;
        let (hmin, hmax) = self.camera.height_bounds().map_err(e)?;
        // The Width maximum shrinks as OffsetX grows on many cameras; the sensor is the bound.
        let (sw, sh) = self.camera.sensor_size().unwrap_or((wmax, hmax));
        let step = |r: Result<i32, glib::Error>| r.unwrap_or(1).max(1) as u32;
        Ok(Some(RoiLimits {
            max_width: sw.max(wmax).max(1) as u32,
            max_height: sh.max(hmax).max(1) as u32,
            min_width: wmin.max(1) as u32,
            min_height: hmin.max(1) as u32,
            width_step: step(self.camera.width_increment()),
            height_step: step(self.camera.height_increment()),
            x_step: step(self.camera.x_offset_increment()),
            y_step: step(self.camera.y_offset_increment()),
        }))
    }

    fn roi(&mut self) -> Result<Roi, CameraError> {
        let (x, y, w, h) = self
            .camera
            .region()
            .map_err(|e| gerr(&self.address, Operation::Modes, e))?;
        Ok(Roi {
            x: x.max(0) as u32,
            y: y.max(0) as u32,
            width: w.max(0) as u32,
            height: h.max(0) as u32,
        })
    }

    fn set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        let i = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
        self.camera
            .set_region(i(roi.x), i(roi.y), i(roi.width), i(roi.height))
            .map_err(|e| gerr(&self.address, Operation::SetMode, e))
    }

    fn trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        let sources = if self.available("TriggerSource") {
            self.trigger_sources()?
        } else {
            Vec::new()
        };
        let mut modes = vec![TriggerMode::FreeRun];
        if sources.iter().any(|s| matches!(s, TriggerSource::Line(_))) {
            modes.push(TriggerMode::External);
        }
        if sources.contains(&TriggerSource::Software) {
            modes.push(TriggerMode::Software);
        }
        Ok(TriggerCaps {
            modes,
            sources: sources
                .into_iter()
                .filter(|s| *s != TriggerSource::Software)
                .collect(),
        })
    }

    fn trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        if !self.available("TriggerMode") {
            return Ok(TriggerSetting::FREE_RUN);
        }
        let on = self
            .camera
            .string("TriggerMode")
            .map_err(|e| self.fail(Feature::Trigger, e))?;
        if on.as_str() != "On" {
            return Ok(TriggerSetting::FREE_RUN);
        }
        let source = self
            .camera
            .trigger_source()
            .map_err(|e| self.fail(Feature::Trigger, e))?;
        Ok(match source_from_genicam(source.as_str()) {
            Some(TriggerSource::Software) => TriggerSetting {
                mode: TriggerMode::Software,
                source: TriggerSource::Software,
            },
            Some(line) => TriggerSetting {
                mode: TriggerMode::External,
                source: line,
            },
            None => {
                return Err(CameraError::not_supported(
                    &self.address,
                    format!("trigger source {source}"),
                ))
            }
        })
    }

    fn set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        let r = match setting.mode {
            TriggerMode::FreeRun => self.camera.clear_triggers(),
            TriggerMode::External => self.camera.set_trigger(&source_to_genicam(setting.source)),
            TriggerMode::Software => self.camera.set_trigger("Software"),
        };
        r.map_err(|e| self.fail(Feature::Trigger, e))
    }

    fn fire_trigger(&mut self) -> Result<(), CameraError> {
        self.camera
            .software_trigger()
            .map_err(|e| self.fail(Feature::Trigger, e))
    }

    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let Some(map) = genicam_map::genicam_map(feature) else {
            return Ok(FeatureInfo::ABSENT);
        };
        let (float, int) = self.nodes(&map);
        if float.is_none() && int.is_none() {
            return Ok(FeatureInfo::ABSENT);
        }
        self.select(&map, feature)?;
        let (raw_min, raw_max) = match int {
            Some(n) => {
                let (lo, hi) = self
                    .camera
                    .integer_bounds(n)
                    .map_err(|e| self.fail(feature, e))?;
                (
                    lo.clamp(0, u32::MAX as i64) as u32,
                    hi.clamp(0, u32::MAX as i64) as u32,
                )
            }
            None => (0, 0),
        };
        let absolute = match float {
            Some(n) => {
                let (lo, hi) = self
                    .camera
                    .float_bounds(n)
                    .map_err(|e| self.fail(feature, e))?;
                Some(super::super::feature::AbsoluteRange {
                    min: lo * map.scale,
                    max: hi * map.scale,
                    unit: map.unit,
                })
            }
            None => None,
        };
        let auto_entries = map
            .auto_node
            .filter(|n| self.available(n))
            .and_then(|n| self.camera.dup_available_enumerations_as_strings(n).ok())
            .unwrap_or_default();
        let has = |e: &str| auto_entries.iter().any(|s| s.as_str() == e);
        Ok(FeatureInfo {
            present: true,
            readable: true,
            modes: FeatureModes {
                manual: true,
                auto: has("Continuous"),
                one_push: has("Once"),
            },
            raw_min,
            raw_max,
            absolute,
        })
    }

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        let map = self.map(feature)?;
        let (_, int) = self.nodes(&map);
        let node = int.ok_or_else(|| {
            CameraError::not_supported(&self.address, format!("raw value of {feature}"))
        })?;
        self.select(&map, feature)?;
        let v = self
            .camera
            .integer(node)
            .map_err(|e| self.fail(feature, e))?;
        Ok(v.clamp(0, u32::MAX as i64) as u32)
    }

    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let map = self.map(feature)?;
        let (_, int) = self.nodes(&map);
        let node = int.ok_or_else(|| {
            CameraError::not_supported(&self.address, format!("raw value of {feature}"))
        })?;
        self.select(&map, feature)?;
        self.camera
            .set_integer(node, raw as i64)
            .map_err(|e| self.fail(feature, e))
    }

    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let map = self.map(feature)?;
        let (float, _) = self.nodes(&map);
        let node = float.ok_or_else(|| {
            CameraError::not_supported(&self.address, format!("absolute control of {feature}"))
        })?;
        self.select(&map, feature)?;
        let v = self.camera.float(node).map_err(|e| self.fail(feature, e))?;
        Ok(v * map.scale)
    }

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let map = self.map(feature)?;
        let (float, _) = self.nodes(&map);
        let node = float.ok_or_else(|| {
            CameraError::not_supported(&self.address, format!("absolute control of {feature}"))
        })?;
        self.select(&map, feature)?;
        self.camera
            .set_float(node, value / map.scale)
            .map_err(|e| self.fail(feature, e))
    }

    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        let map = self.map(feature)?;
        match map.auto_node.filter(|n| self.available(n)) {
            None => Ok(FeatureMode::Manual),
            Some(n) => {
                let entry = self.camera.string(n).map_err(|e| self.fail(feature, e))?;
                genicam_map::mode_from_entry(entry.as_str()).ok_or_else(|| {
                    CameraError::device(&self.address, Self::op(feature), format!("{n} = {entry}"))
                })
            }
        }
    }

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        let map = self.map(feature)?;
        match map.auto_node.filter(|n| self.available(n)) {
            None if mode == FeatureMode::Manual => Ok(()),
            None => Err(CameraError::not_supported(
                &self.address,
                format!("{} mode of {feature}", mode.name()),
            )),
            Some(n) => self
                .camera
                .set_string(n, genicam_map::auto_entry(mode))
                .map_err(|e| self.fail(feature, e)),
        }
    }

    fn start(&mut self) -> Result<(), CameraError> {
        let op = Operation::Start;
        let a = self.address.clone();
        let stream = self
            .camera
            .create_stream()
            .map_err(|e| gerr(&a, op.clone(), e))?;
        let payload = self.camera.payload().map_err(|e| gerr(&a, op.clone(), e))? as usize;
        for _ in 0..STREAM_BUFFERS {
            stream.push_buffer(aravis::Buffer::new_allocate(payload));
        }
        self.camera
            .set_acquisition_mode(aravis::AcquisitionMode::Continuous)
            .map_err(|e| gerr(&a, op.clone(), e))?;
        self.camera
            .start_acquisition()
            .map_err(|e| gerr(&a, op, e))?;
        self.stream = Some(stream);
        self.first_timestamp_ns = None;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        if self.stream.take().is_some() {
            self.camera
                .stop_acquisition()
                .map_err(|e| gerr(&self.address, Operation::Stop, e))?;
        }
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        let a = self.address.clone();
        let Some(stream) = &self.stream else {
            return Err(CameraError::NotConnected {
                device: a,
                reason: "not streaming".into(),
            });
        };
        let Some(buffer) = stream.timeout_pop_buffer(timeout.as_micros() as u64) else {
            return Err(CameraError::Timeout {
                device: a,
                operation: Operation::Frame,
                timeout,
            });
        };
        let sequence = buffer.frame_id();
        let status = buffer.status();
        if status != aravis::BufferStatus::Success {
            stream.push_buffer(buffer);
            return Err(CameraError::Corrupt {
                device: a,
                sequence,
                reason: format!("buffer status {status:?}"),
            });
        }
        // The camera's own clock where it has one, else the host's arrival time.
        let stamp_ns = match buffer.timestamp() {
            0 => buffer.system_timestamp(),
            t => t,
        };
        let code = buffer.image_pixel_format().raw();
        let (w, h) = (buffer.image_width() as u32, buffer.image_height() as u32);
        let data = buffer.image_data();
        stream.push_buffer(buffer);
        let format = genicam_map::pixel_format_from_pfnc(code)
            .ok_or_else(|| CameraError::not_supported(&a, format!("pixel format 0x{code:08x}")))?;
        let first = *self.first_timestamp_ns.get_or_insert(stamp_ns);
        let timestamp = Duration::from_nanos(stamp_ns.saturating_sub(first));
        let frame = Frame::new(format, w, h, data).map_err(|e| CameraError::Corrupt {
            device: a.clone(),
            sequence,
            reason: e.to_string(),
        })?;
        Ok(frame.with_meta(sequence, timestamp))
    }

    fn reconnect(&mut self) -> Result<(), CameraError> {
        // GigE Vision has no bus reset; the handle reopens by address instead.
        Err(CameraError::not_supported(
            &self.address,
            "reconnect in place",
        ))
    }
}
