//! GenICam cameras (GigE Vision, USB3 Vision) through Aravis. Cameras are opened by address only:
//! Aravis' device discovery broadcasts on every network interface, so it is never used here.
//! Features map to SFNC names with legacy fallbacks ([`super::genicam_map`]).

use std::net::IpAddr;
use std::time::Duration;

use aravis::prelude::*;

use crate::imaging::frame::Frame;

use super::super::error::{CameraError, Operation};
use super::super::feature::{Feature, FeatureInfo, FeatureMode, FeatureModes};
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
