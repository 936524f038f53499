//! The sequence folder format: round trips for every pixel format, each bad-input case with an error
//! naming the file, per-frame (not fatal) corruption, and readers that never panic on random bytes.

use std::path::Path;
use std::sync::Arc;

use brushcam::geometry::Pose;
use brushcam::imaging::{BayerPattern, Frame, PixelFormat};
use brushcam::sequence::{
    pgm, pose_csv, PoseStatus, Sequence, SequenceError, SequenceInfo, SequenceWriter,
};
use brushcam::sim::{
    path, CameraModel, LightLevels, Renderer, SensorModel, SensorSettings, Surface,
};
use proptest::prelude::*;

fn info(format: PixelFormat) -> SequenceInfo {
    SequenceInfo {
        width: 16,
        height: 12,
        pixel_format: format,
        fps: 30.0,
        px_per_mm: Some(18.0),
        lens: None,
    }
}

fn test_frame(format: PixelFormat, k: u8) -> Frame {
    let n = format.buffer_len(16, 12);
    let data = (0..n)
        .map(|i| (i as u8).wrapping_mul(7).wrapping_add(k))
        .collect();
    Frame::new(format, 16, 12, data).unwrap()
}

#[test]
fn every_format_round_trips_with_white_frames_and_truth() {
    for format in [
        PixelFormat::Bayer8(BayerPattern::Gbrg),
        PixelFormat::Gray8,
        PixelFormat::Rgb8,
        PixelFormat::Yuv420p,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let info = info(format);
        let mut w = SequenceWriter::create(dir.path(), &info).unwrap();
        let frames: Vec<Frame> = (0..3).map(|k| test_frame(format, k)).collect();
        for f in &frames {
            w.write_frame(f).unwrap();
        }
        w.write_white(&test_frame(format, 99)).unwrap();
        let truth = vec![
            Pose::ORIGIN,
            Pose::new(1.5, -2.25, 0.01),
            Pose::new(3.0, 1.0 / 3.0, -0.02),
        ];
        w.write_truth(&truth).unwrap();

        let s = Sequence::open(dir.path()).unwrap();
        assert_eq!(s.info(), &info);
        assert_eq!((s.len(), s.white_len()), (3, 1));
        for (k, f) in s.frames().enumerate() {
            let f = f.unwrap();
            assert_eq!(f.data, frames[k].data, "{format}");
            assert_eq!(f.sequence, k as u64);
        }
        assert_eq!(s.white_frame(0).unwrap().data, test_frame(format, 99).data);
        assert_eq!(s.truth().unwrap().unwrap(), truth);
        assert!(matches!(s.frame(3), Err(SequenceError::NoSuchFrame { .. })));
    }
}

#[test]
fn simulated_scan_round_trips() {
    let cam = CameraModel::webcam_barrel();
    let surface = Arc::new(Surface::white_paper(1));
    let mut r = Renderer::new(surface, cam.clone(), SensorModel::default(), 1);
    let poses = path::stationary(2, (500.0, 500.0));
    let dir = tempfile::tempdir().unwrap();
    let info = SequenceInfo {
        width: cam.width,
        height: cam.height,
        pixel_format: cam.format,
        fps: cam.fps,
        px_per_mm: Some(cam.px_per_mm),
        lens: cam.lens.map(Into::into),
    };
    let mut w = SequenceWriter::create(dir.path(), &info).unwrap();
    let f = r.render(
        poses[0],
        None,
        &SensorSettings::default(),
        &LightLevels::default(),
    );
    w.write_frame(&f).unwrap();
    let s = Sequence::open(dir.path()).unwrap();
    assert_eq!(s.info().lens, cam.lens.map(Into::into));
    assert_eq!(s.frame(0).unwrap().data, f.data);
    // The writer refuses a frame of another format.
    let wrong = test_frame(PixelFormat::Gray8, 0);
    assert!(matches!(
        w.write_frame(&wrong),
        Err(SequenceError::Mismatch { .. })
    ));
}

fn write_seq(dir: &Path, format: PixelFormat, n: usize) {
    let mut w = SequenceWriter::create(dir, &info(format)).unwrap();
    for k in 0..n {
        w.write_frame(&test_frame(format, k as u8)).unwrap();
    }
}

#[test]
fn bad_folders_fail_to_open_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let e = Sequence::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("sequence.toml") && e.contains("missing"), "{e}");

    write_seq(dir.path(), PixelFormat::Gray8, 4);
    std::fs::remove_file(dir.path().join("frames/000002.pgm")).unwrap();
    let e = Sequence::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("000002.pgm") && e.contains("without gaps"),
        "{e}"
    );

    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Gray8, 1);
    std::fs::remove_dir_all(dir.path().join("frames")).unwrap();
    let e = Sequence::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("frames") && e.contains("missing frames folder"),
        "{e}"
    );

    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Gray8, 1);
    let toml = dir.path().join("sequence.toml");
    let text = std::fs::read_to_string(&toml)
        .unwrap()
        .replace("gray8", "gray12");
    std::fs::write(&toml, text).unwrap();
    let e = Sequence::open(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("sequence.toml") && e.contains("unknown pixel_format \"gray12\""),
        "{e}"
    );
}

#[test]
fn corrupt_or_wrong_size_frames_are_per_frame_errors() {
    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Bayer8(BayerPattern::Rggb), 4);
    let frames = dir.path().join("frames");
    std::fs::write(frames.join("000001.pgm"), b"P5\n16 12\n255\nshort").unwrap();
    std::fs::write(frames.join("000002.pgm"), pgm::encode(8, 12, &[0; 96])).unwrap();
    // A stray file is ignored with a warning.
    std::fs::write(frames.join("notes.txt"), b"operator notes").unwrap();
    let s = Sequence::open(dir.path()).unwrap();
    assert_eq!(s.len(), 4);
    let results: Vec<_> = s.frames().collect();
    assert!(results[0].is_ok() && results[3].is_ok());
    let e1 = results[1].as_ref().unwrap_err().to_string();
    assert!(
        e1.contains("000001.pgm") && e1.contains("truncated"),
        "{e1}"
    );
    let e2 = results[2].as_ref().unwrap_err().to_string();
    assert!(
        e2.contains("000002.pgm") && e2.contains("8x12") && e2.contains("16x12"),
        "{e2}"
    );

    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Yuv420p, 1);
    std::fs::write(dir.path().join("frames/000000.yuv"), [0u8; 10]).unwrap();
    let e = Sequence::open(dir.path())
        .unwrap()
        .frame(0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("000000.yuv") && e.contains("10 bytes"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Rgb8, 1);
    std::fs::write(dir.path().join("frames/000000.png"), b"\x89PNG garbage").unwrap();
    let e = Sequence::open(dir.path())
        .unwrap()
        .frame(0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("000000.png") && e.contains("PNG"), "{e}");
}

#[test]
fn writer_never_overwrites_recorded_frames_unless_asked() {
    let dir = tempfile::tempdir().unwrap();
    write_seq(dir.path(), PixelFormat::Gray8, 5);
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, b"keep me").unwrap();
    let e = SequenceWriter::create(dir.path(), &info(PixelFormat::Gray8)).unwrap_err();
    assert!(matches!(e, SequenceError::AlreadyExists { .. }), "{e}");
    // Overwriting replaces the frames (no stale frame 3 or 4 survives) and nothing else.
    let mut w = SequenceWriter::create_overwriting(dir.path(), &info(PixelFormat::Gray8)).unwrap();
    w.write_frame(&test_frame(PixelFormat::Gray8, 0)).unwrap();
    assert_eq!(Sequence::open(dir.path()).unwrap().len(), 1);
    assert_eq!(std::fs::read(&notes).unwrap(), b"keep me");
}

#[test]
fn pose_csv_file_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("poses.csv");
    let rows = vec![
        (Pose::ORIGIN, PoseStatus::Ok),
        (Pose::new(2.0, 3.0, 0.1), PoseStatus::Lost),
    ];
    pose_csv::write(&p, &rows).unwrap();
    assert_eq!(pose_csv::read(&p).unwrap(), rows);
    let e = pose_csv::read(&dir.path().join("absent.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.csv"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn pgm_reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let _ = pgm::decode(&bytes, Path::new("x.pgm"));
    }

    #[test]
    fn pgm_reader_never_panics_on_mangled_headers(
        w in 0u64..40, h in 0u64..40, maxval in 0u64..300, junk in proptest::collection::vec(any::<u8>(), 0..64),
    ) {
        let mut bytes = format!("P5\n{w} {h}\n{maxval}\n").into_bytes();
        bytes.extend(junk);
        let _ = pgm::decode(&bytes, Path::new("x.pgm"));
    }

    #[test]
    fn toml_reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = SequenceInfo::parse(&text, Path::new("sequence.toml"));
        let framed = format!("width = 4\nheight = 4\nfps = 30.0\npixel_format = \"gray8\"\n{text}");
        let _ = SequenceInfo::parse(&framed, Path::new("sequence.toml"));
    }

    #[test]
    fn csv_reader_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let _ = pose_csv::parse(&bytes, Path::new("truth.csv"));
        let mut with_header = b"frame,x,y,theta,status\n".to_vec();
        with_header.extend(&bytes);
        let _ = pose_csv::parse(&with_header, Path::new("truth.csv"));
    }
}
