//! The console's calibration wizard (`c`, issue 6) on the simulated webcam rig: it runs every step
//! from the UI tick with the engine running, shows the histogram and each step's measurement,
//! accepts with Enter, saves the profile, applies it and marks it active.

#[path = "support/console.rs"]
mod console_support;
use console_support::Sim;
use std::time::Instant;

use brushcam::calibration::profile::active;
use brushcam::calibration::{CalibrationProfile, Step, WorkflowOptions};
use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, Rig, RigOptions};
use brushcam::console::logging::LogBuffer;
use brushcam::console::panels::calibration::CalibrationOverlay;
use brushcam::mosaic::EngineConfig;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

fn screen_text(app: &mut App) -> String {
    let area = Rect::new(0, 0, 120, 40);
    let mut buf = Buffer::empty(area);
    app.draw_overlay(area, &mut buf);
    (0..area.height)
        .map(|y| {
            (0..area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn wizard_calibrates_the_simulated_webcam_from_the_ui_tick() {
    let dir = tempfile::tempdir().unwrap();
    // Unpaced: frames as fast as the engine takes them (hundreds a second on an idle machine).
    // This found a starvation: the simulated camera renders holding its state lock and takes it
    // again at once, and with std's (unfair) mutex a device job or the UI waited up to 3.8 s for
    // it, until the light controller's 10 s watchdog tripped in the flat-field step (every level
    // 0, the step saw dark frames). The mock's lock is a fair one now: 6.3 s, longest wait 57 ms.
    let mut app = console_support::console(
        dir.path().join("sessions"),
        Sim {
            paced: false,
            ..Sim::default()
        },
    );
    app.start_engine().unwrap();
    app.settle();
    let out = dir.path().join("profiles").join("webcam");
    let overlay = CalibrationOverlay::with_options(WorkflowOptions {
        snapshots: 4,
        px_per_mm: app.state.px_per_mm,
        output: Some(out.clone()),
        frame_timeout: std::time::Duration::from_millis(20),
        ..WorkflowOptions::default()
    })
    .with_profiles_dir(dir.path().join("profiles"));
    app.open_overlay(Box::new(overlay));
    let enter = KeyEvent::new(KeyCode::Enter, KeyModifiers::NONE);
    let mut seen_steps = Vec::new();
    let mut histogram_drawn = false;
    let mut ticks = 0u32;
    while app.overlay_open() {
        ticks += 1;
        assert!(ticks < 200_000, "the wizard did not finish");
        app.tick(Instant::now());
        app.settle();
        let text = screen_text(&mut app);
        if text.contains("Enter when done") {
            // The manual set-up before step 1 (its own test below): done.
            app.handle_key(enter);
            app.settle();
        } else if text.contains("result (Enter accept") {
            // A step's measurement is on screen: note it and accept.
            let title = Step::ALL
                .iter()
                .find(|s| text.contains(&format!("step {} of {}", s.number(), Step::ALL.len())))
                .copied()
                .unwrap();
            seen_steps.push(title);
            histogram_drawn |= text.contains("p") && text.contains("R:");
            app.handle_key(enter);
            app.settle();
        } else if text.contains("calibrated: Enter applies") {
            app.handle_key(enter);
            app.settle();
        } else if text.contains("failed:") {
            // What the simulated LEDs emit and what the controller reports, for the diagnosis.
            let emitted = app.rig().light_state.clone().map(|s| {
                use brushcam::device::light::Segment;
                Segment::ALL.map(|g| s.intensity(g))
            });
            panic!(
                "{text}\nlights emitted {emitted:?}, reported {:?}",
                app.state.light.status
            );
        }
    }
    assert_eq!(seen_steps, Step::ALL.to_vec());
    assert!(
        histogram_drawn,
        "the histogram's saturation line was never drawn"
    );
    let notice = app.state.notice.clone().unwrap();
    assert!(notice.text.contains("calibration applied"), "{notice:?}");
    let saved = out.join("calibration.toml");
    let profile = CalibrationProfile::load(&saved).unwrap();
    assert_eq!(profile.camera.model, "mock webcam");
    assert_eq!(profile.flat_field().channels(), 3);
    assert_eq!(active(&dir.path().join("profiles")), Some(saved));
    // The webcam's controls have no absolute scale: step 5 says so instead of guessing.
    assert!(profile.exposure.unwrap().exposure_s.is_none());
    app.shutdown();

    // A new console on the same camera applies the active profile when its engine starts; on
    // another camera model it says so and leaves the frames uncorrected.
    for (model, applied) in [(MockModel::Webcam, true), (MockModel::Fo323c, false)] {
        let rig = Rig::simulated(&RigOptions {
            model,
            seed: 3,
            paced: false,
            profiles: None,
            scripted: false,
            ..RigOptions::default()
        })
        .unwrap();
        let mut again = App::new(
            rig,
            AppOptions {
                sessions: dir.path().join("sessions2"),
                engine: EngineConfig::default(),
                color_mode: ColorMode::TrueColor,
                calibration: Some(dir.path().join("profiles")),
            },
            LogBuffer::new(),
        );
        again.start_engine().unwrap();
        again.settle();
        let notice = again
            .state
            .notice
            .clone()
            .expect("a notice about the profile");
        assert_eq!(
            !notice.text.contains("not applied"),
            applied,
            "{model:?}: {notice:?}"
        );
        assert!(notice.text.contains("calibration"), "{notice:?}");
        again.shutdown();
    }
}

/// The thesis' manual set-up (section 5.6) comes before step 1: each prompt on screen in turn,
/// Enter confirms it, `s` skips it (marked, and noted as not confirmed), and no device is
/// touched or frame measured until the last one is answered.
#[test]
fn the_wizard_prompts_for_the_manual_setup_before_the_measured_steps() {
    use brushcam::calibration::ManualStep;
    let dir = tempfile::tempdir().unwrap();
    let mut app = console_support::console(dir.path().join("sessions"), Sim::default());
    app.start_engine().unwrap();
    app.settle();
    let overlay = CalibrationOverlay::with_options(WorkflowOptions {
        snapshots: 4,
        px_per_mm: app.state.px_per_mm,
        output: Some(dir.path().join("profiles").join("webcam")),
        frame_timeout: std::time::Duration::from_millis(20),
        ..WorkflowOptions::default()
    })
    .with_profiles_dir(dir.path().join("profiles"));
    app.open_overlay(Box::new(overlay));
    let key = |c| KeyEvent::new(c, KeyModifiers::NONE);
    // Enter for the aperture, `s` for the focus, Enter for the polariser.
    let answers = [KeyCode::Enter, KeyCode::Char('s'), KeyCode::Enter];
    for (i, (step, answer)) in ManualStep::ALL.iter().zip(answers).enumerate() {
        // Ticks do not move past a prompt: it waits for the operator.
        for _ in 0..5 {
            app.tick(Instant::now());
            app.settle();
        }
        let text = screen_text(&mut app);
        let title = format!(
            "before the measured steps, {} of 3: {}",
            step.letter(),
            step.title()
        );
        assert!(text.contains(&title), "no {title:?}:\n{text}");
        // The instruction's first words (it wraps) and the keys.
        let start: String = step.instruction().chars().take(30).collect();
        assert!(text.contains(&start), "no {start:?}:\n{text}");
        assert!(text.contains("Enter when done, s to skip"), "{text}");
        assert!(text.contains("no frame measured yet"), "{text}");
        // The list shows every manual step and the eight measured ones, this one current.
        assert!(text.contains(&format!("▶ {step}")), "{text}");
        assert!(text.contains("  1. neutral camera"), "{text}");
        // The ones answered before carry their mark.
        for done in &ManualStep::ALL[..i] {
            assert!(
                !text.contains(&format!("  {done}")),
                "{done} unmarked:\n{text}"
            );
        }
        app.handle_key(key(answer));
        app.settle();
    }
    let text = screen_text(&mut app);
    assert!(text.contains("✓ a. open the aperture"), "{text}");
    assert!(text.contains("– b. focus on texture"), "{text}");
    assert!(text.contains("✓ c. polariser to its dimmest"), "{text}");
    assert!(text.contains("step 1 of 9: neutral camera"), "{text}");
    // Then the measured steps run as before: step 1 comes to its review.
    let mut ticks = 0;
    while !screen_text(&mut app).contains("result (Enter accept") {
        ticks += 1;
        assert!(ticks < 20_000, "step 1 did not finish");
        app.tick(Instant::now());
        app.settle();
    }
    app.handle_key(key(KeyCode::Esc));
    app.settle();
    assert!(!app.overlay_open());
    app.shutdown();
}
