//! Camera modes through a `CameraHandle` on the mock (issue 15 point 5): the video-mode list and
//! switching, the region of interest (frames shrink to it, bounds and unit steps refused with the
//! bound named), and the trigger (a software-triggered camera delivers exactly one frame per
//! fire, an external one one per pulse on its line, none otherwise).

use std::sync::Arc;
use std::time::Duration;

use brushcam::device::camera::{
    Camera, CameraHandle, ErrorKind, Feature, HandleOptions, MockControl, MockSpec, Roi,
    TriggerMode, TriggerSetting, TriggerSource,
};
use brushcam::imaging::frame::{Frame, PixelFormat};

/// A renderer whose pixel at (x, y) is `(x + 3y) mod 256` on the whole sensor, so a crop's
/// first pixel tells where the window lies.
fn ramp_renderer(control: &MockControl) {
    let (w, h, format) = {
        let mut cam = control.camera();
        let m = cam.modes().unwrap()[0].clone();
        (m.width, m.height, m.format)
    };
    control.set_renderer(Box::new(move |_, _, _, _| {
        let mut data = vec![0u8; format.buffer_len(w, h)];
        for y in 0..h {
            for x in 0..w {
                data[(y * w + x) as usize] = ((x + 3 * y) % 256) as u8;
            }
        }
        Frame::new(format, w, h, data).unwrap()
    }));
}

fn open(control: &MockControl) -> CameraHandle {
    let c = control.clone();
    CameraHandle::open(
        Arc::new(move || Ok(Box::new(c.camera()) as Box<dyn Camera>)),
        HandleOptions::default(),
    )
    .expect("mock camera opens")
}

fn fo323c() -> (MockControl, CameraHandle) {
    let control = MockControl::new(MockSpec::fo323c());
    ramp_renderer(&control);
    let cam = open(&control);
    (control, cam)
}

const WAIT: Duration = Duration::from_secs(5);

#[test]
fn lists_modes_marks_the_current_and_switches() {
    let (_control, mut cam) = fo323c();
    let state = cam.mode_state().unwrap();
    let sizes: Vec<(u32, u32)> = state.modes.iter().map(|m| (m.width, m.height)).collect();
    assert_eq!(sizes, vec![(1024, 768), (640, 480), (320, 240), (160, 120)]);
    assert_eq!(state.current_index(), Some(0));
    let lines = state.lines(None);
    assert!(
        lines[0].starts_with(" *  0  1024x768 bayer_rggb8"),
        "{lines:?}"
    );
    assert!(lines.iter().any(|l| l == "trigger free-run"), "{lines:?}");

    let vga = state.modes[1].clone();
    cam.set_mode(vga, Some(15.0)).unwrap();
    let state = cam.mode_state().unwrap();
    assert_eq!(state.current_index(), Some(1));
    assert_eq!((state.current.width, state.current.height), (640, 480));
    assert_eq!(state.current.frame_rates, vec![15.0]);
    cam.start().unwrap();
    let f = cam.next_frame(WAIT).unwrap();
    // A centred window: (1024 - 640) / 2 = 192, (768 - 480) / 2 = 144.
    assert_eq!((f.width, f.height), (640, 480));
    assert_eq!(f.data[0], ((192 + 3 * 144) % 256) as u8);
    cam.stop().unwrap();

    // Not a mode of this camera, and a rate the mode does not run at.
    let mut odd = state.modes[1].clone();
    odd.width = 800;
    let e = cam.set_mode(odd, None).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotSupported);
    assert!(e.to_string().contains("800x480"), "{e}");
    let e = cam
        .set_mode(state.modes[0].clone(), Some(60.0))
        .unwrap_err();
    assert!(e.to_string().contains("frame rate 60"), "{e}");
}

#[test]
fn a_region_shrinks_the_frames_and_bounds_are_named() {
    let (_control, mut cam) = fo323c();
    let roi = Roi::parse("256x128+100+50").unwrap();
    cam.set_roi(roi).unwrap();
    assert_eq!(cam.roi().unwrap(), roi);
    let mode = cam.current_mode().unwrap();
    assert_eq!((mode.width, mode.height), (256, 128));
    // Still the sensor's mode (the region lies in it), so the list marks mode 0.
    assert_eq!(cam.mode_state().unwrap().current_index(), Some(0));
    cam.start().unwrap();
    let f = cam.next_frame(WAIT).unwrap();
    assert_eq!((f.width, f.height, f.format), (256, 128, mode.format));
    assert_eq!(f.data.len(), 256 * 128);
    assert_eq!(f.data[0], (100 + 3 * 50) as u8);
    assert_eq!(f.data[256], (100 + 3 * 51) as u8);
    cam.stop().unwrap();

    let limits = cam.roi_limits().unwrap().expect("the mock has ROI control");
    assert_eq!((limits.max_width, limits.max_height), (1024, 768));
    for (bad, bound) in [
        ("2048x128+0+0", "width 2048 outside 16..1024"),
        ("8x128+0+0", "width 8 outside 16..1024"),
        ("257x128+0+0", "multiple of 2x2"),
        ("256x128+101+50", "multiple of 2+2"),
        ("256x128+800+0", "exceeds the sensor width 1024"),
        ("256x128+0+700", "exceeds the sensor height 768"),
    ] {
        let e = cam.set_roi(Roi::parse(bad).unwrap()).unwrap_err();
        assert!(e.to_string().contains(bound), "{bad}: {e}");
    }
    // A refused region leaves the old one in force.
    assert_eq!(cam.roi().unwrap(), roi);

    // A mode switch puts the region back to the whole of the new mode, and the bounds follow it.
    let qvga = cam.modes().unwrap()[2].clone();
    cam.set_mode(qvga, None).unwrap();
    assert_eq!(cam.roi().unwrap(), Roi::full(320, 240));
    let e = cam.set_roi(Roi::parse("256x256+0+0").unwrap()).unwrap_err();
    assert!(e.to_string().contains("height 256 outside 16..240"), "{e}");
}

#[test]
fn the_webcam_region_keeps_i420_planes() {
    let control = MockControl::new(MockSpec::webcam());
    ramp_renderer(&control);
    let mut cam = open(&control);
    cam.set_roi(Roi::parse("64x48+10+20").unwrap()).unwrap();
    cam.start().unwrap();
    let f = cam.next_frame(WAIT).unwrap();
    assert_eq!(
        (f.width, f.height, f.format),
        (64, 48, PixelFormat::Yuv420p)
    );
    assert_eq!(f.data.len(), PixelFormat::Yuv420p.buffer_len(64, 48));
    assert_eq!(f.data[0], (10 + 3 * 20) as u8);
    // A webcam has no trigger: only free-run is offered, and the error lists it.
    let e = cam
        .set_trigger(TriggerSetting {
            mode: TriggerMode::Software,
            source: TriggerSource::Software,
        })
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotSupported);
    assert!(e.to_string().contains("offered: free-run"), "{e}");
}

#[test]
fn software_trigger_delivers_exactly_one_frame_per_fire() {
    let (control, mut cam) = fo323c();
    cam.set_trigger(TriggerSetting {
        mode: TriggerMode::Software,
        source: TriggerSource::Software,
    })
    .unwrap();
    assert_eq!(cam.trigger().unwrap().mode, TriggerMode::Software);
    // Through the feature model too: the trigger feature reads back as software (raw 2).
    assert_eq!(cam.get_raw(Feature::Trigger).unwrap(), 2);
    assert_eq!(cam.store().snapshot().raw(Feature::Trigger), Some(2));
    cam.start().unwrap();
    // No fire, no frame: the device thread waits without pulling frames.
    let e = cam.next_frame(Duration::from_millis(200)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    let mut sequences = Vec::new();
    for _ in 0..5 {
        cam.fire_trigger().unwrap();
        let f = cam.next_frame(WAIT).unwrap();
        sequences.push(f.sequence);
        // Exactly one: nothing else is queued after the frame of this fire.
        assert!(cam.next_frame(Duration::from_millis(100)).is_err());
    }
    assert_eq!(sequences, vec![0, 1, 2, 3, 4]);
    assert_eq!(cam.stats().delivered, 5);
    assert_eq!(control.pending_triggers(), 0);

    // Three fires at once give three frames, no more.
    for _ in 0..3 {
        cam.fire_trigger().unwrap();
    }
    for _ in 0..3 {
        cam.next_frame(WAIT).unwrap();
    }
    assert!(cam.next_frame(Duration::from_millis(100)).is_err());

    // Back to free-run: frames flow without fires.
    cam.set_trigger(TriggerSetting::FREE_RUN).unwrap();
    for _ in 0..3 {
        cam.next_frame(WAIT).unwrap();
    }
    cam.stop().unwrap();
    // A fire out of software-trigger mode is an error naming the mode.
    let e = cam.fire_trigger().unwrap_err();
    assert!(e.to_string().contains("trigger mode free-run"), "{e}");
}

#[test]
fn external_trigger_answers_pulses_on_its_line_only() {
    let (control, mut cam) = fo323c();
    cam.set_trigger(TriggerSetting {
        mode: TriggerMode::External,
        source: TriggerSource::Line(2),
    })
    .unwrap();
    assert_eq!(cam.trigger().unwrap().to_string(), "external from line2");
    cam.start().unwrap();
    control.pulse_trigger_line(1);
    assert!(cam.next_frame(Duration::from_millis(200)).is_err());
    control.pulse_trigger_line(2);
    let f = cam.next_frame(WAIT).unwrap();
    assert_eq!(f.sequence, 0);
    assert!(cam.next_frame(Duration::from_millis(100)).is_err());
    cam.stop().unwrap();
    let e = cam
        .set_trigger(TriggerSetting {
            mode: TriggerMode::External,
            source: TriggerSource::Line(7),
        })
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("trigger source line7 (offered: line0, line1, line2, line3)"),
        "{e}"
    );
}
