//! `brushcam console --config`: the rig from a device configuration file's `[light]` and
//! `[camera]` tables. A `mock:webcam` camera is the steerable simulated scanner with the table's
//! seed; a mock camera with the light controller behind a pseudo-terminal goes through the real
//! serial driver; missing or bad tables are errors naming the file and the table; with the
//! `aravis` feature and Aravis' fake GigE camera on loopback, a real camera opens by address and
//! the steering keys are refused.

use std::path::{Path, PathBuf};

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, Rig, RigOptions};
use brushcam::console::logging::LogBuffer;
use brushcam::device::light::Segment;
use brushcam::mosaic::EngineConfig;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

fn options() -> RigOptions {
    RigOptions {
        // The table's model must win over the command line's.
        model: MockModel::Fo323c,
        seed: 1,
        paced: false,
        profiles: None,
        scripted: false,
        ..RigOptions::default()
    }
}

fn write(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("devices.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn app(rig: Rig, sessions: &Path) -> App {
    App::new(
        rig,
        AppOptions {
            sessions: sessions.to_path_buf(),
            engine: EngineConfig::default(),
            color_mode: ColorMode::TrueColor,
            calibration: None,
        },
        LogBuffer::new(),
    )
}

fn press(app: &mut App, c: char) {
    app.handle_key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
    app.settle();
}

fn err_text(r: Result<Rig, brushcam::scanner::ScannerError>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn mock_webcam_from_the_camera_table_is_steerable() {
    let dir = tempfile::tempdir().unwrap();
    let profiles = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cameras");
    let path = write(
        dir.path(),
        &format!(
            "[light]\nport = \"mock\"\n\n[camera]\ncamera = \"mock:webcam\"\nprofiles = \"{}\"\n\
             queue = 6\nseed = 7\n",
            profiles.display()
        ),
    );
    let mut rig = Rig::from_config(&path, &options()).expect("rig from the config");
    assert!(rig.is_simulated());
    let mode = rig.camera.current_mode().unwrap();
    assert_eq!((mode.width, mode.height), (320, 240), "the table's model");
    assert_eq!(rig.px_per_mm, 5.6);
    assert!(
        rig.description.contains("devices.toml"),
        "{}",
        rig.description
    );
    assert_eq!(rig.config.as_deref(), Some(path.as_path()));
    assert!(
        rig.camera.profile().name().contains("mock"),
        "{}",
        rig.camera.profile().name()
    );
    assert!(
        rig.light_state.is_some(),
        "the mock LEDs light the simulated camera"
    );
    assert!(rig.steer(1.0, 0.0, 0.0));
    // Through the app: steering and the scripted path work, no error on the bar.
    let sessions = tempfile::tempdir().unwrap();
    let mut app = app(rig, sessions.path());
    press(&mut app, 'l');
    press(&mut app, 'p');
    assert!(app.state.scripted);
    let n = app.state.notice.clone().expect("the path notice");
    assert!(!n.error, "{n:?}");
}

#[test]
fn missing_or_bad_tables_name_the_file_and_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let shown = |text: &str| {
        let p = write(dir.path(), text);
        (err_text(Rig::from_config(&p, &options())), p)
    };
    let (msg, p) = shown("[light]\nport = \"mock\"\n");
    assert!(
        msg.contains(&p.display().to_string()) && msg.contains("no [camera] table"),
        "{msg}"
    );
    let (msg, p) = shown("[camera]\ncamera = \"mock:webcam\"\n");
    assert!(
        msg.starts_with("[light] table: ") && msg.contains(&p.display().to_string()),
        "{msg}"
    );
    let (msg, p) = shown("[light]\nport = \"mock\"\n[camera]\ncamera = \"mock\"\nshutter = 3\n");
    assert!(
        msg.starts_with("[camera] table: ")
            && msg.contains(&format!("{}:5", p.display()))
            && msg.contains("shutter"),
        "{msg}"
    );
    let (msg, _) = shown("[light]\nport = \"mock\"\n[camera]\ncamera = \"mock:xyz\"\n");
    assert!(
        msg.starts_with("[camera] table: ") && msg.contains("mock model `xyz`"),
        "{msg}"
    );
    let (msg, _) =
        shown("[light]\nport = \"/dev/brushcam-no-such-port\"\n[camera]\ncamera = \"mock\"\n");
    assert!(msg.contains("/dev/brushcam-no-such-port"), "{msg}");
    let (msg, _) = shown("[light]\nport = \"mock\"\n[camera]\ncamera = \"v4l\"\n");
    assert!(
        msg.starts_with("[camera] table: ") && msg.contains("v4l:/dev/videoN"),
        "{msg}"
    );
}

#[cfg(not(feature = "aravis"))]
#[test]
fn a_real_camera_without_its_backend_says_which_feature() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "[light]\nport = \"mock\"\n[camera]\ncamera = \"aravis:127.0.0.1\"\n",
    );
    let msg = err_text(Rig::from_config(&p, &options()));
    assert!(
        msg.contains(&format!("{} [camera] aravis:127.0.0.1", p.display()))
            && msg.contains("cargo feature"),
        "{msg}"
    );
}

#[cfg(unix)]
#[test]
fn mock_camera_with_the_light_controller_behind_a_pty() {
    use brushcam::device::light::mock::MockOptions;
    use brushcam::device::light::{FaultPlan, PtyMock};
    let (mock, host_end) =
        PtyMock::spawn(MockOptions::default(), FaultPlan::default()).expect("pseudo-terminal pair");
    let port = mock.port_name().to_string();
    let dir = tempfile::tempdir().unwrap();
    let path = write(
        dir.path(),
        &format!(
            "[light]\nport = \"{port}\"\ntimeout_ms = 300\nretries = 3\n\n[camera]\ncamera = \"mock:webcam\"\n"
        ),
    );
    // The console opens the port by name, as it would /dev/ttyUSB0. The spawn's own host end
    // stays open until then: with no slave open, the simulated controller sees the line hang up
    // and closes the pair (the test failed 6 runs in 8 when it was dropped first).
    let rig = Rig::from_config(&path, &options()).expect("rig with the pty controller");
    drop(host_end);
    assert!(rig.is_simulated());
    assert!(
        rig.light_state.is_none(),
        "a serial controller cannot light the simulation"
    );
    let sessions = tempfile::tempdir().unwrap();
    let mut app = app(rig, sessions.path());
    assert_eq!(app.state.light.controller, "BRUSHCAM-SIM fw 1.0.0");
    // The rig started the square light at half power, over the wire.
    assert_eq!(mock.device().levels().as_slice(), &[8, 8, 8, 8, 0]);
    app.set_light(Segment::Ring, 11);
    app.settle();
    assert_eq!(app.state.light.levels[Segment::Ring], 11, "read back");
    assert_eq!(mock.device().levels().as_slice(), &[8, 8, 8, 8, 11]);
    press(&mut app, '0');
    assert_eq!(mock.device().levels().as_slice(), &[0; 5]);
}

#[cfg(feature = "aravis")]
mod aravis {
    use super::*;
    use std::process::{Child, Command, Stdio};
    use std::time::Duration;

    const FAKE: &str = "arv-fake-gv-camera-0.8";

    struct FakeCamera(Child);

    impl Drop for FakeCamera {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    #[test]
    fn fake_gige_camera_from_the_camera_table_without_steering() {
        let fake = match Command::new(FAKE)
            .args(["-i", "127.0.0.1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
        {
            Ok(c) => FakeCamera(c),
            // A test that cannot run must not pass: scripts/test.sh installs the fake camera.
            Err(e) => panic!("cannot run {FAKE} ({e}): install Debian's aravis-tools"),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = write(
            dir.path(),
            "[light]\nport = \"mock\"\n[camera]\ncamera = \"aravis:127.0.0.1\"\nqueue = 8\n",
        );
        // The fake camera needs a moment after spawning before it answers.
        let mut rig = None;
        let mut last = String::new();
        for _ in 0..100 {
            match Rig::from_config(&path, &options()) {
                Ok(r) => {
                    rig = Some(r);
                    break;
                }
                Err(e) => last = e.to_string(),
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut rig = rig.unwrap_or_else(|| panic!("fake camera did not open: {last}"));
        assert!(!rig.is_simulated());
        assert!(
            rig.camera.identity().vendor.contains("Aravis"),
            "{}",
            rig.camera.identity()
        );
        assert!(
            rig.description.contains("devices.toml"),
            "{}",
            rig.description
        );
        assert!(!rig.steer(1.0, 0.0, 0.0), "no steering on a real camera");
        let sessions = tempfile::tempdir().unwrap();
        let mut app = app(rig, sessions.path());
        assert!(
            !app.state.camera_rows.is_empty(),
            "features read from the fake camera"
        );
        for key in ['l', 'p'] {
            press(&mut app, key);
            let n = app.state.notice.clone().expect("a notice");
            assert!(
                n.error && n.text.contains("no simulated scanner"),
                "{key}: {n:?}"
            );
        }
        // Frames flow into the engine from the real backend.
        app.start_engine().expect("engine on the fake camera");
        app.settle();
        let mut frames = 0;
        for _ in 0..200 {
            app.tick(std::time::Instant::now());
            app.settle();
            frames = app.state.snapshots;
            if frames >= 3 {
                break;
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        assert!(frames >= 3, "no snapshots from the fake camera");
        app.shutdown();
        drop(fake);
    }
}
