//! Live capture-to-preview latency: the simulated FO323C (1024x768 RGGB, paced at 30 fr/s) on a
//! raster over the builtin surface, a capture thread handing frames to the console's engine
//! thread ([`EngineHandle`], the same drop-oldest queue and preview snapshot the console reads),
//! and a reader polling the preview snapshot every millisecond as a console's draw loop would.
//! A frame's paste is visible when the first snapshot whose report is that frame or a later one
//! arrives (a snapshot shows the whole mosaic so far). Prints p50, p99 and max of capture ->
//! visible, the frames dropped on the way, and the CPU the process and the camera thread used
//! (getrusage and the thread CPU clock), as a fraction of one core.
//!
//! `cargo bench --profile test --bench live`. Environment: `LIVE_SECONDS` (default 20).

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use brushcam::device::camera::mock::fixed_lights;
use brushcam::device::camera::{Camera, MockControl, MockSpec};
use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig};
use brushcam::scanner::live::EngineHandle;
use brushcam::sim::{LightLevels, SensorModel, Surface};

fn process_cpu() -> Duration {
    // SAFETY: getrusage writes into the zeroed struct it is given; RUSAGE_SELF is always valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return Duration::ZERO;
    }
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write into; the clock id is a constant Linux knows.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
        return Duration::ZERO;
    }
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((p * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
}

fn main() -> anyhow::Result<()> {
    if std::env::args()
        .skip(1)
        .any(|a| !a.starts_with('-') && a != "live")
    {
        return Ok(());
    }
    let seconds: u64 = std::env::var("LIVE_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let surface = Arc::new(Surface::builtin(1));
    let (cx, cy) = surface.world_centre();
    let mut spec = MockSpec::fo323c();
    spec.paced = true;
    let control = MockControl::simulated(
        spec,
        surface,
        SensorModel::default(),
        1,
        fixed_lights(LightLevels::default()),
    );
    let path = brushcam::sim::path::raster(&brushcam::sim::path::Raster {
        frames: 900,
        view: (1024, 768),
        centre: (cx, cy),
        seed: 1,
        ..Default::default()
    });
    control.set_path(Box::new(move |t| {
        path.get(t as usize % path.len())
            .copied()
            .unwrap_or(Pose::new(cx, cy, 0.0))
    }));
    let mut cam = control.camera();
    let (tx, rx) = brushcam::stream::drop_oldest(4);
    let engine = Engine::new(EngineConfig::default(), 1024, 768)?;
    let handle = EngineHandle::spawn(
        engine,
        FramePipeline::new(DemosaicMethod::Bilinear, None),
        rx,
    );
    let captured: Arc<Mutex<HashMap<u64, Instant>>> = Arc::default();
    // Sequence numbers in the order they entered the queue, less the ones it dropped: the
    // engine's k-th processed frame is the k-th of these.
    let queued: Arc<Mutex<Vec<u64>>> = Arc::default();
    let deadline = Instant::now() + Duration::from_secs(seconds);
    let cpu0 = process_cpu();
    let wall0 = Instant::now();
    let capture = {
        let captured = captured.clone();
        let queued = queued.clone();
        std::thread::spawn(move || -> anyhow::Result<(u64, Duration)> {
            let c0 = thread_cpu();
            cam.start()?;
            let mut n = 0;
            while Instant::now() < deadline {
                let f = cam.next_frame(Duration::from_secs(2))?;
                // Captured: the camera handed the frame over.
                if let Ok(mut m) = captured.lock() {
                    m.insert(f.sequence, Instant::now());
                }
                let sequence = f.sequence;
                let dropped = tx.send(f).map(|d| d.sequence);
                if let Ok(mut q) = queued.lock() {
                    if let Some(d) = dropped {
                        q.retain(|&s| s != d);
                    }
                    q.push(sequence);
                }
                n += 1;
            }
            cam.stop()?;
            Ok((n, thread_cpu().saturating_sub(c0)))
        })
    };
    // Report index k is the engine's k-th processed frame (see `queued`).
    let mut visible: Vec<(u64, Instant)> = Vec::new();
    let mut seen_upto: Option<u64> = None;
    while Instant::now() < deadline + Duration::from_millis(500) {
        if let Some(s) = handle.snapshot.take() {
            let now = Instant::now();
            let k = s.report.index;
            let from = seen_upto.map_or(0, |v| v + 1);
            for j in from..=k {
                visible.push((j, now));
            }
            seen_upto = Some(seen_upto.map_or(k, |v| v.max(k)));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (frames, camera_cpu) = capture
        .join()
        .map_err(|_| anyhow::anyhow!("capture thread panicked"))??;
    let wall = wall0.elapsed();
    let cpu = process_cpu().saturating_sub(cpu0);
    let missing = handle.stats.frames_missing.load(Ordering::Relaxed);
    let processed = handle.stats.frames_processed.load(Ordering::Relaxed);
    handle.stop();
    let captured = captured.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    let queued = queued.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    let mut lat: Vec<f64> = visible
        .iter()
        .filter_map(|(k, t)| {
            let seq = queued.get(*k as usize)?;
            captured
                .get(seq)
                .map(|c| t.duration_since(*c).as_secs_f64() * 1e3)
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    println!(
        "live: {frames} frames captured in {:.1} s ({:.1} fr/s), {processed} processed, {missing} dropped before the engine",
        wall.as_secs_f64(),
        frames as f64 / wall.as_secs_f64()
    );
    println!(
        "  capture -> visible in the preview snapshot: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} frames",
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat.last().copied().unwrap_or(f64::NAN),
        lat.len()
    );
    println!(
        "  CPU: process {:.1} % of a core (camera simulator thread {:.1} %, {:.2} ms a frame)",
        100.0 * cpu.as_secs_f64() / wall.as_secs_f64(),
        100.0 * camera_cpu.as_secs_f64() / wall.as_secs_f64(),
        camera_cpu.as_secs_f64() * 1e3 / frames.max(1) as f64
    );
    Ok(())
}
