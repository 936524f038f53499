//! The per-frame image pipeline: any camera [`Frame`] to the RGB8 image (for the mosaic and the
//! previews) and the gray8 image (for the trackers), flat-field corrected, into buffers that are
//! allocated once and reused for every frame of the same size.
//!
//! Bayer frames take the fused path: flat-field correction, demosaicing and grayscale in one pass
//! over the raw rows. Gray8 frames are corrected per pixel; rgb8 and YUV420P frames are converted to
//! RGB first and corrected per pixel (or per channel, with a three-channel map).
//!
//! With a lens model ([`FramePipeline::set_undistort`]) both outputs are then remapped through
//! the [`UndistortMap`] into a second pair of buffers, so that the trackers and the mosaic see the
//! frame an ideal pinhole camera would have taken.

use super::bayer::Demosaicer;
use super::flatfield::FlatField;
use super::gray::{gray_to_rgb, rgb_to_gray};
use super::undistort::UndistortMap;
use super::yuv::{yuv420p_to_rgb_with, YuvRange};
use super::{DemosaicMethod, Frame, ImagingError, PixelFormat};

/// The pipeline's outputs for one frame, borrowed from its buffers until the next call.
#[derive(Debug, Clone, Copy)]
pub struct ProcessedFrame<'a> {
    pub width: u32,
    pub height: u32,
    /// Packed RGB8, `3 * width * height` bytes.
    pub rgb: &'a [u8],
    /// Gray8 (mean of R, G, B), `width * height` bytes.
    pub gray: &'a [u8],
}

impl ProcessedFrame<'_> {
    /// Copies the RGB output into an `image` buffer (allocates; for saving and tools, not the loop).
    pub fn to_rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_fn(self.width, self.height, |x, y| {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            image::Rgb([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
        })
    }

    /// Copies the gray output into an `image` buffer (allocates).
    pub fn to_gray_image(&self) -> image::GrayImage {
        image::GrayImage::from_fn(self.width, self.height, |x, y| {
            image::Luma([self.gray[y as usize * self.width as usize + x as usize]])
        })
    }
}

/// The gray output alone, from [`FramePipeline::process_gray`].
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    pub width: u32,
    pub height: u32,
    pub gray: &'a [u8],
}

/// Frame to RGB8 + gray8 converter holding its output buffers between frames.
#[derive(Debug, Clone)]
pub struct FramePipeline {
    demosaicer: Demosaicer,
    flat: Option<FlatField>,
    yuv_range: YuvRange,
    rgb: Vec<u8>,
    gray: Vec<u8>,
    undistort: Option<UndistortMap>,
    /// Lens-corrected outputs (used only with `undistort`).
    rgb_u: Vec<u8>,
    gray_u: Vec<u8>,
}

impl FramePipeline {
    /// A pipeline demosaicing Bayer frames with `method`, correcting with `flat` when given.
    pub fn new(method: DemosaicMethod, flat: Option<FlatField>) -> Self {
        FramePipeline {
            demosaicer: Demosaicer::new(method),
            flat,
            yuv_range: YuvRange::Video,
            rgb: Vec::new(),
            gray: Vec::new(),
            undistort: None,
            rgb_u: Vec::new(),
            gray_u: Vec::new(),
        }
    }

    /// Builder: corrects every frame's lens distortion with `map` (see [`Self::set_undistort`]).
    pub fn with_undistort(mut self, map: Option<UndistortMap>) -> Self {
        self.undistort = map;
        self
    }

    /// Sets or removes the lens correction applied after conversion and flat-field correction
    /// (the flat field is per camera pixel, so it is applied before the pixels move). Frames must
    /// then have the map's size.
    pub fn set_undistort(&mut self, map: Option<UndistortMap>) {
        self.undistort = map;
    }

    pub fn undistort(&self) -> Option<&UndistortMap> {
        self.undistort.as_ref()
    }

    /// Checks the frame against the lens map and sizes the corrected buffers (no allocation for
    /// frames of the same size).
    fn prepare_undistort(&mut self, frame: &Frame, rgb: bool) -> Result<(), ImagingError> {
        let Some(map) = &self.undistort else {
            return Ok(());
        };
        if (map.width(), map.height()) != (frame.width, frame.height) {
            return Err(ImagingError::SizeMismatch {
                what: "frame for the lens correction".into(),
                expected_w: map.width(),
                expected_h: map.height(),
                actual_w: frame.width,
                actual_h: frame.height,
            });
        }
        let n = frame.width as usize * frame.height as usize;
        if rgb {
            self.rgb_u.resize(3 * n, 0);
        }
        self.gray_u.resize(n, 0);
        Ok(())
    }

    /// Sets the quantisation range YUV420P frames use (video range unless told otherwise).
    pub fn with_yuv_range(mut self, range: YuvRange) -> Self {
        self.yuv_range = range;
        self
    }

    pub fn method(&self) -> DemosaicMethod {
        self.demosaicer.method()
    }

    pub fn flat_field(&self) -> Option<&FlatField> {
        self.flat.as_ref()
    }

    /// Replaces the flat field (for example after a new calibration).
    pub fn set_flat_field(&mut self, flat: Option<FlatField>) {
        self.flat = flat;
    }

    fn prepare(&mut self, frame: &Frame, rgb: bool) -> Result<(usize, usize), ImagingError> {
        let (w, h) = (frame.width as usize, frame.height as usize);
        if w == 0 || h == 0 {
            return Err(ImagingError::EmptyFrame {
                width: frame.width,
                height: frame.height,
            });
        }
        let expected = frame.format.buffer_len(frame.width, frame.height);
        if frame.data.len() != expected {
            return Err(ImagingError::BufferSize {
                format: frame.format,
                width: frame.width,
                height: frame.height,
                expected,
                actual: frame.data.len(),
            });
        }
        if let Some(flat) = &self.flat {
            flat.check_frame(frame.format, frame.width, frame.height)?;
        }
        // Same size as last time: no allocation.
        if rgb {
            self.rgb.resize(3 * w * h, 0);
        }
        self.gray.resize(w * h, 0);
        Ok((w, h))
    }

    /// Turns `frame` into RGB8 and gray8 (flat-field corrected when the pipeline has a map, lens
    /// corrected when it has a lens map).
    pub fn process(&mut self, frame: &Frame) -> Result<ProcessedFrame<'_>, ImagingError> {
        self.prepare_undistort(frame, true)?;
        self.convert(frame)?;
        let (width, height) = (frame.width, frame.height);
        if let Some(map) = &self.undistort {
            map.remap_rgb(&self.rgb, &mut self.rgb_u)?;
            map.remap_gray(&self.gray, &mut self.gray_u)?;
            return Ok(ProcessedFrame {
                width,
                height,
                rgb: &self.rgb_u,
                gray: &self.gray_u,
            });
        }
        Ok(ProcessedFrame {
            width,
            height,
            rgb: &self.rgb,
            gray: &self.gray,
        })
    }

    /// Swaps the outputs of the last [`Self::process`] (RGB, gray) with `rgb` and `gray`: a stage
    /// that hands converted frames on takes them without a copy and gives the pipeline buffers
    /// back from its pool (of the same size, so the next frame allocates nothing).
    pub fn swap_outputs(&mut self, rgb: &mut Vec<u8>, gray: &mut Vec<u8>) {
        if self.undistort.is_some() {
            std::mem::swap(&mut self.rgb_u, rgb);
            std::mem::swap(&mut self.gray_u, gray);
        } else {
            std::mem::swap(&mut self.rgb, rgb);
            std::mem::swap(&mut self.gray, gray);
        }
    }

    /// The camera-pixel conversion into `rgb` and `gray`.
    fn convert(&mut self, frame: &Frame) -> Result<(), ImagingError> {
        self.prepare(frame, true)?;
        let (width, height) = (frame.width, frame.height);
        let FramePipeline {
            demosaicer,
            flat,
            yuv_range,
            rgb,
            gray,
            ..
        } = self;
        let flat = flat.as_ref();
        match frame.format {
            PixelFormat::Bayer8(pattern) => match flat {
                Some(flat) => demosaicer.demosaic_flat(
                    &frame.data,
                    width,
                    height,
                    pattern,
                    flat,
                    Some(rgb),
                    Some(gray),
                )?,
                None => {
                    demosaicer.demosaic_rgb_gray(&frame.data, width, height, pattern, rgb, gray)?
                }
            },
            PixelFormat::Gray8 => {
                correct_gray(flat, &frame.data, gray)?;
                gray_to_rgb(gray, rgb)?;
            }
            PixelFormat::Rgb8 | PixelFormat::Yuv420p => {
                if frame.format == PixelFormat::Rgb8 {
                    rgb.copy_from_slice(&frame.data);
                } else {
                    yuv420p_to_rgb_with(&frame.data, width, height, *yuv_range, rgb)?;
                }
                if let Some(flat) = flat {
                    flat.apply_rgb_in_place(rgb)?;
                }
                rgb_to_gray(rgb, gray)?;
            }
        }
        Ok(())
    }

    /// Only the gray image: Bayer and gray8 frames skip the RGB buffer entirely (the tracker's
    /// fast path); rgb8 and YUV420P frames still go through RGB.
    pub fn process_gray(&mut self, frame: &Frame) -> Result<GrayView<'_>, ImagingError> {
        let (width, height) = (frame.width, frame.height);
        self.prepare_undistort(frame, false)?;
        match frame.format {
            PixelFormat::Bayer8(pattern) => {
                self.prepare(frame, false)?;
                match &self.flat {
                    Some(flat) => self.demosaicer.demosaic_flat(
                        &frame.data,
                        width,
                        height,
                        pattern,
                        flat,
                        None,
                        Some(&mut self.gray),
                    )?,
                    None => self.demosaicer.demosaic_gray(
                        &frame.data,
                        width,
                        height,
                        pattern,
                        &mut self.gray,
                    )?,
                }
            }
            PixelFormat::Gray8 => {
                self.prepare(frame, false)?;
                correct_gray(self.flat.as_ref(), &frame.data, &mut self.gray)?;
            }
            PixelFormat::Rgb8 | PixelFormat::Yuv420p => {
                self.convert(frame)?;
            }
        }
        if let Some(map) = &self.undistort {
            map.remap_gray(&self.gray, &mut self.gray_u)?;
            return Ok(GrayView {
                width,
                height,
                gray: &self.gray_u,
            });
        }
        Ok(GrayView {
            width,
            height,
            gray: &self.gray,
        })
    }
}

fn correct_gray(flat: Option<&FlatField>, src: &[u8], dst: &mut [u8]) -> Result<(), ImagingError> {
    match flat {
        Some(flat) => flat.apply_raw(src, dst),
        None => {
            dst.copy_from_slice(src);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::testutil::random_bytes;
    use crate::imaging::{demosaic, rgb_to_yuv420p, yuv420p_to_rgb, BayerPattern};

    fn flat(w: u32, h: u32, channels: usize, seed: u64) -> FlatField {
        let n = (w * h) as usize * channels;
        let gains: Vec<f32> = random_bytes(n, seed)
            .iter()
            .map(|&b| 0.7 + b as f32 / 200.0)
            .collect();
        let dark = random_bytes(n, seed + 1).iter().map(|&b| b % 9).collect();
        FlatField::from_gains(w, h, channels, &gains, Some(dark)).unwrap()
    }

    fn gray_of_rgb(rgb: &[u8]) -> Vec<u8> {
        let mut g = vec![0; rgb.len() / 3];
        rgb_to_gray(rgb, &mut g).unwrap();
        g
    }

    #[test]
    fn bayer_frames_with_and_without_flat_field() {
        let (w, h) = (40u32, 30u32);
        let raw = random_bytes((w * h) as usize, 1);
        let frame = Frame::new(PixelFormat::Bayer8(BayerPattern::Gbrg), w, h, raw.clone()).unwrap();
        for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
            let mut plain = FramePipeline::new(method, None);
            let mut expect = vec![0; 3 * raw.len()];
            demosaic(&raw, w, h, BayerPattern::Gbrg, method, &mut expect).unwrap();
            let out = plain.process(&frame).unwrap();
            assert_eq!((out.width, out.height), (w, h));
            assert_eq!(out.rgb, &expect[..]);
            assert_eq!(out.gray, &gray_of_rgb(&expect)[..]);

            let ff = flat(w, h, 1, 2);
            let mut corrected = vec![0; raw.len()];
            ff.apply_raw(&raw, &mut corrected).unwrap();
            demosaic(&corrected, w, h, BayerPattern::Gbrg, method, &mut expect).unwrap();
            let mut p = FramePipeline::new(method, Some(ff));
            let out = p.process(&frame).unwrap();
            assert_eq!(out.rgb, &expect[..]);
            let gray = out.gray.to_vec();
            assert_eq!(gray, gray_of_rgb(&expect));
            assert_eq!(p.process_gray(&frame).unwrap().gray, &gray[..]);
        }
    }

    #[test]
    fn gray_rgb_and_yuv_frames() {
        let (w, h) = (9u32, 7u32);
        let n = (w * h) as usize;
        let data = random_bytes(n, 3);
        let g = Frame::new(PixelFormat::Gray8, w, h, data.clone()).unwrap();
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, None);
        let out = p.process(&g).unwrap();
        assert_eq!(out.gray, &data[..]);
        assert!(out
            .rgb
            .chunks_exact(3)
            .zip(&data)
            .all(|(px, &v)| px == [v, v, v]));

        let ff = flat(w, h, 1, 4);
        let mut expect = vec![0; n];
        ff.apply_raw(&data, &mut expect).unwrap();
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, Some(ff.clone()));
        assert_eq!(p.process(&g).unwrap().gray, &expect[..]);
        assert_eq!(p.process_gray(&g).unwrap().gray, &expect[..]);

        let rgb = random_bytes(3 * n, 5);
        let f = Frame::new(PixelFormat::Rgb8, w, h, rgb.clone()).unwrap();
        let ff3 = flat(w, h, 3, 6);
        let mut expect = rgb.clone();
        ff3.apply_rgb_in_place(&mut expect).unwrap();
        let mut p3 = FramePipeline::new(DemosaicMethod::Mhc, Some(ff3.clone()));
        let out = p3.process(&f).unwrap();
        assert_eq!(out.rgb, &expect[..]);
        assert_eq!(out.gray, &gray_of_rgb(&expect)[..]);

        let mut yuv = vec![0; PixelFormat::Yuv420p.buffer_len(w, h)];
        rgb_to_yuv420p(&rgb, w, h, &mut yuv).unwrap();
        let y = Frame::new(PixelFormat::Yuv420p, w, h, yuv.clone()).unwrap();
        let mut expect = vec![0; 3 * n];
        yuv420p_to_rgb(&yuv, w, h, &mut expect).unwrap();
        ff3.apply_rgb_in_place(&mut expect).unwrap();
        let out = p3.process(&y).unwrap();
        assert_eq!(out.rgb, &expect[..]);
        let gray = gray_of_rgb(&expect);
        assert_eq!(p3.process_gray(&y).unwrap().gray, &gray[..]);
        let img = p3.process(&y).unwrap().to_rgb_image();
        assert_eq!(img.get_pixel(3, 2).0[..], expect[3 * (2 * 9 + 3)..][..3]);
        assert_eq!(
            p3.process(&y).unwrap().to_gray_image().get_pixel(8, 6).0[0],
            gray[n - 1]
        );
    }

    #[test]
    fn buffers_are_reused_across_frames() {
        let (w, h) = (32u32, 24u32);
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat(w, h, 1, 7)));
        let mut ptrs = None;
        for seed in 0..4 {
            let f = Frame::new(
                PixelFormat::Bayer8(BayerPattern::Rggb),
                w,
                h,
                random_bytes((w * h) as usize, seed),
            )
            .unwrap();
            let out = p.process(&f).unwrap();
            let now = (out.rgb.as_ptr(), out.gray.as_ptr());
            assert_eq!(*ptrs.get_or_insert(now), now, "frame {seed} reallocated");
        }
    }

    #[test]
    fn lens_correction_follows_conversion() {
        use crate::imaging::undistort::{LensModel, UndistortMap};
        let (w, h) = (40u32, 30u32);
        let lens = LensModel {
            fx: 40.0,
            fy: 40.0,
            cx: 19.5,
            cy: 14.5,
            k1: -0.06,
            k2: 0.0,
            p1: 0.0005,
            p2: 0.0,
            k3: 0.0,
        };
        let map = UndistortMap::new(&lens, w, h).unwrap();
        let n = (w * h) as usize;
        let frames = [
            Frame::new(
                PixelFormat::Bayer8(BayerPattern::Rggb),
                w,
                h,
                random_bytes(n, 11),
            )
            .unwrap(),
            Frame::new(PixelFormat::Gray8, w, h, random_bytes(n, 12)).unwrap(),
            Frame::new(PixelFormat::Rgb8, w, h, random_bytes(3 * n, 13)).unwrap(),
        ];
        for frame in &frames {
            let mut plain = FramePipeline::new(DemosaicMethod::Bilinear, None);
            let out = plain.process(frame).unwrap();
            let (mut rgb, mut gray) = (vec![0; 3 * n], vec![0; n]);
            map.remap_rgb(out.rgb, &mut rgb).unwrap();
            map.remap_gray(out.gray, &mut gray).unwrap();
            let mut p = FramePipeline::new(DemosaicMethod::Bilinear, None)
                .with_undistort(Some(map.clone()));
            let out = p.process(frame).unwrap();
            assert_eq!(out.rgb, &rgb[..], "{}", frame.format);
            assert_eq!(out.gray, &gray[..], "{}", frame.format);
            let ptr = out.gray.as_ptr();
            let g = p.process_gray(frame).unwrap();
            assert_eq!(g.gray, &gray[..], "{}", frame.format);
            assert_eq!(g.gray.as_ptr(), ptr, "corrected buffer reused");
        }
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, None).with_undistort(Some(map));
        let small = Frame::new(PixelFormat::Gray8, 20, 30, vec![0; 600]).unwrap();
        let e = p.process(&small).unwrap_err();
        assert!(
            e.to_string().contains("lens") && e.to_string().contains("20x30"),
            "{e}"
        );
        assert!(p.process_gray(&small).is_err());
        p.set_undistort(None);
        assert!(p.process(&small).is_ok() && p.undistort().is_none());
    }

    #[test]
    fn mismatches_are_errors() {
        let bayer = |w, h| {
            Frame::new(
                PixelFormat::Bayer8(BayerPattern::Rggb),
                w,
                h,
                vec![0; (w * h) as usize],
            )
            .unwrap()
        };
        let mut p = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat(16, 12, 1, 8)));
        let err = p.process(&bayer(16, 10)).unwrap_err();
        assert!(matches!(err, ImagingError::SizeMismatch { .. }), "{err}");
        assert!(err.to_string().contains("16x10"), "{err}");
        assert!(p.process_gray(&bayer(12, 12)).is_err());
        assert!(p.process(&bayer(16, 12)).is_ok());

        let mut p3 = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat(16, 12, 3, 9)));
        let err = p3.process(&bayer(16, 12)).unwrap_err();
        assert!(matches!(err, ImagingError::FlatFieldFormat { .. }), "{err}");

        let mut broken = bayer(16, 12);
        broken.data.pop();
        let err = FramePipeline::new(DemosaicMethod::Mhc, None)
            .process(&broken)
            .unwrap_err();
        assert!(matches!(err, ImagingError::BufferSize { .. }), "{err}");
    }
}
