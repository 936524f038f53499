//! The whole `brushcam mosaic` run as a user times it, in-process: a simulated 1024x768 RGGB
//! raster (three overlapping rows, 756 frames) with 16 white frames in a sequence folder, then
//! the flat field from the white frames, read and decode, demosaic and flat field, register,
//! paste, and the PNG written, once sequentially and once pipelined on both cores, in the same
//! run. Prints frames/s of the whole run, the per-stage split and the pipelined/sequential ratio,
//! and checks that both runs gave the same poses and the same PNG bytes.
//!
//! `cargo bench --profile test --bench wholerun`. Environment: `WHOLERUN_FRAMES` (default 756;
//! fewer for a quick run), `WHOLERUN_DIR` (where the sequence is rendered once and kept for the
//! next run; default `brushcam-wholerun-<frames>` in the system temporary folder).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use brushcam::calibration::flatfield::Normalisation;
use brushcam::calibration::{flat_field_from_white_frames, FlatFieldOptions};
use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig};
use brushcam::scanner::batch::{run_sequence, RunMode, RunObserver, RunTimes};
use brushcam::scanner::{ScanStep, ScannerError, StepOutcome};
use brushcam::sequence::{Sequence, SequenceError};

/// White-target frames the flat field is built from, as a recording has them.
const WHITE_FRAMES: usize = 16;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Renders the sequence with `brushcam simulate` unless `dir` has it from an earlier run.
fn ensure_sequence(dir: &Path, frames: u64) -> anyhow::Result<()> {
    let done = dir.join(".wholerun-complete");
    if done.is_file() {
        return Ok(());
    }
    println!(
        "wholerun: rendering {frames} frames and {WHITE_FRAMES} white frames into {} (once)",
        dir.display()
    );
    let t = Instant::now();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_brushcam"))
        .args(["simulate", "--path", "raster", "--force", "--frames"])
        .arg(frames.to_string())
        .arg("--white")
        .arg(WHITE_FRAMES.to_string())
        .arg("--output")
        .arg(dir)
        .status()
        .context("running brushcam simulate")?;
    if !status.success() {
        bail!("brushcam simulate failed: {status}");
    }
    std::fs::write(&done, b"")?;
    println!("wholerun: rendered in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}

/// Poses of the run, and a check that every frame was mosaicked.
#[derive(Default)]
struct Poses(Vec<Pose>);

impl RunObserver for Poses {
    fn unreadable(
        &mut self,
        k: usize,
        e: &SequenceError,
        _: &ScanStep,
    ) -> Result<(), ScannerError> {
        Err(ScannerError::Sink {
            message: format!("frame {k}: {e}"),
        })
    }
    fn outcome(&mut self, k: usize, o: StepOutcome, _: &ScanStep) -> Result<(), ScannerError> {
        match o {
            StepOutcome::Processed(r) => {
                self.0.push(r.pose);
                Ok(())
            }
            o => Err(ScannerError::Sink {
                message: format!("frame {k}: {o:?}"),
            }),
        }
    }
}

/// One whole run: what `brushcam mosaic --input DIR --output OUT.png` does.
struct Run {
    flat: Duration,
    times: RunTimes,
    png: Duration,
    total: Duration,
    poses: Vec<Pose>,
    /// CPU time of the run, every thread.
    cpu: Duration,
    /// CPU time of the frame loop alone, every thread (on a loaded machine the stages' busy
    /// times include preemption; this does not).
    loop_cpu: Duration,
    png_bytes: u64,
    size: (u32, u32),
}

fn whole_run(seq: &Sequence, mode: RunMode, out: &Path) -> anyhow::Result<Run> {
    let started = Instant::now();
    let cpu0 = process_cpu();
    let info = seq.info().clone();
    // The flat field as `brushcam mosaic` builds it from white/.
    let whites = seq.white_frames().collect::<Result<Vec<_>, _>>()?;
    let options = FlatFieldOptions {
        max_same_position_correlation: None,
        normalisation: Normalisation::Neutral,
        ..Default::default()
    };
    let (flat, _) = flat_field_from_white_frames(&whites, &options)?;
    let flat_time = started.elapsed();
    let pipeline = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat));
    let engine = Engine::new(EngineConfig::default(), info.width, info.height)?;
    let mut step = ScanStep::new(engine, pipeline);
    let spill_dir = out.parent().unwrap_or(Path::new("."));
    brushcam::session::spill::spill_to(
        step.engine_mut().canvas_mut(),
        spill_dir,
        brushcam::session::spill::DEFAULT_RESIDENT_BYTES,
    )?;
    let mut poses = Poses::default();
    let loop_cpu0 = process_cpu();
    let times = run_sequence(seq, &mut step, mode, &mut poses)?;
    let loop_cpu = process_cpu().saturating_sub(loop_cpu0);
    let t = Instant::now();
    let mut file = brushcam::fsio::AtomicFile::create(out)?;
    let size = brushcam::output::encode_mosaic(step.canvas(), &mut file, info.px_per_mm)?;
    file.commit()?;
    let png = t.elapsed();
    Ok(Run {
        flat: flat_time,
        times,
        png,
        total: started.elapsed(),
        cpu: process_cpu().saturating_sub(cpu0),
        loop_cpu,
        poses: poses.0,
        png_bytes: std::fs::metadata(out)?.len(),
        size,
    })
}

/// CPU time of the whole process so far (user + system, every thread), from getrusage.
fn process_cpu() -> Duration {
    // SAFETY: getrusage writes into the zeroed struct it is given; RUSAGE_SELF is always valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    if rc != 0 {
        return Duration::ZERO;
    }
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn ms_per_frame(d: Duration, n: usize) -> f64 {
    d.as_secs_f64() * 1e3 / n.max(1) as f64
}

fn report(name: &str, r: &Run) {
    let n = r.times.frames;
    let t = &r.times;
    println!(
        "{name}: {n} frames in {:.2} s = {:.1} frames/s whole run (loop alone {:.1} frames/s); flat field {:.3} s, PNG {}x{} {:.3} s ({:.1} MiB)",
        r.total.as_secs_f64(),
        n as f64 / r.total.as_secs_f64(),
        n as f64 / t.wall.as_secs_f64(),
        r.flat.as_secs_f64(),
        r.size.0,
        r.size.1,
        r.png.as_secs_f64(),
        r.png_bytes as f64 / (1u64 << 20) as f64
    );
    println!(
        "  CPU {:.2} s ({:.2} cores busy on average), frame loop {:.3} ms CPU a frame; flat field {:.1} ms/white frame",
        r.cpu.as_secs_f64(),
        r.cpu.as_secs_f64() / r.total.as_secs_f64(),
        ms_per_frame(r.loop_cpu, n),
        r.flat.as_secs_f64() * 1e3 / WHITE_FRAMES as f64
    );
    println!(
        "  stage busy time per frame: read+decode {:.3} ms, demosaic+flat {:.3} ms, register {:.3} ms, paste {:.3} ms; loop wall {:.3} ms",
        ms_per_frame(t.read, n),
        ms_per_frame(t.convert, n),
        ms_per_frame(t.register, n),
        ms_per_frame(t.paste, n),
        ms_per_frame(t.wall, n),
    );
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; a filter that is not ours means another bench was asked for.
    if std::env::args()
        .skip(1)
        .any(|a| !a.starts_with('-') && a != "wholerun")
    {
        return Ok(());
    }
    let frames = env_or("WHOLERUN_FRAMES", 756);
    let dir = std::env::var_os("WHOLERUN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join(format!("brushcam-wholerun-{frames}")));
    ensure_sequence(&dir, frames)?;
    let seq = Sequence::open(&dir)?;
    let out_dir = tempfile::tempdir()?;
    // Each mode's files read once before, so that neither run pays for a cold page cache.
    for k in 0..seq.len() {
        std::hint::black_box(seq.frame(k)?);
    }
    let sequential = whole_run(&seq, RunMode::Sequential, &out_dir.path().join("seq.png"))?;
    report("sequential", &sequential);
    let pipelined = whole_run(&seq, RunMode::Pipelined, &out_dir.path().join("pipe.png"))?;
    report("pipelined", &pipelined);
    println!(
        "pipelined / sequential: {:.2}x whole run, {:.2}x the frame loop",
        sequential.total.as_secs_f64() / pipelined.total.as_secs_f64(),
        sequential.times.wall.as_secs_f64() / pipelined.times.wall.as_secs_f64()
    );
    let same_png = std::fs::read(out_dir.path().join("seq.png"))?
        == std::fs::read(out_dir.path().join("pipe.png"))?;
    if sequential.poses != pipelined.poses || !same_png {
        bail!(
            "the pipelined run differs from the sequential one (poses equal: {}, PNG equal: {same_png})",
            sequential.poses == pipelined.poses
        );
    }
    println!(
        "identical: {} poses and the PNG bytes",
        sequential.poses.len()
    );
    Ok(())
}
