//! `brushcam calibrate linearity`: the response-linearity test (thesis sec. 5.7, Fig. 16) on
//! the white target. The shutter is doubled from a short start until the response saturates,
//! then the light level is stepped at a fixed shutter; each channel's mean response is fitted
//! ([`brushcam::calibration::linearity`]) and `linearity.csv` and `linearity.png` are written to
//! the output folder through `fsio` (never over existing files without `--force`).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{bail, Context};
use image::{Rgb, RgbImage};

use brushcam::calibration::linearity::{
    analyse, measure, shutter_sweep, LinearityReport, Sample, SweepOptions, CHANNEL_NAMES,
    DEFAULT_TOLERANCE,
};
use brushcam::device::camera::Feature;
use brushcam::device::light::{LightController, SegmentLevels};
use brushcam::fsio;
use brushcam::geometry::Pose;
use brushcam::scanner::calibration::RigCamera;
use brushcam::scanner::rig::{LockstepOptions, Rig};

#[derive(clap::Args)]
pub struct LinearityArgs {
    /// The simulated scanner (FO323C, or `webcam`) on its white target.
    #[arg(long, num_args = 0..=1, default_missing_value = "fo323c")]
    mock: Option<String>,
    /// Device configuration file (`configs/devices/*.toml`); put the scanner on a white target.
    #[arg(long, value_name = "DEVICES", conflicts_with = "mock")]
    config: Option<PathBuf>,
    /// Folder for linearity.csv and linearity.png.
    #[arg(long)]
    output: PathBuf,
    /// Replace linearity.csv and linearity.png if they exist.
    #[arg(long)]
    force: bool,
    /// The first exposure, microseconds; each step doubles it.
    #[arg(long, default_value_t = 50.0)]
    start_us: f64,
    /// Light level (0..15) of the four square segments during the shutter sweep.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u8).range(1..=15))]
    level: u8,
    /// Seed of the simulated scanner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

const CSV: &str = "linearity.csv";
const PNG: &str = "linearity.png";
/// Plot size in pixels.
pub const PLOT_W: u32 = 800;
pub const PLOT_H: u32 = 500;

pub fn run(args: &LinearityArgs) -> anyhow::Result<()> {
    if !(args.start_us.is_finite() && args.start_us > 0.0) {
        bail!("--start-us {}: expected a positive exposure", args.start_us);
    }
    let csv_path = args.output.join(CSV);
    let png_path = args.output.join(PNG);
    for p in [&csv_path, &png_path] {
        if p.exists() && !args.force {
            bail!("{} exists: pass --force to replace it", p.display());
        }
    }
    let lockstep = LockstepOptions {
        white: true,
        pty_light: None,
    };
    let mut rig = match (&args.mock, &args.config) {
        (Some(model), _) => Rig::lockstep_by_name(model, args.seed, &lockstep, None)?,
        (None, Some(path)) => Rig::from_config_lockstep(path, false, true)?,
        (None, None) => bail!("say which devices: --mock or --config DEVICES"),
    };
    if let Some(c) = &rig.mock {
        c.set_pose(Pose::new(1024.0, 1024.0, 0.0));
    }
    let level = args.level;
    rig.light
        .set_all(SegmentLevels::new(level, level, level, level, 0))
        .context("setting the lights")?;
    let options = SweepOptions {
        start_s: args.start_us * 1e-6,
        // A simulated camera renders on request: nothing is in flight after a change.
        settle_frames: if rig.mock.is_some() { 0 } else { 2 },
        ..SweepOptions::default()
    };
    let credits = RigCamera::credits_of(&rig);
    let mut camera = RigCamera::new(&mut rig.camera, credits);
    println!("shutter sweep at light level {level}:");
    let shutter = shutter_sweep(&mut camera, &options, &mut |s| {
        println!("  {}", sample_text(s))
    })?;
    let report = analyse(&shutter, DEFAULT_TOLERANCE)?;
    // The light steps at the longest shutter still on the line in every channel.
    let fixed = shutter
        .iter()
        .map(|s| s.x)
        .filter(|&x| {
            report
                .channels
                .iter()
                .flatten()
                .all(|f| f.onset.is_none_or(|o| x < o))
        })
        .fold(options.start_s, f64::max);
    camera.set_absolute(Feature::Shutter, fixed)?;
    drop(camera);
    println!("light steps at shutter {:.3} ms:", fixed * 1e3);
    let mut light = Vec::new();
    for l in 1..=15u8 {
        rig.light.set_all(SegmentLevels::new(l, l, l, l, 0))?;
        let credits = RigCamera::credits_of(&rig);
        let mut camera = RigCamera::new(&mut rig.camera, credits);
        let s = measure(
            &mut camera,
            options.settle_frames,
            options.average_frames,
            options.frame_timeout,
            f64::from(l),
        )?;
        println!("  {}", sample_text(&s));
        light.push(s);
    }
    let light_report = analyse(&light, DEFAULT_TOLERANCE);
    println!("shutter (s):");
    for l in report.lines("s") {
        println!("  {l}");
    }
    match &light_report {
        Ok(r) => {
            println!("light (level):");
            for l in r.lines("level") {
                println!("  {l}");
            }
        }
        Err(e) => println!("light steps not analysed: {e}"),
    }
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    fsio::write_atomic(
        &csv_path,
        csv(&shutter, &report, &light, light_report.as_ref().ok()).as_bytes(),
    )?;
    let png = plot(&shutter, &report);
    let mut bytes = Vec::new();
    png.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .context("encoding the plot")?;
    fsio::write_atomic(&png_path, &bytes)?;
    println!("wrote {} and {}", csv_path.display(), png_path.display());
    Ok(())
}

fn sample_text(s: &Sample) -> String {
    let m: Vec<String> = s
        .means
        .iter()
        .map(|m| m.map_or("-".into(), |v| format!("{v:6.1}")))
        .collect();
    format!("{:>10.6}  R {}  G {}  B {}", s.x, m[0], m[1], m[2])
}

/// The CSV: one row per sample (`sweep`, stimulus, the three means, the fitted line's value),
/// then one `fit` row per sweep and channel (slope, intercept, onset, saturation).
pub fn csv(
    shutter: &[Sample],
    report: &LinearityReport,
    light: &[Sample],
    light_report: Option<&LinearityReport>,
) -> String {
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
