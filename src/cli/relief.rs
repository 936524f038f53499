//! `brushcam relief`: a relief map of the sheet under the head, on the simulated scanner: the
//! white target first (flat fields per light), then the sheet; stop and go (a set at rest) or a
//! strobed run (per-direction mosaics). Writes 16-bit PNGs with px/mm into the output folder.
//! With `--profile`, a calibration whose directional step ran supplies the flat fields and light
//! positions (and the shutter and gain they hold for) and no white frames are taken.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use brushcam::device::camera::Camera;
use brushcam::scanner::relief::{
    calibrate_lights, capture_at_rest, capture_strobed, export_maps, export_strobed,
    profile_capture, solve_set, strobed_files, strobed_relief, CaptureOptions, MockReliefRig,
};

#[derive(clap::Args)]
pub struct ReliefArgs {
    /// Use the simulated scanner (the only rig this command drives so far).
    #[arg(long)]
    mock: bool,
    /// Output folder (created): albedo.png, height.png, normals.png, shaded.png, relief.toml.
    #[arg(long, value_name = "DIR")]
    output: PathBuf,
    /// Take the set while moving, lights strobed frame by frame, over N frames (8 to 600: every
    /// frame of the run is held until the mosaics are built).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(8..=600))]
    strobed: Option<u32>,
    /// Also take the ring light on its own.
    #[arg(long)]
    ring: bool,
    /// White-target frames per light for the flat fields (1 to 64).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    white_frames: u32,
    /// A calibration profile (its folder or TOML file): its per-light flat fields and light
    /// positions are used when its directional step ran, instead of white frames taken now.
    #[arg(long, value_name = "PATH")]
    profile: Option<PathBuf>,
    /// Replace maps already in the output folder.
    #[arg(long)]
    force: bool,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// What `export_maps` writes into the output folder.
const MAPS: [&str; 5] = brushcam::scanner::relief::MAP_FILES;

pub fn run(args: ReliefArgs) -> anyhow::Result<ExitCode> {
    if !args.mock {
        anyhow::bail!("brushcam relief drives the simulated scanner only so far: pass --mock");
    }
    super::remove_temporaries_on_signal();
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("creating {}", args.output.display()))?;
    // Maps already there are refused before the capture, not replaced after it.
    let mut outputs: Vec<PathBuf> = MAPS.iter().map(|f| args.output.join(f)).collect();
    if args.strobed.is_some() {
        // Each light's mosaic of the run and the canvas's maps too.
        outputs.extend(strobed_files().iter().map(|f| args.output.join(f)));
    }
    let refs: Vec<&std::path::Path> = outputs.iter().map(|p| p.as_path()).collect();
    brushcam::fsio::check_distinct_outputs(&refs, &brushcam::fsio::Inputs::default(), args.force)
        .map_err(|e| match e {
        brushcam::fsio::OutputError::Exists { .. } => {
            anyhow::anyhow!("{e}; pass --force to replace the maps")
        }
        e => e.into(),
    })?;
    let mut rig = MockReliefRig::new(1600, 1200, args.seed)?;
    let mut cam = rig.control.camera();
    cam.start()?;
    let mut opts = CaptureOptions {
        ring: args.ring,
        ..CaptureOptions::default()
    };
    let stored = match &args.profile {
        None => None,
        Some(p) => {
            let profile = brushcam::calibration::CalibrationProfile::load(p)
                .with_context(|| format!("loading the calibration profile {}", p.display()))?;
            // The stored fields are per frame pixel: a profile of another camera mode is refused
            // before anything is changed on the camera.
            if let Some(l) = profile.directional.first() {
                if (l.flat.width, l.flat.height) != (1024, 768) {
                    anyhow::bail!(
                        "the profile {} holds {}x{} light fields; the camera takes 1024x768 frames",
                        p.display(),
                        l.flat.width,
                        l.flat.height
                    );
                }
            }
            let stored = profile_capture(&profile, &mut cam, &opts)?;
            match &stored {
                Some((lights, _)) => println!(
                    "relief: using the profile's flat fields and positions of {} lights ({}); no white frames taken",
                    lights.len(),
                    p.display()
                ),
                None => println!(
                    "relief: the profile {} has no directional calibration; taking white frames",
                    p.display()
                ),
            }
            stored
        }
    };
    let cal = match stored {
        Some((lights, o)) => {
            opts = o;
            lights
        }
        None => {
            rig.show(true);
            let nominal = brushcam::sim::relief::segment_sources(1024, 768);
            let cal = calibrate_lights(
                &mut cam,
                &mut rig.light,
                &opts,
                args.white_frames as usize,
                Some(nominal),
            )?;
            rig.show(false);
            cal
        }
    };
    let mut mosaics = None;
    let (used, in_set, maps) = match args.strobed {
        None => {
            let set = capture_at_rest(&mut cam, &mut rig.light, &opts)?;
            let maps = solve_set(&set, &cal)?;
            (set.frames_used, set.frames_in_set, maps)
        }
        Some(n) => {
            let n = n as usize;
            let (cx, cy) = rig.sheet.world_centre();
            rig.control.set_path(Box::new(move |k| {
                brushcam::geometry::Pose::new(cx - 100.0 + 2.0 * k as f64, cy, 0.0)
            }));
            let frames = capture_strobed(&mut cam, &mut rig.light, &opts, n.max(8))?;
            let (maps, m, canvas) = strobed_relief(&frames, 1024, 768, &cal)?;
            mosaics = Some((m, canvas));
            (frames.len() as u32, frames.len() as u32, maps)
        }
    };
    export_maps(&maps, &args.output, 18.0)?;
    if let Some((m, canvas)) = &mosaics {
        let written = export_strobed(m, canvas, &args.output, 18.0)?;
        println!(
            "relief: {} per-light mosaics and the albedo, normal and height mosaics of {}x{} px (the run's canvas)",
            written.len(),
            m.width,
            m.height
        );
    }
    println!(
        "relief: {} frames ({} in the set), {:.2} s at 30 fr/s; wrote {}",
        used,
        in_set,
        used as f64 / 30.0,
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}
