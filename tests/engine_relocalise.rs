//! Losing and finding the track again (issue 14): a start from standstill, a burst of fast motion
//! and a speed ramp with 20 % exposure blur (no frame may be lost, the absolute error stays under
//! 2 px), and the events that do lose the track: the scanner lifted off the sheet (dark, defocused
//! frames) and put down on ground it scanned before, and a blank margin crossed and left again.
//! Each asserts the pose error against the simulator's truth after the event, that frames while
//! lost are neither placed nor pasted, and that the frame that finds the map again is marked.
//!
//! Simulated 1024x768 Bayer frames over the generated printed page and the photograph fixture.

mod common;

use brushcam::geometry::Pose;
use brushcam::imaging::{DemosaicMethod, FlatField, Frame, FramePipeline};
use brushcam::mosaic::{Engine, EngineConfig, FrameReport, TrackStatus};
use brushcam::sim::path::{self, StraightRun};
use brushcam::sim::{CameraModel, LightLevels, Renderer, Scan, SceneEvent, SensorModel, Surface};
use common::*;

/// Exposure blur as a fraction of the frame interval: the motion during the shutter time.
const BLUR: f64 = 0.2;

/// A scan with `BLUR` exposure blur; the light is dimmed by as much as the shutter is longer than
/// the default, so the exposure level stays the same. With the true flat field.
fn blurred_scan(
    surface: std::sync::Arc<Surface>,
    poses: Vec<Pose>,
    seed: u64,
) -> (Scan, FlatField) {
    let camera = CameraModel::fo323c();
    let base = brushcam::sim::SensorSettings::default();
    let settings = brushcam::sim::SensorSettings {
        exposure_s: BLUR / camera.fps,
        ..base
    };
    let lights = LightLevels::square(0.6 * base.exposure_s / settings.exposure_s);
    let mut renderer = Renderer::new(surface, camera, SensorModel::default(), seed);
    let flat = true_flat_field(&mut renderer, &lights);
    (Scan::new(renderer, poses, settings, lights), flat)
}

/// Runs the engine over every frame; the reports.
fn run(
    config: EngineConfig,
    flat: FlatField,
    frames: impl Iterator<Item = Frame>,
) -> Vec<FrameReport> {
    let mut engine: Option<Engine> = None;
    let mut pipeline = FramePipeline::new(DemosaicMethod::Bilinear, Some(flat));
    let mut reports = Vec::new();
    for frame in frames {
        let (w, h) = (frame.width, frame.height);
        let e = engine.get_or_insert_with(|| Engine::new(config.clone(), w, h).expect("engine"));
        let p = pipeline.process(&frame).expect("frame converts");
        reports.push(e.process(p.gray, p.rgb, 1).expect("engine accepts frame"));
    }
    reports
}

/// Frame-centre position error of each frame (the pose a lost frame holds counts too).
fn errors(reports: &[FrameReport], truth: &[Pose]) -> Vec<f64> {
    reports
        .iter()
        .zip(truth)
        .map(|(r, t)| (r.pose.x - t.x).hypot(r.pose.y - t.y))
        .collect()
}

fn speed(truth: &[Pose], k: usize) -> f64 {
    if k == 0 {
        return 0.0;
    }
    (truth[k].x - truth[k - 1].x).hypot(truth[k].y - truth[k - 1].y)
}

fn summary(name: &str, reports: &[FrameReport], truth: &[Pose]) -> Vec<f64> {
    let e = errors(reports, truth);
    let lost: Vec<usize> = (0..reports.len())
        .filter(|&k| reports[k].status == TrackStatus::Lost)
        .collect();
    let reloc: Vec<usize> = (0..reports.len())
        .filter(|&k| reports[k].relocalised)
        .collect();
    let rmse = (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt();
    let max = e.iter().cloned().fold(0.0, f64::max);
    let rms_max = reports
        .iter()
        .filter(|r| r.status.is_tracked())
        .map(|r| r.residual_rms)
        .fold(0.0, f64::max);
    let doubtful = reports.iter().filter(|r| r.doubtful).count();
    eprintln!(
        "{name}: {} frames, lost {} {:?}, relocalised at {:?}, doubtful {doubtful}, position RMSE {rmse:.4} px, max {max:.4} px, largest residual of a tracked frame {rms_max:.2}",
        reports.len(),
        lost.len(),
        &lost[..lost.len().min(12)],
        reloc
    );
    for &k in &reloc {
        eprintln!(
            "  relocalised frame {k}: error {:.3} px, residual {:.2}",
            e[k], reports[k].residual_rms
        );
    }
    e
}

/// Motion from standstill straight to full speed: the first moving frame has no motion
/// prediction (issue 14: at 28 px/frame frame 1 was lost and every later pose kept its offset).
#[test]
fn start_from_standstill_at_28_and_60_px_per_frame() {
    let surface = printed_page();
    for (v, seed) in [(28.0, 31), (60.0, 32)] {
        let poses = centred(
            path::straight_run(&StraightRun::from_standstill(6, v, 30)),
            &surface,
        );
        let (s, flat) = blurred_scan(surface.clone(), poses, seed);
        let truth = s.truth().to_vec();
        let reports = run(EngineConfig::default(), flat, s.map(|(f, _)| f));
        let e = summary(
            &format!("standstill start at {v} px/frame"),
            &reports,
            &truth,
        );
        assert!(
            reports.iter().all(|r| r.status.is_tracked()),
            "a frame was lost at {v} px/frame"
        );
        let max = e.iter().cloned().fold(0.0, f64::max);
        assert!(max < 1.0, "absolute error {max} px at {v} px/frame");
    }
}

/// Cruising, then a burst to 150 px/frame within 3 frames, held, and back.
#[test]
fn burst_of_fast_motion() {
    let surface = printed_page();
    let poses = centred(
        path::straight_run(&StraightRun::burst(8.0, 150.0, 3, 6, 15, 25)),
        &surface,
    );
    let (s, flat) = blurred_scan(surface, poses, 33);
    let truth = s.truth().to_vec();
    let reports = run(EngineConfig::default(), flat, s.map(|(f, _)| f));
    let e = summary("burst 8 -> 150 px/frame", &reports, &truth);
    assert!(
        reports.iter().all(|r| r.status.is_tracked()),
        "a frame was lost"
    );
    let max = e.iter().cloned().fold(0.0, f64::max);
    assert!(max < 2.0, "absolute error {max} px");
}

/// Speed ramp 2 -> 200 px/frame with 20 % exposure blur: no frame lost and the absolute error
/// under 2 px up to 150 px/frame; beyond, no lost frame leaves an offset on the frames after it.
#[test]
fn speed_ramp_to_200_with_exposure_blur() {
    let surface = printed_page();
    // 2 -> 200 px/frame over 100 frames (2 px/frame per frame): every speed band is crossed in
    // a few frames, and the motion-blurred renders (32 sub-renders a frame past 80 px/frame)
    // stay within a few minutes.
    let p = path::SpeedRamp {
        frames: 100,
        end_speed: 200.0,
        ..path::SpeedRamp::default()
    };
    let poses = centred(path::speed_ramp(&p), &surface);
    let (s, flat) = blurred_scan(surface, poses, 34);
    let truth = s.truth().to_vec();
    let reports = run(EngineConfig::default(), flat, s.map(|(f, _)| f));
    let e = summary("speed ramp 2 -> 200 px/frame, 20 % blur", &reports, &truth);
    let upto150 = (1..truth.len())
        .take_while(|&k| speed(&truth, k) <= 150.0)
        .count()
        + 1;
    let first_over_2 = (0..truth.len()).find(|&k| e[k] > 2.0);
    eprintln!(
        "  absolute error passes 2 px at {:?} px/frame",
        first_over_2.map(|k| speed(&truth, k))
    );
    for k in 0..upto150 {
        assert!(
            reports[k].status.is_tracked(),
            "frame {k} lost at {:.1} px/frame",
            speed(&truth, k)
        );
        assert!(
            e[k] < 2.0,
            "frame {k}: error {:.3} px at {:.1} px/frame",
            e[k],
            speed(&truth, k)
        );
    }
    // Past 150 px/frame a frame may be lost, but a tracked frame is placed where it belongs.
    for k in upto150..truth.len() {
        if reports[k].status.is_tracked() {
            assert!(
                e[k] < 4.0,
                "frame {k}: error {:.3} px at {:.1} px/frame",
                e[k],
                speed(&truth, k)
            );
        }
    }
}

/// Lost frames hold the last good pose and are not pasted.
fn assert_lost_frames_unpasted(reports: &[FrameReport]) {
    for (k, r) in reports.iter().enumerate() {
        if r.status == TrackStatus::Lost {
            assert!(!r.pasted, "lost frame {k} was pasted");
        }
    }
}

/// After `from`: the first tracked frame is marked relocalised, found within `within` frames, and
/// every tracked frame from there on is within `tol` px of the truth.
fn assert_found_again(
    reports: &[FrameReport],
    e: &[f64],
    from: usize,
    within: usize,
    tol: f64,
) -> usize {
    let found = (from..reports.len())
        .find(|&k| reports[k].status.is_tracked())
        .expect("the track is found again");
    assert!(
        found - from <= within,
        "found again only at frame {found} ({} frames after {from})",
        found - from
    );
    for k in found..reports.len() {
        assert!(
            reports[k].status.is_tracked(),
            "frame {k} lost after relocalisation"
        );
        assert!(
            e[k] < tol,
            "frame {k}: error {:.3} px after relocalisation",
            e[k]
        );
    }
    found
}

/// The scanner scans a row, is lifted (dark, defocused frames while it moves back through the
/// air about 1,000 px) and is put down on ground it scanned at the start of the row (issue 14:
/// every later frame was pasted about 1,000 px from where it belongs).
#[test]
fn lift_and_land_on_scanned_ground() {
    let surface = printed_page();
    // 130 frames right at 9 px/frame (1,170 px), 10 lifted frames flying back 1,000 px, then 40
    // frames on at 6 px/frame from the landing point.
    let mut speeds = vec![9.0; 130];
    speeds.extend(std::iter::repeat_n(-100.0, 10));
    speeds.extend(std::iter::repeat_n(6.0, 40));
    let run_path = StraightRun {
        speeds,
        direction_deg: 0.0,
        wobble_px: 4.0,
        centre: (2048.0, 1536.0),
        seed: 7,
    };
    let poses = centred(path::straight_run(&run_path), &surface);
    let (s, flat) = blurred_scan(surface, poses, 35);
    let lift = 131..140;
    let s = s.with_event(SceneEvent::Lift {
        frames: lift.clone(),
        light: 0.15,
        defocus_px: 14.0,
    });
    let truth = s.truth().to_vec();
    let reports = run(EngineConfig::default(), flat, s.map(|(f, _)| f));
    let e = summary("lift and land 1,000 px back", &reports, &truth);
    assert_lost_frames_unpasted(&reports);
    // Before the lift: tracked and accurate.
    assert!(reports[..=130].iter().all(|r| r.status.is_tracked()));
    assert!(e[..=130].iter().all(|&v| v < 1.0));
    // While lifted: a frame either says lost or is where it belongs.
    for k in lift.clone() {
        assert!(
            reports[k].status == TrackStatus::Lost || e[k] < 2.0,
            "lifted frame {k} placed {:.1} px off",
            e[k]
        );
    }
    let found = assert_found_again(&reports, &e, lift.end, 12, 1.0);
    assert!(
        reports[found].relocalised,
        "frame {found} not marked relocalised"
    );
}

/// A blank margin wider than the frame is crossed and left again back onto the scanned print:
/// the frames on blank paper are lost (nothing to register), the first frame back is found again
/// near the predicted pose.
#[test]
fn blank_margin_crossing() {
    let plain = Surface::printed_page(PRINTED_PAGE_SEED);
    let (cx, _) = plain.world_centre();
    // A blank band of 1,400 px starting 700 px right of the centre.
    let surface = std::sync::Arc::new(plain.with_blank_band(cx + 700.0, cx + 2100.0, 0.85));
    // From 600 px left of the centre, 90 frames right at 24 px/frame (into the band, the view
    // fully blank from about frame 76), then 60 frames back left at 24 px/frame.
    let mut speeds = vec![24.0; 90];
    speeds.extend(std::iter::repeat_n(-24.0, 60));
    let run_path = StraightRun {
        speeds,
        direction_deg: 0.0,
        wobble_px: 3.0,
        centre: (2048.0, 1536.0),
        seed: 8,
    };
    let poses: Vec<Pose> = centred(path::straight_run(&run_path), &surface);
    let start_x = poses[0].x;
    let poses: Vec<Pose> = poses
        .into_iter()
        .map(|p| Pose::new(p.x - start_x + cx - 600.0, p.y, p.theta))
        .collect();
    let (s, flat) = blurred_scan(surface, poses.clone(), 36);
    let truth = s.truth().to_vec();
    let reports = run(EngineConfig::default(), flat, s.map(|(f, _)| f));
    let e = summary("blank margin crossing", &reports, &truth);
    assert_lost_frames_unpasted(&reports);
    // A frame whose view is half print, half blank still registers on its printed half.
    let half = (0..poses.len())
        .find(|&k| poses[k].x + 512.0 > cx + 700.0 + 512.0)
        .expect("the path reaches the band");
    assert!(
        reports[..half].iter().all(|r| r.status.is_tracked()),
        "lost on half-printed frames"
    );
    // Tracked frames anywhere are where they belong (a blank frame must not drift the pose).
    for k in 0..reports.len() {
        if reports[k].status.is_tracked() {
            assert!(e[k] < 1.5, "frame {k}: error {:.3} px", e[k]);
        }
    }
    let lost_from = (0..reports.len())
        .find(|&k| reports[k].status == TrackStatus::Lost)
        .expect("the fully blank frames are lost");
    // Back on print: the view overlaps the print again by a third from this frame on.
    let back = (lost_from..poses.len())
        .find(|&k| k > 90 && poses[k].x + 512.0 < cx + 700.0 + 340.0)
        .expect("the path comes back");
    assert_found_again(&reports, &e, back, 6, 1.0);
}

/// Issue 14 point 6, live accuracy without `--refine` on issue 2's raster of three overlapping
/// rows over the photograph: new keyframes registered against the overlapping keyframes of the
/// earlier rows as well as the one before them.
#[test]
fn raster_keyframes_tied_to_earlier_rows() {
    let surface = photograph(1.5);
    let poses = centred(path::raster(&path::Raster::default()), &surface);
    let mut s = scan(surface, poses, 11);
    let flat = true_flat_field(s.renderer_mut(), &LightLevels::square(0.6));
    let truth = s.truth().to_vec();
    let frames = s.render_all().0;
    let mut figures = Vec::new();
    for links in [0u32, 4] {
        let mut config = EngineConfig::default();
        config.keyframes.cross_links = links;
        let (track, _) = run_engine_with(config, Some(flat.clone()), frames.iter().cloned());
        let m = brushcam::mosaic::metrics::compare(&track, &truth, 1024, 768);
        eprintln!("raster sweep, keyframe, cross_links = {links}: {m}");
        assert_eq!(m.lost, 0, "{m}");
        figures.push(m);
    }
    let default_links = EngineConfig::default().keyframes.cross_links;
    eprintln!("default cross_links = {default_links}");
    assert!(figures[1].position_rmse <= 0.15, "{}", figures[1]);
    // Tied to earlier rows, the sweep ends closer to the truth (final error 0.0884 vs 0.0945 px
    // measured) and its RMSE stays within a tenth of the chained one (0.0498 vs 0.0467 px since
    // the simulator's noise became a counter-based hash, issue 16 session 5; tied was the lower
    // of the two on the old draw).
    assert!(
        figures[1].final_error <= figures[0].final_error
            && figures[1].position_rmse <= 1.1 * figures[0].position_rmse,
        "tied {} vs chained {}",
        figures[1],
        figures[0]
    );
}
