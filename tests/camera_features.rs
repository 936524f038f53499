//! The IIDC feature model through a `CameraHandle`: ranges and modes, quirk-profile overrides for
//! the FO323C's three lies (thesis sec. 5.2.1), read-back verification, profile parsing errors,
//! and a hanging device call that times out naming the feature instead of freezing the caller.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use brushcam::device::camera::{
    Camera, CameraError, CameraHandle, CameraProfile, ErrorKind, Feature, FeatureMode,
    HandleOptions, MockControl, MockSpec, ProfileChoice, ProfileLibrary, Unit,
};

fn profiles_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/cameras")
}

fn open(control: &MockControl, profile: ProfileChoice) -> CameraHandle {
    let c = control.clone();
    CameraHandle::open(
        Arc::new(move || Ok(Box::new(c.camera()) as Box<dyn Camera>)),
        HandleOptions {
            profile,
            ..HandleOptions::default()
        },
    )
    .expect("mock camera opens")
}

fn library() -> ProfileChoice {
    ProfileChoice::Library(ProfileLibrary::load_dir(&profiles_dir()).expect("profiles load"))
}

#[test]
fn raw_ranges_absolute_units_and_range_errors() {
    let control = MockControl::new(MockSpec::fo323c());
    let mut cam = open(&control, library());
    let shutter = cam.feature_info(Feature::Shutter).unwrap();
    assert!(shutter.present && shutter.readable && shutter.modes.manual);
    assert_eq!((shutter.raw_min, shutter.raw_max), (1, 4095));
    let abs = shutter.absolute.expect("shutter has absolute control");
    assert_eq!(abs.unit, Unit::Seconds);
    // 10 us per raw step (the mock's scale), so the absolute range follows the raw range.
    assert!((abs.min - 10e-6).abs() < 1e-12 && (abs.max - 4095.0 * 10e-6).abs() < 1e-12);

    cam.set_raw(Feature::Shutter, 1600).unwrap();
    assert_eq!(cam.get_raw(Feature::Shutter).unwrap(), 1600);
    assert!((cam.get_absolute(Feature::Shutter).unwrap() - 0.016).abs() < 1e-12);
    cam.set_absolute(Feature::Shutter, 0.004).unwrap();
    assert_eq!(control.true_value(Feature::Shutter), Some(400));

    let err = cam.set_raw(Feature::Shutter, 5000).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    assert_eq!(err.feature(), Some(Feature::Shutter));
    match &err {
        CameraError::OutOfRange {
            value, min, max, ..
        } => assert_eq!((*value, *min, *max), (5000.0, 1.0, 4095.0)),
        other => panic!("expected OutOfRange, got {other}"),
    }
    assert!(err.to_string().contains("shutter"), "{err}");
    let err = cam.set_absolute(Feature::Gain, 30.0).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::OutOfRange);
    assert!(err.to_string().contains("gain") && err.to_string().contains("24"));
    // Nothing out of range reached the device.
    assert_eq!(control.set_calls(Feature::Shutter), 2);
    assert_eq!(control.set_calls(Feature::Gain), 0);

    // Absent features and modes are refused clearly.
    let err = cam.set_raw(Feature::Iris, 1).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotSupported);
    assert!(err.to_string().contains("iris"), "{err}");
    let err = cam
        .set_feature_mode(Feature::Shutter, FeatureMode::Auto)
        .unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotSupported);
    assert_eq!(cam.get_mode(Feature::Shutter).unwrap(), FeatureMode::Manual);
}

#[test]
fn fo323c_lies_without_profile() {
    // Believing the camera: white balance refused, brightness fails, gamma reports failure.
    let control = MockControl::new(MockSpec::fo323c());
    let mut cam = open(&control, ProfileChoice::Fixed(CameraProfile::neutral()));
    let wb = cam.feature_info(Feature::WhiteBalanceVR).unwrap();
    assert!(!wb.present);
    assert_eq!(
        cam.set_raw(Feature::WhiteBalanceVR, 600)
            .unwrap_err()
            .kind(),
        ErrorKind::NotSupported
    );
    let err = cam.set_raw(Feature::Brightness, 40).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Device);
    assert!(err.to_string().contains("DC1394_FAILURE"), "{err}");
    assert_eq!(control.true_value(Feature::Brightness), Some(0));
    let err = cam.set_raw(Feature::Gamma, 20).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Device);
    // ...though the gamma did change.
    assert_eq!(control.true_value(Feature::Gamma), Some(20));
}

#[test]
fn fo323c_profile_corrects_the_lies() {
    let control = MockControl::new(MockSpec::fo323c());
    let mut cam = open(&control, library());
    assert!(cam
        .profile()
        .path
        .as_ref()
        .is_some_and(|p| p.ends_with("foculus-fo323c.toml")));

    // 1. White balance: claimed absent, corrected to manual, and the set works.
    let claimed = cam.claimed_info(Feature::WhiteBalanceUB).unwrap();
    let effective = cam.feature_info(Feature::WhiteBalanceUB).unwrap();
    assert!(!claimed.present && effective.present && effective.modes.manual);
    cam.set_raw(Feature::WhiteBalanceUB, 700).unwrap();
    cam.set_raw(Feature::WhiteBalanceVR, 300).unwrap();
    assert_eq!(control.true_value(Feature::WhiteBalanceUB), Some(700));
    assert_eq!(cam.get_raw(Feature::WhiteBalanceVR).unwrap(), 300);

    // 2. Brightness: claimed manual, corrected to not settable; the device is never called.
    assert!(cam.claimed_info(Feature::Brightness).unwrap().modes.manual);
    let err = cam.set_raw(Feature::Brightness, 40).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotSupported);
    assert_eq!(control.set_calls(Feature::Brightness), 0);

    // 3. Gamma: the device reports failure, the read-back shows the value: success.
    cam.set_raw(Feature::Gamma, 22).unwrap();
    assert_eq!(control.true_value(Feature::Gamma), Some(22));
    cam.set_absolute(Feature::Gamma, 1.0).unwrap();
    assert_eq!(control.true_value(Feature::Gamma), Some(10));

    // The feature table shows claims, corrections and the quirk notes.
    let table = cam.features().unwrap();
    assert_eq!(table.len(), Feature::ALL.len());
    let gamma = table.iter().find(|r| r.feature == Feature::Gamma).unwrap();
    assert_eq!(gamma.raw, Some(10));
    assert!((gamma.absolute.unwrap() - 1.0).abs() < 1e-12);
    assert!(gamma.quirk.as_deref().unwrap().contains("verify"));
    let wb = table
        .iter()
        .find(|r| r.feature == Feature::WhiteBalanceUB)
        .unwrap();
    assert!(!wb.claimed.present && wb.effective.present && wb.raw == Some(700));
    let shutter = table
        .iter()
        .find(|r| r.feature == Feature::Shutter)
        .unwrap();
    assert!(shutter.quirk.is_none());
}

#[test]
fn readback_catches_a_set_that_did_not_take() {
    // A profile that verifies brightness: the FO323C's brightness fails and changes nothing,
    // so the read-back disagrees and the error names both values.
    let text = "[match]\nmodel = \"FO323C\"\n[features.brightness]\nverify_readback = true\n";
    let profile = CameraProfile::parse(Path::new("test.toml"), text).unwrap();
    let control = MockControl::new(MockSpec::fo323c());
    let mut cam = open(&control, ProfileChoice::Fixed(profile));
    let err = cam.set_raw(Feature::Brightness, 40).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Device);
    let msg = err.to_string();
    assert!(msg.contains("read back 0 after setting 40"), "{msg}");
    assert!(msg.contains("DC1394_FAILURE"), "{msg}");
}

#[test]
fn hanging_call_times_out_naming_the_feature() {
    let control = MockControl::new(MockSpec::fo323c());
    // The gate holds a hung call until it is released, so a hung call times out whatever the
    // timeout is; the timeout only decides how long the test waits for it (twice) and must not
    // decide whether an ordinary call on a loaded machine finishes in time: 1 s, as the FO323C's
    // own shutter timeout.
    let text = "[match]\n[features.gain]\ntimeout_ms = 1000\n";
    let profile = CameraProfile::parse(Path::new("hang.toml"), text).unwrap();
    let mut cam = open(&control, ProfileChoice::Fixed(profile));
    cam.set_raw(Feature::Gain, 10).unwrap();

    let gate = control.hang_on(Feature::Gain);
    // The device call blocks until `gate` is released; the caller gets a timeout instead.
    let err = cam.set_raw(Feature::Gain, 20).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout);
    assert_eq!(err.feature(), Some(Feature::Gain));
    assert!(err.to_string().contains("feature gain timed out"), "{err}");
    // The stuck device thread makes the handle refuse further calls until a reconnect.
    let err = cam.get_raw(Feature::Shutter).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::NotConnected);
    assert!(cam.needs_reconnect().unwrap().contains("gain"));
    assert!(matches!(
        cam.events().try_recv(),
        Ok(brushcam::device::camera::CameraEvent::Hung(_))
    ));

    // Reconnect abandons the stuck thread and reopens the same device on a fresh one.
    cam.reconnect().unwrap();
    assert_eq!(cam.get_raw(Feature::Shutter).unwrap(), 100);
    assert_eq!(
        cam.get_raw(Feature::Gain).unwrap_err().kind(),
        ErrorKind::Timeout
    );
    gate.release();
    // Once released, the abandoned call finishes on the device; a reconnect brings gain back.
    cam.reconnect().unwrap();
    assert_eq!(cam.get_raw(Feature::Gain).unwrap(), 20);
}

#[test]
fn profile_library_matches_by_vendor_and_model() {
    let lib = ProfileLibrary::load_dir(&profiles_dir()).unwrap();
    let fo = MockControl::new(MockSpec::fo323c())
        .camera()
        .identify()
        .unwrap();
    let web = MockControl::new(MockSpec::webcam())
        .camera()
        .identify()
        .unwrap();
    assert!(lib.find(&fo).name().ends_with("foculus-fo323c.toml"));
    assert!(lib.find(&web).name().ends_with("mock.toml"));
    let mut other = web.clone();
    other.vendor = "Point Grey".into();
    other.model = "Flea".into();
    assert_eq!(lib.find(&other).name(), "neutral");
    let p = lib.find(&fo);
    assert_eq!(
        p.feature_timeout(Feature::Gamma),
        Duration::from_millis(4000)
    );
    assert_eq!(
        p.feature_timeout(Feature::Shutter),
        Duration::from_millis(1000)
    );
    assert!(p.verify_readback(Feature::Gamma) && !p.verify_readback(Feature::Gain));
}

#[test]
fn profile_errors_name_file_and_line() {
    let bad_key = "[match]\nmodel = \"X\"\n\n[features.gamma]\nverify = true\n";
    let err = CameraProfile::parse(Path::new("cams/x.toml"), bad_key).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Config);
    let msg = err.to_string();
    assert!(msg.starts_with("cams/x.toml:5:"), "{msg}");
    assert!(msg.contains("verify"), "{msg}");

    let bad_feature = "[match]\n\n[features.zoom]\nmanual = true\n";
    let msg = CameraProfile::parse(Path::new("y.toml"), bad_feature)
        .unwrap_err()
        .to_string();
    assert_eq!(msg, "y.toml:3: unknown feature `zoom`");

    let bad_type = "[match]\n[timeouts]\ncall_ms = \"fast\"\n";
    let msg = CameraProfile::parse(Path::new("z.toml"), bad_type)
        .unwrap_err()
        .to_string();
    assert!(msg.starts_with("z.toml:3:"), "{msg}");
}

#[test]
fn feature_names_round_trip() {
    for f in Feature::ALL {
        assert_eq!(Feature::from_name(f.name()), Some(f));
    }
    assert_eq!(Feature::from_name("wb_red"), Some(Feature::WhiteBalanceVR));
    assert_eq!(
        Feature::expand_name("white_balance").unwrap(),
        vec![Feature::WhiteBalanceUB, Feature::WhiteBalanceVR]
    );
    assert_eq!(Feature::from_name("zoom"), None);
}
