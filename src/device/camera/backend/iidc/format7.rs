//! IIDC Format7 (the scalable modes: a region of interest in unit steps) and the trigger
//! (IIDC trigger mode 0 from an input line or the software trigger), over libdc1394.

use super::super::super::error::{CameraError, Operation};
use super::super::super::feature::Feature;
use super::super::super::modes::{
    Roi, RoiLimits, TriggerCaps, TriggerMode, TriggerSetting, TriggerSource,
};
use super::super::super::traits::VideoMode;
use super::{ffi, map, IidcCamera};

/// Whether a dc1394 video mode is one of the Format7 modes.
pub fn is_format7(mode: u32) -> bool {
    (ffi::DC1394_VIDEO_MODE_FORMAT7_MIN..=ffi::DC1394_VIDEO_MODE_FORMAT7_MAX).contains(&mode)
}

impl IidcCamera {
    fn f7_pair(
        &self,
        op: Operation,
        call: unsafe extern "C" fn(
            *mut ffi::dc1394camera_t,
            u32,
            *mut u32,
            *mut u32,
        ) -> ffi::dc1394error_t,
        mode: u32,
    ) -> Result<(u32, u32), CameraError> {
        let (mut a, mut b) = (0u32, 0u32);
        // SAFETY: valid camera; the call writes only its two out parameters.
        let err = unsafe { call(self.camera, mode, &mut a, &mut b) };
        self.check(op, err)?;
        Ok((a, b))
    }

    /// A Format7 mode as a video mode: its largest image in its current colour coding.
    pub(super) fn format7_mode(&self, mode: u32) -> Result<Option<VideoMode>, CameraError> {
        let (w, h) = self.f7_pair(
            Operation::Modes,
            ffi::dc1394_format7_get_max_image_size,
            mode,
        )?;
        let mut coding = 0u32;
        // SAFETY: as above.
        let err = unsafe { ffi::dc1394_format7_get_color_coding(self.camera, mode, &mut coding) };
        self.check(Operation::Modes, err)?;
        Ok(
            map::pixel_format(coding, self.bayer).map(|format| VideoMode {
                width: w,
                height: h,
                format,
                // Format7 runs at the rate its packet size allows, not at listed rates.
                frame_rates: Vec::new(),
            }),
        )
    }

    /// The Format7 mode in use, if the camera is in one.
    fn current_format7(&self) -> Result<Option<u32>, CameraError> {
        let mut m = 0u32;
        // SAFETY: valid camera, out u32.
        let err = unsafe { ffi::dc1394_video_get_mode(self.camera, &mut m) };
        self.check(Operation::Modes, err)?;
        Ok(is_format7(m).then_some(m))
    }

    /// The mode in use when it is a Format7 one, at the size frames arrive.
    pub(super) fn format7_current(&self, mode: u32) -> Result<VideoMode, CameraError> {
        let base = self.format7_mode(mode)?.ok_or_else(|| {
            CameraError::not_supported(&self.id, format!("colour coding of Format7 mode {mode}"))
        })?;
        let (w, h) = self.f7_pair(Operation::Modes, ffi::dc1394_format7_get_image_size, mode)?;
        Ok(VideoMode {
            width: w,
            height: h,
            ..base
        })
    }

    pub(super) fn iidc_roi_limits(&mut self) -> Result<Option<RoiLimits>, CameraError> {
        let Some(m) = self.current_format7()? else {
            return Ok(None);
        };
        let op = Operation::Modes;
        let (mw, mh) = self.f7_pair(op.clone(), ffi::dc1394_format7_get_max_image_size, m)?;
        let (uw, uh) = self.f7_pair(op.clone(), ffi::dc1394_format7_get_unit_size, m)?;
        let (ux, uy) = self.f7_pair(op, ffi::dc1394_format7_get_unit_position, m)?;
        Ok(Some(RoiLimits {
            max_width: mw,
            max_height: mh,
            min_width: uw.max(1),
            min_height: uh.max(1),
            width_step: uw.max(1),
            height_step: uh.max(1),
            // A camera that reports no position unit takes offsets in size units (IIDC 1.31).
            x_step: if ux == 0 { uw.max(1) } else { ux },
            y_step: if uy == 0 { uh.max(1) } else { uy },
        }))
    }

    pub(super) fn iidc_roi(&mut self) -> Result<Roi, CameraError> {
        match self.current_format7()? {
            Some(m) => {
                let (x, y) =
                    self.f7_pair(Operation::Modes, ffi::dc1394_format7_get_image_position, m)?;
                let (w, h) =
                    self.f7_pair(Operation::Modes, ffi::dc1394_format7_get_image_size, m)?;
                Ok(Roi {
                    x,
                    y,
                    width: w,
                    height: h,
                })
            }
            None => {
                let m = super::super::super::traits::Camera::current_mode(self)?;
                Ok(Roi::full(m.width, m.height))
            }
        }
    }

    pub(super) fn iidc_set_roi(&mut self, roi: Roi) -> Result<(), CameraError> {
        let Some(m) = self.current_format7()? else {
            return Err(CameraError::not_supported(
                &self.id,
                format!("region {roi} outside Format7 (select a Format7 mode first)"),
            ));
        };
        let i = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
        // SAFETY: valid camera; plain integer arguments.
        let err = unsafe {
            ffi::dc1394_format7_set_roi(
                self.camera,
                m,
                ffi::DC1394_QUERY_FROM_CAMERA,
                ffi::DC1394_USE_MAX_AVAIL,
                i(roi.x),
                i(roi.y),
                i(roi.width),
                i(roi.height),
            )
        };
        self.check(Operation::SetMode, err)
    }

    fn trigger_op() -> Operation {
        Operation::Feature(Feature::Trigger)
    }

    pub(super) fn iidc_trigger_caps(&mut self) -> Result<TriggerCaps, CameraError> {
        let info = super::super::super::traits::Camera::feature_info(self, Feature::Trigger)?;
        let mut caps = TriggerCaps {
            modes: vec![TriggerMode::FreeRun],
            sources: Vec::new(),
        };
        if !info.present {
            return Ok(caps);
        }
        let mut s = ffi::dc1394trigger_sources_t {
            num: 0,
            sources: [0; ffi::DC1394_TRIGGER_SOURCE_NUM],
        };
        // SAFETY: valid camera, out struct sized as in the header.
        let err =
            unsafe { ffi::dc1394_external_trigger_get_supported_sources(self.camera, &mut s) };
        self.check(Self::trigger_op(), err)?;
        let mut software = false;
        for &src in &s.sources[..(s.num as usize).min(ffi::DC1394_TRIGGER_SOURCE_NUM)] {
            match src {
                ffi::DC1394_TRIGGER_SOURCE_SOFTWARE => software = true,
                n if n >= ffi::DC1394_TRIGGER_SOURCE_0 => caps.sources.push(TriggerSource::Line(
                    (n - ffi::DC1394_TRIGGER_SOURCE_0) as u8,
                )),
                _ => {}
            }
        }
        if !caps.sources.is_empty() {
            caps.modes.push(TriggerMode::External);
        }
        if software {
            caps.modes.push(TriggerMode::Software);
        }
        Ok(caps)
    }

    pub(super) fn iidc_trigger(&mut self) -> Result<TriggerSetting, CameraError> {
        let mut on = 0u32;
        // SAFETY: valid camera, out u32.
        let err = unsafe { ffi::dc1394_external_trigger_get_power(self.camera, &mut on) };
        if err != ffi::DC1394_SUCCESS || on == ffi::DC1394_OFF {
            // No trigger feature reads as free-running.
            return Ok(TriggerSetting::FREE_RUN);
        }
        let mut src = 0u32;
        // SAFETY: as above.
        let err = unsafe { ffi::dc1394_external_trigger_get_source(self.camera, &mut src) };
        self.check(Self::trigger_op(), err)?;
        Ok(match src {
            ffi::DC1394_TRIGGER_SOURCE_SOFTWARE => TriggerSetting {
                mode: TriggerMode::Software,
                source: TriggerSource::Software,
            },
            n => TriggerSetting {
                mode: TriggerMode::External,
                source: TriggerSource::Line(n.saturating_sub(ffi::DC1394_TRIGGER_SOURCE_0) as u8),
            },
        })
    }

    pub(super) fn iidc_set_trigger(&mut self, setting: TriggerSetting) -> Result<(), CameraError> {
        let op = Self::trigger_op();
        let source = match (setting.mode, setting.source) {
            (TriggerMode::FreeRun, _) => {
                // SAFETY: valid camera; plain enum argument.
                let err =
                    unsafe { ffi::dc1394_external_trigger_set_power(self.camera, ffi::DC1394_OFF) };
                return self.check(op, err);
            }
            (TriggerMode::Software, _) | (_, TriggerSource::Software) => {
                ffi::DC1394_TRIGGER_SOURCE_SOFTWARE
            }
            (TriggerMode::External, TriggerSource::Line(n)) => {
                ffi::DC1394_TRIGGER_SOURCE_0 + u32::from(n)
            }
        };
        // SAFETY: valid camera; plain enum arguments. Mode 0: one exposure per edge, its length
        // the shutter's.
        unsafe {
            self.check(
                op.clone(),
                ffi::dc1394_external_trigger_set_mode(self.camera, ffi::DC1394_TRIGGER_MODE_0),
            )?;
            self.check(
                op.clone(),
                ffi::dc1394_external_trigger_set_source(self.camera, source),
            )?;
            self.check(
                op,
                ffi::dc1394_external_trigger_set_power(self.camera, ffi::DC1394_ON),
            )
        }
    }

    pub(super) fn iidc_fire_trigger(&mut self) -> Result<(), CameraError> {
        // SAFETY: valid camera; the software trigger register clears itself after the exposure.
        let err = unsafe { ffi::dc1394_software_trigger_set_power(self.camera, ffi::DC1394_ON) };
        self.check(Self::trigger_op(), err)
    }
}
