//! `brushcam simulate`: renders a simulated scan into a sequence folder with its truth.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{bail, Context};
use brushcam::geometry::Pose;
use brushcam::sequence::{SequenceInfo, SequenceWriter};
use brushcam::sim::{
    path, CameraModel, LightLevels, Renderer, Scan, SensorModel, SensorSettings, Surface,
};
use rand::{Rng, SeedableRng};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PathKind {
    /// Serpentine raster sweep (756 frames over about 3.6 x 2.5 views).
    Raster,
    /// Closed loop returning exactly to the start (400 frames).
    Loop,
    /// Camera held still (300 frames).
    Stationary,
    /// Straight run, speed 2 -> --max-speed px/frame (240 frames).
    Speedramp,
    /// Rotation rate 0 -> 5 deg/frame at 2 px/frame (300 frames).
    Rotate,
    /// Figure-eight, for the webcam (600 frames).
    Figure8,
    /// Held still for 10 frames, then straight on at --max-speed px/frame from one frame to the
    /// next: a start from standstill (60 frames).
    Start,
    /// 8 px/frame, a burst to --max-speed px/frame within 3 frames, held 6 frames, and back
    /// (52 frames).
    Burst,
}

/// Most frames one `simulate` run renders (a sequence of 1024x768 frames this long is 80 GB).
const MAX_FRAMES: u64 = 100_000;

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// Camera path.
    #[arg(long, value_enum)]
    path: PathKind,
    /// Surface image (PNG, JPEG, TIFF); default: the generated printed-paper surface.
    #[arg(long)]
    surface: Option<PathBuf>,
    /// Camera pixels per image pixel; default: camera px/mm / 18 (an image at the scanner's
    /// 18 px/mm, like ../shared/surfaces/printed_page_457dpi.png). A small photograph needs a
    /// larger scale to hold the whole path: `--camera webcam_barrel --path figure8 --surface
    /// grace_hopper.jpg --scale 2` keeps the figure-eight on the print (issue 8's webcam row).
    #[arg(long)]
    scale: Option<f64>,
    /// Number of frames (default: the path's own), at least 2. The path keeps its speed: a raster
    /// fits its rows to the frames, a loop or figure-eight grows or shrinks with them, a ramp
    /// spans the same speeds.
    #[arg(long, value_parser = clap::value_parser!(u64).range(2..=MAX_FRAMES))]
    frames: Option<u64>,
    /// Camera model: fo323c (1024x768 Bayer RGGB), webcam (320x240 YUV420P) or webcam_barrel
    /// (the webcam with k1 = -0.06 barrel distortion, written to the [lens] table).
    #[arg(long, default_value = "fo323c")]
    camera: String,
    /// Seed of the surface, the path jitter and the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also render this many white-target frames at different positions into white/.
    #[arg(long, default_value_t = 0)]
    white: usize,
    /// Final speed of the speed ramp, px/frame.
    #[arg(long, default_value_t = 60.0)]
    max_speed: f64,
    /// Render without motion blur.
    #[arg(long)]
    no_blur: bool,
    /// Output sequence folder.
    #[arg(long)]
    output: PathBuf,
    /// Write into a non-empty output folder (replaces its frames, white frames and truth.csv only).
    #[arg(long)]
    force: bool,
}

pub fn run(args: SimulateArgs) -> anyhow::Result<ExitCode> {
    let camera = CameraModel::by_name(&args.camera).with_context(|| {
        format!(
            "unknown camera {:?} (expected fo323c, webcam or webcam_barrel)",
            args.camera
        )
    })?;
    if args.output.exists() {
        let non_empty = std::fs::read_dir(&args.output)
            .with_context(|| format!("reading {}", args.output.display()))?
            .next()
            .is_some();
        if non_empty && !args.force {
            bail!(
                "{} is not empty; refusing to overwrite (pass --force to replace its frames)",
                args.output.display()
            );
        }
    }
    let surface = match &args.surface {
        Some(p) => {
            let scale = args.scale.unwrap_or(camera.px_per_mm / 18.0);
            Surface::from_image_file(p, scale)?
        }
        None => {
            if args.scale.is_some() {
                tracing::warn!(
                    "--scale applies to --surface images; the builtin surface is at scale 1"
                );
            }
            Surface::builtin(args.seed)
        }
    };
    let surface = Arc::new(surface);
    let centre = surface.world_centre();
    let poses = make_path(&args, &camera, centre);
    if poses.is_empty() {
        bail!("the path has no frames");
    }
    warn_off_surface(&poses, &camera, surface.world_size());

    let info = SequenceInfo {
        width: camera.width,
        height: camera.height,
        pixel_format: camera.format,
        fps: camera.fps,
        px_per_mm: Some(camera.px_per_mm),
        lens: camera.lens.map(Into::into),
    };
    let mut writer = if args.force {
        SequenceWriter::create_overwriting(&args.output, &info)?
    } else {
        SequenceWriter::create(&args.output, &info)?
    };
    let settings = SensorSettings::default();
    let lights = LightLevels::default();
    let sensor = SensorModel::default();

    let total = poses.len() + args.white;
    let bar = super::progress::bar(total as u64, "frames");
    bar.set_message("frames");
    let renderer = Renderer::new(surface, camera.clone(), sensor.clone(), args.seed);
    let mut scan = Scan::new(renderer, poses, settings, lights);
    if args.no_blur {
        scan = scan.without_motion_blur();
    }
    writer.write_truth(scan.truth())?;
    for (frame, _) in scan {
        writer.write_frame(&frame)?;
        bar.inc(1);
    }

    if args.white > 0 {
        bar.set_message("white");
        let white = Arc::new(Surface::white_paper(args.seed.wrapping_add(1)));
        let (ww, wh) = white.world_size();
        let mut r = Renderer::new(white, camera.clone(), sensor, args.seed.wrapping_add(2));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed.wrapping_add(3));
        for _ in 0..args.white {
            // Different positions, so the paper's own texture averages away in the flat field.
            let pose = Pose::new(rng.gen_range(0.0..ww), rng.gen_range(0.0..wh), 0.0);
            writer.write_white(&r.render(pose, None, &settings, &lights))?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    println!(
        "wrote {} frames{} of a {} {} path to {} (truth.csv: frame 0 = (0, 0, 0))",
        writer.len(),
        if args.white > 0 {
            format!(" and {} white-target frames", args.white)
        } else {
            String::new()
        },
        camera.name,
        format!("{:?}", args.path).to_lowercase(),
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Warns when the camera's view leaves the surface somewhere on the path (a long `--frames` on
/// a loop, a small photograph): those frames show the blank beyond the edge.
fn warn_off_surface(poses: &[Pose], camera: &CameraModel, (w, h): (f64, f64)) {
    let r = 0.5 * (camera.width as f64).hypot(camera.height as f64);
    let off = poses
        .iter()
        .filter(|p| p.x < r || p.y < r || p.x > w - r || p.y > h - r)
        .count();
    if off > 0 {
        tracing::warn!(
            "{off} of {} frames see past the surface's edge ({w:.0} x {h:.0} px); fewer --frames \
             or a larger surface keep the view on it",
            poses.len()
        );
    }
}

fn make_path(args: &SimulateArgs, camera: &CameraModel, centre: (f64, f64)) -> Vec<Pose> {
    let view = (camera.width, camera.height);
    let seed = args.seed;
    let frames = args.frames.map(|n| n as usize);
    // A closed path walked in more (fewer) frames is made larger (smaller) in proportion, so its
    // speed per frame stays the path's own instead of the loop being squeezed into N frames.
    let stretch = |default: usize| match frames {
        Some(n) => (n.max(2) - 1) as f64 / (default.max(2) - 1) as f64,
        None => 1.0,
    };
    match args.path {
        PathKind::Raster => {
            let d = path::Raster::default();
            path::raster(&path::Raster {
                frames: frames.unwrap_or(d.frames),
                view,
                centre,
                seed,
                ..d
            })
        }
        PathKind::Loop => {
            let d = path::ClosedLoop::default();
            // The default loop is sized for the FO323C; scale it with the frame width.
            let k = camera.width as f64 / 1024.0;
            path::closed_loop(&path::ClosedLoop {
                frames: frames.unwrap_or(d.frames),
                radius_x: d.radius_x * k * stretch(d.frames),
                radius_y: d.radius_y * k * stretch(d.frames),
                wobble_px: d.wobble_px * k * stretch(d.frames),
                centre,
                seed,
                ..d
            })
        }
        PathKind::Stationary => path::stationary(frames.unwrap_or(300), centre),
        PathKind::Speedramp => {
            let d = path::SpeedRamp::default();
            path::speed_ramp(&path::SpeedRamp {
                frames: frames.unwrap_or(d.frames),
                end_speed: args.max_speed,
                centre,
                seed,
                ..d
            })
        }
        PathKind::Rotate => {
            let d = path::RotationRamp::default();
            path::rotation_ramp(&path::RotationRamp {
                frames: frames.unwrap_or(d.frames),
                centre,
                ..d
            })
        }
        PathKind::Start => {
            let frames = frames.unwrap_or(60).max(11);
            path::straight_run(&path::StraightRun {
                centre,
                seed,
                ..path::StraightRun::from_standstill(10, args.max_speed, frames - 10)
            })
        }
        PathKind::Burst => path::straight_run(&path::StraightRun {
            centre,
            seed,
            ..path::StraightRun::burst(8.0, args.max_speed, 3, 6, 15, 25)
        }),
        PathKind::Figure8 => {
            let d = path::FigureEight::default();
            let k = camera.width as f64 / 320.0;
            path::figure_eight(&path::FigureEight {
                frames: frames.unwrap_or(d.frames),
                half_width: d.half_width * k * stretch(d.frames),
                half_height: d.half_height * k * stretch(d.frames),
                centre,
                seed,
                ..d
            })
        }
    }
}
