//! A frame's luma as a linear `f32` plane: what the relief work (per-light flat fields in the
//! calibration, the sets of [`crate::scanner::relief`]) measures, whatever the camera's format.

use super::{DemosaicMethod, Demosaicer, Frame, ImagingError, PixelFormat};

/// A frame's luma as `f32` (0..=255): gray as is, Bayer demosaiced (bilinear) to gray, RGB the
/// mean of the three, YUV420P its Y plane back to full range.
pub fn frame_luma(frame: &Frame, demosaicer: &mut Demosaicer) -> Result<Vec<f32>, ImagingError> {
    let (w, h) = (frame.width, frame.height);
    let n = w as usize * h as usize;
    match frame.format {
        PixelFormat::Gray8 => Ok(frame.data[..n.min(frame.data.len())]
            .iter()
            .map(|&v| v as f32)
            .collect()),
        PixelFormat::Bayer8(p) => {
            let mut g = vec![0u8; n];
            demosaicer.demosaic_gray(&frame.data, w, h, p, &mut g)?;
            Ok(g.into_iter().map(|v| v as f32).collect())
        }
        PixelFormat::Rgb8 => Ok(frame
            .data
            .chunks_exact(3)
            .map(|c| (c[0] as f32 + c[1] as f32 + c[2] as f32) / 3.0)
            .collect()),
        PixelFormat::Yuv420p => Ok(frame.data[..n.min(frame.data.len())]
            .iter()
            .map(|&y| ((y as f32 - 16.0) * 255.0 / 219.0).max(0.0))
            .collect()),
    }
}

/// A demosaicer for [`frame_luma`].
pub fn luma_demosaicer() -> Demosaicer {
    Demosaicer::new(DemosaicMethod::Bilinear)
}
