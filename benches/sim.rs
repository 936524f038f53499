//! Scene-simulator speed: building the builtin surface and rendering frames at the real sizes.
//! Budget: a 1024x768 Bayer frame in about 10 ms or less (the mock camera renders at 30 fr/s and the
//! engine tests render hundreds of frames); the builtin surface in under about 1 s. Poses stay on
//! the surface (off it, the mirrored sampling takes a slower path).

use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::sim::{CameraModel, LightLevels, Renderer, SensorModel, SensorSettings, Surface};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let surface = Arc::new(Surface::builtin(1));
    let settings = SensorSettings::default();
    let lights = LightLevels::default();

    let mut g = c.benchmark_group("sim");
    g.sample_size(20);
    g.bench_function("builtin_surface_4096x3072", |b| {
        b.iter(|| Surface::builtin(2))
    });

    let mut r = Renderer::new(
        surface.clone(),
        CameraModel::fo323c(),
        SensorModel::default(),
        1,
    );
    let mut frame = r.render(Pose::new(2000.0, 1500.0, 0.0), None, &settings, &lights);
    let mut x = 2000.0;
    g.bench_function("render_bayer_1024x768", |b| {
        b.iter(|| {
            x = 1200.0 + (x + 7.3 - 1200.0) % 1600.0;
            r.render_into(
                Pose::new(x, 1500.3, 0.01),
                None,
                &settings,
                &lights,
                &mut frame,
            );
        })
    });
    // A scanner at rest (the idle console): the sampling is kept, only the sensor chain and its
    // noise are rendered, so this is their cost per frame.
    let rest = Pose::new(2000.0, 1500.3, 0.01);
    g.bench_function("render_bayer_1024x768_resting_sensor_and_noise", |b| {
        b.iter(|| r.render_into(rest, Some(rest), &settings, &lights, &mut frame))
    });
    g.bench_function("render_bayer_1024x768_motion_blur_12px", |b| {
        b.iter(|| {
            x = 1200.0 + (x + 7.3 - 1200.0) % 1600.0;
            let prev = Pose::new(x - 12.0, 1500.3, 0.01);
            let s = SensorSettings {
                exposure_s: 1.0 / 60.0,
                ..settings
            };
            r.render_into(
                Pose::new(x, 1500.3, 0.01),
                Some(prev),
                &s,
                &lights,
                &mut frame,
            );
        })
    });
    let mut w = Renderer::new(
        surface,
        CameraModel::webcam_barrel(),
        SensorModel::default(),
        1,
    );
    let mut wf = w.render(Pose::new(2000.0, 1500.0, 0.0), None, &settings, &lights);
    g.bench_function("render_yuv420p_320x240_lens", |b| {
        b.iter(|| {
            x = 1200.0 + (x + 3.1 - 1200.0) % 1600.0;
            w.render_into(
                Pose::new(x, 1500.3, 0.02),
                None,
                &settings,
                &lights,
                &mut wf,
            );
        })
    });
    // The webcam at rest (an idle console on the cheaper scanner): the lens-map sampling kept.
    let wrest = Pose::new(2000.0, 1500.3, 0.02);
    g.bench_function("render_yuv420p_320x240_lens_resting", |b| {
        b.iter(|| w.render_into(wrest, Some(wrest), &settings, &lights, &mut wf))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
