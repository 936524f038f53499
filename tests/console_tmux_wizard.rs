//! Issue 12's acceptance run, end to end in tmux (keys in, screen out): the real console on the
//! simulated webcam with the simulated LED controller on a pseudo-terminal in this test process,
//! through the calibration wizard (its manual prompts and all eight steps), a profile applied
//! from the picker, a preset saved and loaded, a camera reconnect and a quit. After each, the
//! light panel on the screen shows exactly the levels the controller holds, and after the quit
//! the lights are at their safe levels, set by the console (not by the watchdog). Every wait is a
//! bounded poll of the screen; no sleep decides pass or fail. Without tmux the test fails.

#![cfg(unix)]

use std::path::Path;

use brushcam::device::light::mock::MockOptions;
use brushcam::device::light::{FaultPlan, PtyMock};

#[path = "support/tmux.rs"]
mod tmux_support;
use tmux_support::{capture, poll, start_brushcam_with_env, tmux, Pane};

fn keys(name: &str, k: &str) {
    tmux(&["send-keys", "-t", name, k]).expect("tmux send-keys");
}

/// The light panel's levels as drawn (`N ███▌░░░ 07`): N, E, S, W, ring; `None` while the panel
/// is covered (an overlay) or mid-redraw.
fn panel_levels(text: &str) -> Option<[u8; 5]> {
    let level = |label: &str| -> Option<u8> {
        let mut rest = text;
        while let Some(i) = rest.find(label) {
            let after = &rest[i + label.len()..];
            let gauge: String = after
                .chars()
                .take_while(|c| matches!(c, '█' | '▌' | '░'))
                .collect();
            if !gauge.is_empty() {
                let tail = &after[gauge.len()..];
                let digits: String = tail.trim_start().chars().take(2).collect();
                if let Ok(v) = digits.parse() {
                    return Some(v);
                }
            }
            rest = &rest[i + label.len()..];
        }
        None
    };
    Some([
        level("N ")?,
        level("E ")?,
        level("S ")?,
        level("W ")?,
        level("R ")?,
    ])
}

/// Waits until the light panel shows what the controller holds (the panel follows the
/// controller's read-back within a poll).
fn assert_panel_shows_the_controller(name: &str, mock: &PtyMock, when: &str) {
    let shown = poll(30, || {
        let want = mock.device().levels();
        let got = panel_levels(&capture(name))?;
        (got.as_slice() == want.as_slice()).then_some(got)
    });
    assert!(
        shown.is_some(),
        "{when}: the light panel does not show the controller's {:?}:\n{}",
        mock.device().levels().as_slice(),
        capture(name)
    );
}

fn start(dir: &Path, mock: &PtyMock) -> tmux_support::TmuxSession {
    let config = dir.join("devices.toml");
    std::fs::write(
        &config,
        format!(
            "[light]\nport = \"{}\"\ntimeout_ms = 300\nretries = 3\n\n[camera]\ncamera = \"mock:webcam\"\n",
            mock.port_name()
        ),
    )
    .unwrap();
    let name = format!("brushcam-wizard-{}", std::process::id());
    // The wizard's profile goes to the user data folder: this test's own.
    let args = format!(
        "console --config {} --colors 256 --sessions {} --log-file {}",
        config.display(),
        dir.join("sessions").display(),
        dir.join("console.log").display()
    );
    let data = dir.join("data").display().to_string();
    start_brushcam_with_env(&name, &args, Pane::Shell, &[("XDG_DATA_HOME", &data)])
}

#[test]
fn wizard_profile_preset_reconnect_and_quit_show_what_the_devices_hold() {
    assert!(
        tmux(&["-V"]).is_some(),
        "tmux is not installed: the console end-to-end tests need it (apt-get install tmux)"
    );
    let (mock, host_end) =
        PtyMock::spawn(MockOptions::default(), FaultPlan::default()).expect("pseudo-terminal pair");
    let dir = tempfile::tempdir().unwrap();
    let session = start(dir.path(), &mock);
    let name = session.0.clone();
    poll(60, || capture(&name).contains("mosaic empty").then_some(()))
        .unwrap_or_else(|| panic!("console did not come up:\n{}", capture(&name)));
    drop(host_end);
    assert_panel_shows_the_controller(&name, &mock, "on start");

    // The wizard: Enter through the manual prompts, every step's result and the final apply.
    keys(&name, "c");
    let mut steps = 0;
    let closed = poll(300, || {
        let text = capture(&name);
        if text.contains("Enter when done") || text.contains("result (Enter accept") {
            if text.contains("result (Enter accept") {
                steps += 1;
            }
            keys(&name, "Enter");
            // The key is taken before the next look (the screen changes once it is).
            let _ = poll(20, || (capture(&name) != text).then_some(()));
        } else if text.contains("calibrated: Enter applies") {
            keys(&name, "Enter");
        } else if text.contains("failed:") {
            panic!("the wizard failed:\n{text}");
        }
        (!text.contains("Calibration ·") && steps > 0).then_some(())
    });
    assert!(
        closed.is_some(),
        "the wizard did not finish:\n{}",
        capture(&name)
    );
    assert!(steps >= 8, "{steps} steps accepted");
    assert_panel_shows_the_controller(&name, &mock, "after the wizard");
    let profiles = dir.path().join("data/brushcam/profiles");
    assert!(
        profiles.is_dir(),
        "no profile written under {}",
        profiles.display()
    );

    // Lights changed by hand, then the profile from the picker puts its own levels back.
    keys(&name, "0");
    assert_panel_shows_the_controller(&name, &mock, "after all off");
    keys(&name, "P");
    poll(20, || capture(&name).contains("profile ").then_some(()))
        .unwrap_or_else(|| panic!("no profile in the picker:\n{}", capture(&name)));
    keys(&name, "Enter");
    // The profile's lights (the wizard's) go back on.
    poll(30, || {
        (mock.device().levels().as_slice() != [0; 5]).then_some(())
    })
    .unwrap_or_else(|| panic!("the profile was not applied:\n{}", capture(&name)));
    assert_panel_shows_the_controller(&name, &mock, "after the profile");

    // A preset saved, the lights off, the preset loaded again from the picker.
    keys(&name, "w");
    poll(20, || {
        capture(&name).contains("saved as preset").then_some(())
    })
    .unwrap_or_else(|| panic!("no preset saved:\n{}", capture(&name)));
    let with_preset = mock.device().levels();
    keys(&name, "0");
    poll(20, || {
        (mock.device().levels().as_slice() == [0; 5]).then_some(())
    })
    .expect("all off");
    keys(&name, "P");
    poll(20, || capture(&name).contains("preset ").then_some(()))
        .unwrap_or_else(|| panic!("no preset in the picker:\n{}", capture(&name)));
    // The picker lists the one profile first, then the one preset.
    keys(&name, "Down");
    keys(&name, "Enter");
    poll(30, || {
        (mock.device().levels().as_slice() == with_preset.as_slice()).then_some(())
    })
    .unwrap_or_else(|| panic!("the preset did not load:\n{}", capture(&name)));
    assert_panel_shows_the_controller(&name, &mock, "after the preset");

    // A reconnect, then a quit: the lights end safe, set by the console.
    keys(&name, "x");
    poll(30, || {
        capture(&name).contains("camera reconnected").then_some(())
    })
    .unwrap_or_else(|| panic!("no reconnect:\n{}", capture(&name)));
    assert_panel_shows_the_controller(&name, &mock, "after the reconnect");
    keys(&name, "q");
    poll(30, || capture(&name).contains("exit status ").then_some(()))
        .unwrap_or_else(|| panic!("the console did not quit:\n{}", capture(&name)));
    assert!(
        capture(&name).contains("exit status 0"),
        "{}",
        capture(&name)
    );
    assert_eq!(mock.device().levels().as_slice(), &[0; 5], "lights safe");
    assert!(
        mock.device().status().flags & brushcam::device::light::Status::WATCHDOG_TRIPPED == 0,
        "set safe by the console, not left to the watchdog"
    );
}
