//! The linearity test's files (issue 15 point 3): `linearity.csv` (every sample, the fitted
//! line's value beside it, then one row per sweep and channel with slope, intercept, onset and
//! saturation) and `linearity.png` (the shutter sweep drawn: log2 exposure across, DN up), both
//! through [`crate::fsio`] and never over existing files unless asked. Shared by `brushcam
//! calibrate linearity`, the script step and the console's overlay.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use crate::calibration::linearity::{LinearityReport, Sample, CHANNEL_NAMES};

/// File names in the output folder.
pub const CSV: &str = "linearity.csv";
pub const PNG: &str = "linearity.png";
/// Plot size in pixels.
pub const PLOT_W: u32 = 800;
pub const PLOT_H: u32 = 500;

/// Errors writing the files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinearityOutputError {
    #[error("{}: exists (replace it with --force, or choose another folder)", .0.display())]
    Exists(PathBuf),
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    #[error(transparent)]
    Fs(#[from] crate::fsio::FsError),
}

/// What a run measured, as the files record it.
#[derive(Debug, Clone, Copy)]
pub struct LinearityData<'a> {
    pub shutter: &'a [Sample],
    pub report: &'a LinearityReport,
    pub light: &'a [Sample],
    pub light_report: Option<&'a LinearityReport>,
}

/// The two files in `dir`.
pub fn paths(dir: &Path) -> [PathBuf; 2] {
    [dir.join(CSV), dir.join(PNG)]
}

/// Refuses existing files unless `force`: called before the run, so nothing is measured for a
/// folder that would be refused afterwards.
pub fn check(dir: &Path, force: bool) -> Result<(), LinearityOutputError> {
    for p in paths(dir) {
        if p.exists() && !force {
            return Err(LinearityOutputError::Exists(p));
        }
    }
    Ok(())
}

/// Writes both files into `dir` (created if missing); their paths.
pub fn write(
    dir: &Path,
    data: &LinearityData<'_>,
    force: bool,
) -> Result<[PathBuf; 2], LinearityOutputError> {
    check(dir, force)?;
    std::fs::create_dir_all(dir).map_err(|e| LinearityOutputError::Io {
        path: dir.to_path_buf(),
        message: format!("creating the folder: {e}"),
    })?;
    let [csv_path, png_path] = paths(dir);
    crate::fsio::write_atomic(&csv_path, csv(data).as_bytes())?;
    let mut bytes = Vec::new();
    plot(data.shutter, data.report)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| LinearityOutputError::Io {
            path: png_path.clone(),
            message: format!("encoding the plot: {e}"),
        })?;
    crate::fsio::write_atomic(&png_path, &bytes)?;
    Ok([csv_path, png_path])
}

/// The CSV: one row per sample (`sweep`, stimulus, the three means, the fitted line's value),
/// then one `fit` row per sweep and channel (slope, intercept, onset, saturation).
pub fn csv(data: &LinearityData<'_>) -> String {
    let LinearityData {
        shutter,
        report,
        light,
        light_report,
    } = *data;
    let mut out = String::from("sweep,x,red,green,blue,line_red,line_green,line_blue\n");
    let cell = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
    for (name, samples, rep) in [
        ("shutter_s", shutter, Some(report)),
        ("light_level", light, light_report),
    ] {
        for s in samples {
            let lines: Vec<String> = (0..3)
                .map(|c| cell(rep.and_then(|r| r.channels[c]).map(|f| f.line(s.x))))
                .collect();
            let _ = writeln!(
                out,
                "{name},{},{},{},{},{}",
                s.x,
                cell(s.means[0]),
                cell(s.means[1]),
                cell(s.means[2]),
                lines.join(",")
            );
        }
    }
    out.push_str("\nfit,sweep,channel,slope,intercept,onset,saturation,plateau,tolerance\n");
    for (name, rep) in [("shutter_s", Some(report)), ("light_level", light_report)] {
        let Some(rep) = rep else { continue };
        for (c, f) in rep.channels.iter().enumerate() {
            let Some(f) = f else { continue };
            let _ = writeln!(
                out,
                "fit,{name},{},{},{},{},{},{},{}",
                CHANNEL_NAMES[c],
                f.slope,
                f.intercept,
                f.onset.map_or(String::new(), |v| v.to_string()),
                f.saturation.map_or(String::new(), |v| v.to_string()),
                f.plateau,
                rep.tolerance
            );
        }
    }
    out
}

/// The plot of the shutter sweep: log2 exposure across, 0..255 DN up; per channel its measured
/// polyline, its fitted line (lighter), a tall tick at the onset and a cross at saturation.
pub fn plot(samples: &[Sample], report: &LinearityReport) -> RgbImage {
    let mut img = RgbImage::from_pixel(PLOT_W, PLOT_H, Rgb([255, 255, 255]));
    let (l, r, t, b) = (60.0f32, PLOT_W as f32 - 20.0, 20.0f32, PLOT_H as f32 - 40.0);
    let axis = Rgb([0, 0, 0]);
    draw_line_segment_mut(&mut img, (l, b), (r, b), axis);
    draw_line_segment_mut(&mut img, (l, b), (l, t), axis);
    let xs: Vec<f64> = samples.iter().map(|s| s.x.log2()).collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, z), &v| (a.min(v), z.max(v)));
    let span = (x1 - x0).max(1e-9);
    let px = |x: f64| l + ((x.log2() - x0) / span) as f32 * (r - l);
    let py = |y: f64| b - (y.clamp(0.0, 255.0) / 255.0) as f32 * (b - t);
    // Ticks: one per doubling across, one per 50 DN up.
    for &x in &xs {
        let xp = l + ((x - x0) / span) as f32 * (r - l);
        draw_line_segment_mut(&mut img, (xp, b), (xp, b + 6.0), axis);
    }
    for dn in (0..=250).step_by(50) {
        let yp = py(dn as f64);
        draw_line_segment_mut(&mut img, (l - 6.0, yp), (l, yp), axis);
        draw_line_segment_mut(&mut img, (l, yp), (r, yp), Rgb([230, 230, 230]));
    }
    let colours = [Rgb([220, 30, 30]), Rgb([20, 160, 40]), Rgb([30, 60, 220])];
    let light = |c: Rgb<u8>| Rgb(c.0.map(|v| ((v as u16 + 2 * 255) / 3) as u8));
    for (c, fit) in report.channels.iter().enumerate() {
        let Some(fit) = fit else { continue };
        let colour = colours[c];
        // The line, evaluated densely (it is a curve on a log axis).
        let steps = 200;
        let mut prev: Option<(f32, f32)> = None;
        for k in 0..=steps {
            let x = 2f64.powf(x0 + span * k as f64 / steps as f64);
            let p = (px(x), py(fit.line(x)));
            if let Some(q) = prev {
                draw_line_segment_mut(&mut img, q, p, light(colour));
            }
            prev = Some(p);
        }
        let pts: Vec<(f32, f32)> = samples
            .iter()
            .filter_map(|s| s.means[c].map(|m| (px(s.x), py(m))))
            .collect();
        for w in pts.windows(2) {
            draw_line_segment_mut(&mut img, w[0], w[1], colour);
        }
        if let Some(o) = fit.onset {
            let xp = px(o);
            draw_line_segment_mut(&mut img, (xp, t), (xp, b), colour);
        }
        if let Some(s) = fit.saturation {
            let y = samples
                .iter()
                .find(|p| p.x == s)
                .and_then(|p| p.means[c])
                .unwrap_or(fit.plateau);
            let (xp, yp) = (px(s), py(y));
            draw_line_segment_mut(&mut img, (xp - 6.0, yp - 6.0), (xp + 6.0, yp + 6.0), colour);
            draw_line_segment_mut(&mut img, (xp - 6.0, yp + 6.0), (xp + 6.0, yp - 6.0), colour);
        }
    }
    img
}

/// A straight segment, one pixel wide, stepped along its longer side (the `image` crate draws
/// no lines itself).
fn draw_line_segment_mut(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), colour: Rgb<u8>) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let n = dx.abs().max(dy.abs()).ceil().max(1.0) as u32;
    for k in 0..=n {
        let t = k as f32 / n as f32;
        let (x, y) = ((a.0 + t * dx).round(), (a.1 + t * dy).round());
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, colour);
        }
    }
}
