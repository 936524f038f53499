//! Per-frame engine cost at the camera's real frame size (1024x768 Bayer): demosaic + flat field
//! + registration + paste, for the keyframe method (the default) and the thesis' method.
//!
//! Budget: 3.33 ms a frame (300 frames/s on one core, ten times the camera's 30 fr/s).
//! Per-stage means are printed from the engine's own reports after each benchmark. Each method is
//! measured twice: wall time (criterion's default) and the thread's CPU time (`*_cpu`), which
//! is what "on one core" means when other jobs share the machine.

mod support {
    pub mod cpu_time;
}

use std::sync::Arc;
use std::time::Duration;

use brushcam::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig, StageTimes};
use brushcam::sim::{
    path, CameraModel, LightLevels, Renderer, Scan, SensorModel, SensorSettings, Surface,
};
use criterion::measurement::Measurement;
use criterion::{criterion_group, criterion_main, Criterion};
use support::cpu_time::ThreadCpuTime;

fn frames() -> Vec<Frame> {
    let surface = Arc::new(Surface::builtin(7));
    let (cx, cy) = surface.world_centre();
    let poses: Vec<_> = path::raster(&path::Raster::default())
        .into_iter()
        .take(48)
        .map(|p| brushcam::geometry::Pose::new(p.x - 2048.0 + cx, p.y - 1536.0 + cy, p.theta))
        .collect();
    let renderer = Renderer::new(surface, CameraModel::fo323c(), SensorModel::default(), 3);
    let scan = Scan::new(
        renderer,
        poses,
        SensorSettings::default(),
        LightLevels::square(0.6),
    );
    scan.render_all().0
}

fn bench_method<M: Measurement + 'static>(
    c: &mut Criterion<M>,
    name: &str,
    config: EngineConfig,
    frames: &[Frame],
) {
    let flat = FlatField::from_gains(1024, 768, 1, &vec![1.0; 1024 * 768], None).ok();
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, flat);
    let mut engine = Engine::new(config.clone(), 1024, 768).expect("engine");
    let mut k = 0usize;
    let mut sum = StageTimes::default();
    let mut n = 0u32;
    let (mut batches, mut lost) = (0u32, 0u32);
    c.bench_function(name, |b| {
        b.iter(|| {
            // Walk the sweep forwards and back so that motion stays continuous.
            let period = 2 * frames.len() - 2;
            let i = k % period;
            let idx = if i < frames.len() { i } else { period - i };
            k += 1;
            let p = pipeline.process(&frames[idx]).expect("frame");
            let r = engine.process(p.gray, p.rgb, 1).expect("engine");
            sum.track += r.times.track;
            sum.ransac += r.times.ransac;
            sum.resurrect += r.times.resurrect;
            sum.paste += r.times.paste;
            batches += (r.resurrected > 0) as u32;
            lost += (r.status == brushcam::mosaic::TrackStatus::Lost) as u32;
            n += 1;
        })
    });
    let per = |d: Duration| d.as_secs_f64() * 1e3 / n.max(1) as f64;
    println!(
        "{name}: mean stage times over {n} frames: track {:.3} ms, ransac {:.3} ms, resurrect {:.3} ms, paste {:.3} ms; resurrection batches in {:.1} % of frames, lost {:.1} %",
        per(sum.track),
        per(sum.ransac),
        per(sum.resurrect),
        per(sum.paste),
        100.0 * batches as f64 / n.max(1) as f64,
        100.0 * lost as f64 / n.max(1) as f64
    );
}

fn engine(c: &mut Criterion) {
    let frames = frames();
    bench_method(
        c,
        "engine_frame_keyframe_1024x768_bayer",
        EngineConfig::default(),
        &frames,
    );
    bench_method(
        c,
        "engine_frame_thesis_1024x768_bayer",
        EngineConfig::thesis(),
        &frames,
    );
}

fn engine_cpu(c: &mut Criterion<ThreadCpuTime>) {
    let frames = frames();
    bench_method(
        c,
        "engine_frame_keyframe_1024x768_bayer_cpu",
        EngineConfig::default(),
        &frames,
    );
    bench_method(
        c,
        "engine_frame_thesis_1024x768_bayer_cpu",
        EngineConfig::thesis(),
        &frames,
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(8));
    targets = engine
}
criterion_group! {
    name = benches_cpu;
    config = Criterion::default()
        .with_measurement(ThreadCpuTime)
        .sample_size(30)
        .measurement_time(Duration::from_secs(8));
    targets = engine_cpu
}
criterion_main!(benches, benches_cpu);
