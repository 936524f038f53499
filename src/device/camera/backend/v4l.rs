//! Video4Linux2 cameras through the `v4l` crate: `/dev/video*` enumeration, IIDC-style features
//! on V4L2 controls keyed by ID ([`super::v4l2_map`]), memory-mapped streaming with conversion of
//! YUYV / YU12 / GREY / Bayer buffers into frames.

use std::time::Duration;

use v4l::buffer::Type;
use v4l::control::{Control, Value};
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use crate::imaging::frame::Frame;

use super::super::error::{CameraError, Operation};
use super::super::feature::{AbsoluteRange, Feature, FeatureInfo, FeatureMode, FeatureModes};
use super::super::open::CameraSpec;
use super::super::traits::{Camera, CameraIdentity, VideoMode};
use super::v4l2_map::{self, V4l2Format};

/// The `/dev/video*` capture devices, by path.
pub fn enumerate() -> Vec<(CameraSpec, String)> {
    let mut paths: Vec<String> = std::fs::read_dir("/dev")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.path().display().to_string())
                .filter(|p| p.starts_with("/dev/video"))
                .collect()
        })
        .unwrap_or_default();
    paths.sort();
    paths
        .into_iter()
        .filter_map(|path| {
            let dev = Device::with_path(&path).ok()?;
            let caps = dev.query_caps().ok()?;
            Some((
                CameraSpec::V4l { path },
                format!("{} ({})", caps.card, caps.driver),
            ))
        })
        .collect()
}

/// A V4L2 capture device.
pub struct V4lCamera {
    stream: Option<v4l::io::mmap::Stream<'static>>,
    device: Device,
    path: String,
    format: V4l2Format,
    width: u32,
    height: u32,
    stride: usize,
    first_timestamp: Option<Duration>,
}

fn ioerr(path: &str, op: Operation, e: std::io::Error) -> CameraError {
    if e.raw_os_error() == Some(19) {
        // ENODEV: unplugged.
        return CameraError::lost(path, e.to_string());
    }
    CameraError::device(path, op, e.to_string())
}

impl V4lCamera {
    pub fn open(path: &str) -> Result<Self, CameraError> {
        let device = Device::with_path(path).map_err(|e| CameraError::NotConnected {
            device: path.to_string(),
            reason: e.to_string(),
        })?;
        let fmt = device
            .format()
            .map_err(|e| ioerr(path, Operation::Open, e))?;
        let format = V4l2Format::from_fourcc(&fmt.fourcc.repr).ok_or_else(|| {
            CameraError::not_supported(path, format!("pixel format {}", fmt.fourcc))
        })?;
        Ok(V4lCamera {
            stream: None,
            device,
            path: path.to_string(),
            format,
            width: fmt.width,
            height: fmt.height,
            stride: fmt.stride as usize,
            first_timestamp: None,
        })
    }

    fn description(&self, id: u32) -> Option<v4l::control::Description> {
        self.device
            .query_controls()
            .ok()?
            .into_iter()
            .find(|d| d.id == id)
    }

    fn value_control(&self, feature: Feature) -> Option<(u32, v4l::control::Description)> {
        let map = v4l2_map::control_map(feature)?;
        map.ids
            .iter()
            .find_map(|&id| self.description(id).map(|d| (id, d)))
    }

    fn read(&self, feature: Feature, id: u32) -> Result<i64, CameraError> {
        match self
            .device
            .control(id)
            .map_err(|e| ioerr(&self.path, Operation::Feature(feature), e))?
            .value
        {
            Value::Integer(v) => Ok(v),
            Value::Boolean(b) => Ok(b as i64),
            other => Err(CameraError::device(
                &self.path,
                Operation::Feature(feature),
                format!("control 0x{id:08x} has value {other:?}"),
            )),
        }
    }

    fn write(&self, feature: Feature, id: u32, value: i64) -> Result<(), CameraError> {
        self.device
            .set_control(Control {
                id,
                value: Value::Integer(value),
            })
            .map_err(|e| ioerr(&self.path, Operation::Feature(feature), e))
    }

    fn not_supported(&self, feature: Feature) -> CameraError {
        CameraError::not_supported(&self.path, format!("feature {feature}"))
    }
}

impl Camera for V4lCamera {
    fn identify(&mut self) -> Result<CameraIdentity, CameraError> {
        let caps = self
            .device
            .query_caps()
            .map_err(|e| ioerr(&self.path, Operation::Identify, e))?;
        Ok(CameraIdentity {
            backend: "v4l".into(),
            id: self.path.clone(),
            vendor: caps.driver.clone(),
            model: caps.card.clone(),
            serial: caps.bus.clone(),
        })
    }

    fn modes(&mut self) -> Result<Vec<VideoMode>, CameraError> {
        let op = Operation::Modes;
        let formats = self
            .device
            .enum_formats()
            .map_err(|e| ioerr(&self.path, op.clone(), e))?;
        let mut out = Vec::new();
        for f in formats {
            let Some(fmt) = V4l2Format::from_fourcc(&f.fourcc.repr) else {
                continue;
            };
            let sizes = self.device.enum_framesizes(f.fourcc).unwrap_or_default();
            for size in sizes {
                for d in size.size.to_discrete() {
                    let rates = self
                        .device
                        .enum_frameintervals(f.fourcc, d.width, d.height)
                        .unwrap_or_default()
                        .into_iter()
                        .filter_map(|i| match i.interval {
                            v4l::frameinterval::FrameIntervalEnum::Discrete(fr)
                                if fr.numerator > 0 =>
                            {
                                Some(fr.denominator as f64 / fr.numerator as f64)
                            }
                            _ => None,
                        })
                        .collect();
                    out.push(VideoMode {
                        width: d.width,
                        height: d.height,
                        format: fmt.pixel_format(),
                        frame_rates: rates,
                    });
                }
            }
        }
        Ok(out)
    }

    fn set_mode(&mut self, mode: &VideoMode, frame_rate: Option<f64>) -> Result<(), CameraError> {
        let op = Operation::SetMode;
        let want = V4l2Format::for_pixel_format(mode.format).ok_or_else(|| {
            CameraError::not_supported(&self.path, format!("pixel format {}", mode.format))
        })?;
        // YUV420P also comes as YUYV from most webcams: take whichever the device has.
        let candidates: &[V4l2Format] = if want == V4l2Format::Yu12 {
            &[V4l2Format::Yu12, V4l2Format::Yuyv]
        } else {
            std::slice::from_ref(&want)
        };
        let mut last = None;
        for &c in candidates {
            let fmt = v4l::Format::new(mode.width, mode.height, FourCC::new(&c.fourcc()));
            match self.device.set_format(&fmt) {
                Ok(got) if got.fourcc.repr == c.fourcc() => {
                    self.format = c;
                    self.width = got.width;
                    self.height = got.height;
                    self.stride = got.stride as usize;
                    last = None;
                    break;
                }
                Ok(got) => last = Some(format!("driver chose {}", got.fourcc)),
                Err(e) => last = Some(e.to_string()),
            }
        }
        if let Some(reply) = last {
            return Err(CameraError::device(&self.path, op, reply));
        }
        if let Some(fps) = frame_rate {
            let params = v4l::video::capture::Parameters::with_fps(fps.round() as u32);
            self.device
                .set_params(&params)
                .map_err(|e| ioerr(&self.path, op, e))?;
        }
        Ok(())
    }

    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        let rate = self
            .device
            .params()
            .ok()
            .filter(|p| p.interval.numerator > 0)
            .map(|p| p.interval.denominator as f64 / p.interval.numerator as f64);
        Ok(VideoMode {
            width: self.width,
            height: self.height,
            format: self.format.pixel_format(),
            frame_rates: rate.into_iter().collect(),
        })
    }

    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        let Some(map) = v4l2_map::control_map(feature) else {
            return Ok(FeatureInfo::ABSENT);
        };
        let Some((id, d)) = self.value_control(feature) else {
            return Ok(FeatureInfo::ABSENT);
        };
        let has_auto = map.auto_id.and_then(|a| self.description(a)).is_some();
        let read_only = d.flags.contains(v4l::control::Flags::READ_ONLY);
        let absolute = match map.absolute {
            Some((scale, unit)) if id == map.ids[0] => Some(AbsoluteRange {
                min: d.minimum as f64 * scale,
                max: d.maximum as f64 * scale,
                unit,
            }),
            _ => None,
        };
        Ok(FeatureInfo {
            present: true,
            readable: !d.flags.contains(v4l::control::Flags::WRITE_ONLY),
            modes: FeatureModes {
                manual: !read_only,
                auto: has_auto,
                one_push: false,
            },
            raw_min: d.minimum.clamp(0, u32::MAX as i64) as u32,
            raw_max: d.maximum.clamp(0, u32::MAX as i64) as u32,
            absolute,
        })
    }

    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        let (id, _) = self
            .value_control(feature)
            .ok_or_else(|| self.not_supported(feature))?;
        Ok(self.read(feature, id)?.clamp(0, u32::MAX as i64) as u32)
    }

    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        let (id, _) = self
            .value_control(feature)
            .ok_or_else(|| self.not_supported(feature))?;
        // Exposure (and gain, white balance) only take a value in manual mode.
        if let Some(auto_id) = v4l2_map::control_map(feature).and_then(|m| m.auto_id) {
            if self.description(auto_id).is_some() {
                let v = self.read(feature, auto_id)?;
                if v4l2_map::auto_is_on(auto_id, v) {
                    self.write(feature, auto_id, v4l2_map::auto_value(auto_id, false))?;
                }
            }
        }
        self.write(feature, id, raw as i64)
    }

    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        let map = v4l2_map::control_map(feature).ok_or_else(|| self.not_supported(feature))?;
        let Some((scale, _)) = map.absolute else {
            return Err(self.not_supported(feature));
        };
        let (id, _) = self
            .value_control(feature)
            .ok_or_else(|| self.not_supported(feature))?;
        if id != map.ids[0] {
            return Err(self.not_supported(feature));
        }
        Ok(self.read(feature, id)? as f64 * scale)
    }

    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        let map = v4l2_map::control_map(feature).ok_or_else(|| self.not_supported(feature))?;
        let Some((scale, _)) = map.absolute else {
            return Err(self.not_supported(feature));
        };
        self.set_raw(feature, (value / scale).round().max(0.0) as u32)
    }

    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        match v4l2_map::control_map(feature).and_then(|m| m.auto_id) {
            Some(a) if self.description(a).is_some() => {
                Ok(if v4l2_map::auto_is_on(a, self.read(feature, a)?) {
                    FeatureMode::Auto
                } else {
                    FeatureMode::Manual
                })
            }
            _ => Ok(FeatureMode::Manual),
        }
    }

    fn set_feature_mode(&mut self, feature: Feature, mode: FeatureMode) -> Result<(), CameraError> {
        match (v4l2_map::control_map(feature).and_then(|m| m.auto_id), mode) {
            (_, FeatureMode::OnePush) => Err(CameraError::not_supported(
                &self.path,
                format!("one-push mode of {feature}"),
            )),
            (Some(a), m) if self.description(a).is_some() => {
                self.write(feature, a, v4l2_map::auto_value(a, m == FeatureMode::Auto))
            }
            (_, FeatureMode::Manual) => Ok(()),
            _ => Err(CameraError::not_supported(
                &self.path,
                format!("auto mode of {feature}"),
            )),
        }
    }

    fn start(&mut self) -> Result<(), CameraError> {
        let stream = v4l::io::mmap::Stream::with_buffers(&self.device, Type::VideoCapture, 4)
            .map_err(|e| ioerr(&self.path, Operation::Start, e))?;
        self.stream = Some(stream);
        self.first_timestamp = None;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), CameraError> {
        // Dropping the stream issues STREAMOFF.
        self.stream = None;
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, CameraError> {
        let path = self.path.clone();
        let (format, w, h, stride) = (self.format, self.width, self.height, self.stride);
        let Some(stream) = self.stream.as_mut() else {
            return Err(CameraError::NotConnected {
                device: path,
                reason: "not streaming".into(),
            });
        };
        stream.set_timeout(timeout);
        let (buf, meta) = match CaptureStream::next(stream) {
            Ok(x) => x,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                return Err(CameraError::Timeout {
                    device: path,
                    operation: Operation::Frame,
                    timeout,
                })
            }
            Err(e) => return Err(ioerr(&path, Operation::Frame, e)),
        };
        let sequence = meta.sequence as u64;
        let used = (meta.bytesused as usize).min(buf.len());
        let ts = Duration::new(
            meta.timestamp.sec as u64,
            (meta.timestamp.usec as u32) * 1000,
        );
        let mut data = Vec::new();
        let pf =
            v4l2_map::convert_into(format, w, h, stride, &buf[..used], &mut data).map_err(|e| {
                CameraError::Corrupt {
                    device: path.clone(),
                    sequence,
                    reason: e.to_string(),
                }
            })?;
        let first = *self.first_timestamp.get_or_insert(ts);
        let frame = Frame::new(pf, w, h, data).map_err(|e| CameraError::Corrupt {
            device: path,
            sequence,
            reason: e.to_string(),
        })?;
        Ok(frame.with_meta(sequence, ts.saturating_sub(first)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[ignore = "needs a V4L2 capture device: cargo test --features v4l -- --ignored real_device"]
    fn real_device_if_present() {
        let devices = enumerate();
        let Some((CameraSpec::V4l { path }, what)) = devices.into_iter().next() else {
            panic!("no /dev/video* capture device on this machine");
        };
        let mut cam = V4lCamera::open(&path).expect("listed device opens");
        let id = cam.identify().unwrap();
        assert_eq!(id.id, path);
        assert!(!what.is_empty());
        assert!(!cam.modes().unwrap().is_empty());
    }
}
