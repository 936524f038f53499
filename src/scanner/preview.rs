//! What a paused engine converts for the live view and the histogram: a quarter of a Bayer
//! frame's sites, not the whole frame. Paused, nothing is mosaicked, and the live view is a
//! point-sampled downscale of at most the preview's size and the histogram a sample of every
//! fourth pixel; demosaicing all 1024x768 sites ten times a second for them was 3.8 % of a core
//! of the idle console (issue 16's budget for all of it is 10 %).
//!
//! The quarter frame keeps every other 2x2 Bayer cell in both directions (so its pattern is the
//! frame's) and goes through a pipeline like the engine's: the same demosaicing method and the
//! flat field's gains and dark values at the same sites. A lens map, a frame whose sides are not
//! multiples of four or a non-Bayer format take the full conversion, as does a preview larger
//! than half the frame.

use crate::imaging::{FlatField, Frame, FramePipeline, PixelFormat, ProcessedFrame};

/// The quarter-frame converter, its buffers and its copy of the engine's flat field.
#[derive(Default)]
pub(crate) struct PausedPreview {
    /// Built from the engine pipeline's method and flat field; `None` after a flat-field change.
    pipeline: Option<FramePipeline>,
    frame: Option<Frame>,
}

/// Every other 2x2 cell of a `w` x `h` plane of `channels` values per pixel, in both directions:
/// a `w/2` x `h/2` plane with the same Bayer phase.
fn quarter<T: Copy>(src: &[T], w: usize, h: usize, channels: usize, out: &mut Vec<T>) {
    out.clear();
    for y in (0..h).filter(|y| y % 4 < 2) {
        let row = &src[y * w * channels..(y + 1) * w * channels];
        for cell in row.chunks_exact(4 * channels) {
            out.extend_from_slice(&cell[..2 * channels]);
        }
    }
}

impl PausedPreview {
    /// The engine's flat field (or lens) changed: the next conversion rebuilds the pipeline.
    pub(crate) fn invalidate(&mut self) {
        self.pipeline = None;
    }

    /// The quarter frame of `frame`, converted as `full` would convert it; `None` when this
    /// frame needs the full conversion (see the module comment) or cannot be converted (the full
    /// conversion then rejects and counts it).
    pub(crate) fn convert(
        &mut self,
        full: &FramePipeline,
        frame: &Frame,
    ) -> Option<ProcessedFrame<'_>> {
        let PixelFormat::Bayer8(_) = frame.format else {
            return None;
        };
        let (w, h) = (frame.width as usize, frame.height as usize);
        if full.undistort().is_some()
            || w % 4 != 0
            || h % 4 != 0
            || w == 0
            || h == 0
            || frame.data.len() != w * h
        {
            return None;
        }
        if self.pipeline.is_none() {
            let flat = match full.flat_field() {
                None => None,
                Some(f) => Some(quarter_flat(f)?),
            };
            self.pipeline = Some(FramePipeline::new(full.method(), flat));
        }
        let small = self.frame.get_or_insert_with(|| Frame {
            format: frame.format,
            width: 0,
            height: 0,
            sequence: 0,
            timestamp: frame.timestamp,
            data: Vec::new(),
        });
        small.format = frame.format;
        small.width = frame.width / 2;
        small.height = frame.height / 2;
        small.sequence = frame.sequence;
        small.timestamp = frame.timestamp;
        quarter(&frame.data, w, h, 1, &mut small.data);
        let pipeline = self.pipeline.as_mut()?;
        pipeline.process(small).ok()
    }
}

/// The flat field at the quarter frame's sites; `None` if it does not fit (the full conversion
/// then says why).
fn quarter_flat(f: &FlatField) -> Option<FlatField> {
    let (w, h, c) = (f.width() as usize, f.height() as usize, f.channels());
    if w % 4 != 0 || h % 4 != 0 || f.gains().len() != w * h * c {
        return None;
    }
    let mut gains = Vec::with_capacity(w * h * c / 4);
    quarter(f.gains(), w, h, c, &mut gains);
    let dark = f.dark().map(|d| {
        let mut out = Vec::with_capacity(w * h * c / 4);
        quarter(d, w, h, c, &mut out);
        out
    });
    FlatField::from_fixed(f.width() / 2, f.height() / 2, c, gains, dark).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::{BayerPattern, DemosaicMethod};

    #[test]
    fn the_quarter_frame_keeps_whole_bayer_cells() {
        // Values name their site: 10 * y + x on an 8x4 frame.
        let src: Vec<u8> = (0..4)
            .flat_map(|y| (0..8).map(move |x| 10 * y + x))
            .collect();
        let mut out = Vec::new();
        quarter(&src, 8, 4, 1, &mut out);
        assert_eq!(out, vec![0, 1, 4, 5, 10, 11, 14, 15]);
        // Three values per pixel move together.
        let rgb: Vec<u8> = (0..8 * 4 * 3).map(|i| i as u8).collect();
        quarter(&rgb, 8, 4, 3, &mut out);
        assert_eq!(&out[..6], &[0, 1, 2, 3, 4, 5]);
        assert_eq!(&out[6..9], &[12, 13, 14]);
    }

    /// The quarter conversion equals converting the quarter frame with the quarter flat field,
    /// and each of its pixels shows what the full conversion shows of a flat scene.
    #[test]
    fn a_quarter_conversion_sees_the_frame_and_its_flat_field() {
        let (w, h) = (64u32, 48u32);
        let n = (w * h) as usize;
        // A flat grey scene behind a vignetting the flat field undoes.
        let gains: Vec<f32> = (0..n)
            .map(|i| 1.0 + (i % w as usize) as f32 / 128.0)
            .collect();
        let data: Vec<u8> = gains.iter().map(|g| (100.0 / g).round() as u8).collect();
        let flat = FlatField::from_gains(w, h, 1, &gains, None).unwrap();
        let frame = Frame {
            format: PixelFormat::Bayer8(BayerPattern::Rggb),
            width: w,
            height: h,
            sequence: 7,
            timestamp: std::time::Duration::ZERO,
            data,
        };
        let mut full = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat));
        let mut p = PausedPreview::default();
        let small = p
            .convert(&full, &frame)
            .expect("a Bayer frame of sides divisible by 4");
        assert_eq!((small.width, small.height), (w / 2, h / 2));
        let small_rgb = small.rgb.to_vec();
        let whole = full.process(&frame).unwrap();
        let mean = |rgb: &[u8]| rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len() as f64;
        // Flat-field corrected both ways: the scene's 100 within rounding.
        assert!(
            (mean(&small_rgb) - 100.0).abs() < 1.0,
            "{}",
            mean(&small_rgb)
        );
        assert!((mean(&small_rgb) - mean(whole.rgb)).abs() < 0.5);
        // A non-Bayer frame takes the full conversion.
        let gray = Frame {
            format: PixelFormat::Gray8,
            ..frame.clone()
        };
        assert!(p.convert(&full, &gray).is_none());
    }
}
