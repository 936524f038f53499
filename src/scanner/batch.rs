//! A recorded sequence through the scan step, frame by frame in order: the loop of
//! `brushcam mosaic` and of the whole-run benchmark.
//!
//! [`RunMode::Sequential`] reads, converts and mosaics each frame in turn on the calling thread.
//! [`RunMode::Pipelined`] overlaps the stages on both cores: a reader thread (file read and PGM
//! decode), two converter threads taking alternate frames (demosaicing and flat field, each
//! with a copy of the step's [`FramePipeline`]: the costliest stage) and the calling thread
//! (registration and paste, in frame order), joined by bounded channels. Buffers go round: the
//! reader fills frames from a pool the converters give back, the converters swap their outputs
//! with plane buffers the calling thread gives back, so that a run allocates its buffers once.
//! The conversion is deterministic and the step sees the frames in the same order, so both
//! modes give the same poses and mosaic.

use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender};

use crate::imaging::{Frame, FramePipeline, PixelFormat};
use crate::mosaic::Engine;
use crate::sequence::{Sequence, SequenceError};

use super::scan::{ScanSink, ScanStep, Scanned, StepOutcome};
use super::ScannerError;

/// Frames in flight between two stages (and buffers in each pool): enough to ride out a slow
/// frame in one stage, small enough to keep memory at a few frames.
const QUEUE_DEPTH: usize = 4;

/// How [`run_sequence`] runs the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunMode {
    /// One stage after the other on the calling thread.
    Sequential,
    /// Read, convert and mosaic on three threads over bounded channels.
    Pipelined,
}

/// Busy time of each stage over a run (in the pipelined mode the stages overlap, so they add up
/// to more than the wall time).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunTimes {
    /// Reading the frame files and decoding them.
    pub read: Duration,
    /// Demosaicing, flat field (and lens correction).
    pub convert: Duration,
    /// The engine less its paste: registration, tracking, keyframes; and the sinks.
    pub register: Duration,
    /// Pasting into the mosaic (the engine's own paste time).
    pub paste: Duration,
    /// The whole loop.
    pub wall: Duration,
    /// Frames handed to the observer (read or not).
    pub frames: usize,
}

/// What the caller of [`run_sequence`] does with each frame.
pub trait RunObserver {
    /// Frame `index` could not be read (the run goes on; the next frame's gap spans it).
    fn unreadable(
        &mut self,
        index: usize,
        error: &SequenceError,
        step: &ScanStep,
    ) -> Result<(), ScannerError>;
    /// The step's sink: every converted frame with its report (a refiner takes its gray plane).
    fn scanned(&mut self, _frame: &Scanned<'_>, _engine: &mut Engine) -> Result<(), ScannerError> {
        Ok(())
    }
    /// The step's outcome for frame `index`; an error stops the run.
    fn outcome(
        &mut self,
        index: usize,
        outcome: StepOutcome,
        step: &ScanStep,
    ) -> Result<(), ScannerError>;
}

/// The observer as the step's sink.
struct ObserverSink<'a, O: ?Sized>(&'a mut O);

impl<O: RunObserver + ?Sized> ScanSink for ObserverSink<'_, O> {
    fn scanned(&mut self, frame: &Scanned<'_>, engine: &mut Engine) -> Result<(), ScannerError> {
        self.0.scanned(frame, engine)
    }
}

/// Runs every frame of `seq` through `step` (mosaicking them all), in order, telling `observer`
/// about each. Errors are the observer's (or a stage thread's panic, as a sink error).
pub fn run_sequence<O: RunObserver + ?Sized>(
    seq: &Sequence,
    step: &mut ScanStep,
    mode: RunMode,
    observer: &mut O,
) -> Result<RunTimes, ScannerError> {
    match mode {
        RunMode::Sequential => run_sequential(seq, step, observer),
        RunMode::Pipelined => run_pipelined(seq, step, observer),
    }
}

/// An empty frame of the sequence's format, for a pool (filled by [`Sequence::read_frame_into`]).
fn pool_frame(format: PixelFormat) -> Frame {
    Frame {
        format,
        width: 0,
        height: 0,
        sequence: 0,
        timestamp: Duration::ZERO,
        data: Vec::new(),
    }
}

/// Adds the engine's paste time of `outcome` to `times` and the rest of `spent` to registration.
fn account(times: &mut RunTimes, outcome: &StepOutcome, spent: Duration) {
    let paste = match outcome {
        StepOutcome::Processed(r) => r.times.paste,
        _ => Duration::ZERO,
    };
    times.paste += paste;
    times.register += spent.saturating_sub(paste);
}

fn run_sequential<O: RunObserver + ?Sized>(
    seq: &Sequence,
    step: &mut ScanStep,
    observer: &mut O,
) -> Result<RunTimes, ScannerError> {
    let started = Instant::now();
    let mut times = RunTimes::default();
    let mut frame = pool_frame(seq.info().pixel_format);
    let mut file = Vec::new();
    // Converting outside the step, with a copy of its pipeline, times the conversion apart and
    // is the pipelined mode's path on one thread.
    let mut pipeline = step.pipeline().clone();
    let expected = step.engine().frame_size();
    for k in 0..seq.len() {
        times.frames += 1;
        let t = Instant::now();
        let read = seq.read_frame_into(k, &mut file, &mut frame);
        times.read += t.elapsed();
        if let Err(e) = read {
            observer.unreadable(k, &e, step)?;
            continue;
        }
        let t = Instant::now();
        let converted = convert(&mut pipeline, &frame, expected);
        times.convert += t.elapsed();
        let t = Instant::now();
        let outcome = step.process_converted(
            frame.sequence,
            frame.width,
            frame.height,
            converted.map(|c| (c.gray, c.rgb)),
            true,
            &mut [&mut ObserverSink(observer)],
        )?;
        account(&mut times, &outcome, t.elapsed());
        observer.outcome(k, outcome, step)?;
    }
    times.wall = started.elapsed();
    Ok(times)
}

/// Converts `frame` if it has the engine's size `expected` (the step rejects it otherwise, and
/// never converts it); the planes or why the conversion failed.
fn convert<'p>(
    pipeline: &'p mut FramePipeline,
    frame: &Frame,
    expected: (u32, u32),
) -> Result<crate::imaging::ProcessedFrame<'p>, String> {
    if (frame.width, frame.height) != expected {
        return Err(String::new());
    }
    pipeline.process(frame).map_err(|e| e.to_string())
}

/// A read frame, with the file buffer it was read through.
struct FrameSlot {
    frame: Frame,
    file: Vec<u8>,
}

/// Converted planes going to the mosaicking stage.
struct Planes {
    gray: Vec<u8>,
    rgb: Vec<u8>,
}

/// What the reader hands the converter.
enum Read {
    Frame(usize, Box<FrameSlot>),
    Unreadable(usize, SequenceError),
}

/// What the converter hands the mosaicking stage.
enum Converted {
    Frame {
        index: usize,
        sequence: u64,
        width: u32,
        height: u32,
        planes: Box<Planes>,
        result: Result<(), String>,
    },
    Unreadable(usize, SequenceError),
}

/// Converter threads taking alternate frames. Chosen when conversion (demosaicing and flat field)
/// cost more than registration and paste together; since the demosaicing interleave was fixed it
/// costs about half of them (1.1 against 2.5 ms a frame), so one converter would keep up too,
/// but on the loaded 2-core machine one and two converters, with queues of 2 or 4, measured the
/// same within the run-to-run noise (`benches/wholerun.rs`), and two is what has been tested.
const CONVERTERS: usize = 2;

fn run_pipelined<O: RunObserver + ?Sized>(
    seq: &Sequence,
    step: &mut ScanStep,
    observer: &mut O,
) -> Result<RunTimes, ScannerError> {
    let started = Instant::now();
    let format = seq.info().pixel_format;
    let expected = step.engine().frame_size();
    let pool = CONVERTERS * (QUEUE_DEPTH + 2);
    let (free_frames_tx, free_frames_rx) = bounded::<Box<FrameSlot>>(pool);
    let (free_planes_tx, free_planes_rx) = bounded::<Box<Planes>>(pool);
    // Every buffer of the run, made now; each pool holds more than its queues plus the ones in
    // the stages' hands, so that no stage waits for a buffer while a queue has room.
    for _ in 0..pool {
        let _ = free_frames_tx.send(Box::new(FrameSlot {
            frame: pool_frame(format),
            file: Vec::new(),
        }));
        let _ = free_planes_tx.send(Box::new(Planes {
            gray: Vec::new(),
            rgb: Vec::new(),
        }));
    }
    // Frame k goes through converter k % CONVERTERS; the mosaicking stage takes them back in the
    // same order, so that the step sees the frames in sequence.
    let (read_txs, read_rxs): (Vec<_>, Vec<_>) = (0..CONVERTERS)
        .map(|_| bounded::<Read>(QUEUE_DEPTH))
        .unzip();
    let (conv_txs, conv_rxs): (Vec<_>, Vec<_>) = (0..CONVERTERS)
        .map(|_| bounded::<Converted>(QUEUE_DEPTH))
        .unzip();
    let n = seq.len();
    let mut times = RunTimes::default();
    let result = std::thread::scope(|s| {
        let reader = s.spawn(move || read_stage(seq, n, free_frames_rx, read_txs));
        let converters: Vec<_> = read_rxs
            .into_iter()
            .zip(conv_txs)
            .map(|(input, out)| {
                let pipeline = step.pipeline().clone();
                let (free_frames, free_planes) = (free_frames_tx.clone(), free_planes_rx.clone());
                s.spawn(move || {
                    convert_stage(pipeline, expected, input, free_frames, free_planes, out)
                })
            })
            .collect();
        // Only the converters give frame slots back: when they have gone, the reader stops.
        drop((free_frames_tx, free_planes_rx));
        let mosaicked = mosaic_stage(step, observer, conv_rxs, free_planes_tx, &mut times);
        // The stages end when their input closes: the reader after the last frame, or every
        // stage as soon as the one after it has gone (an observer's error drops the receivers).
        let read = reader.join();
        let mut panicked = read.is_err();
        times.read = read.unwrap_or_default();
        for c in converters {
            match c.join() {
                Ok(busy) => times.convert += busy,
                Err(_) => panicked = true,
            }
        }
        if panicked {
            return Err(ScannerError::Sink {
                message: "a stage thread of the pipelined run panicked".into(),
            });
        }
        mosaicked
    });
    times.wall = started.elapsed();
    result.map(|()| times)
}

/// Reads frames `0..n` into pooled slots; its busy time.
fn read_stage(
    seq: &Sequence,
    n: usize,
    free: Receiver<Box<FrameSlot>>,
    out: Vec<Sender<Read>>,
) -> Duration {
    let mut busy = Duration::ZERO;
    let mut spare: Option<Box<FrameSlot>> = None;
    for k in 0..n {
        let mut slot = match spare.take() {
            Some(s) => s,
            None => match free.recv() {
                Ok(s) => s,
                Err(_) => break,
            },
        };
        let t = Instant::now();
        let FrameSlot { frame, file } = &mut *slot;
        let read = seq.read_frame_into(k, file, frame);
        busy += t.elapsed();
        let msg = match read {
            Ok(()) => Read::Frame(k, slot),
            Err(e) => {
                // The slot stays here for the next frame.
                spare = Some(slot);
                Read::Unreadable(k, e)
            }
        };
        if out[k % out.len()].send(msg).is_err() {
            break;
        }
    }
    busy
}

/// Converts the read frames into pooled planes; its busy time.
fn convert_stage(
    mut pipeline: FramePipeline,
    expected: (u32, u32),
    input: Receiver<Read>,
    free_frames: Sender<Box<FrameSlot>>,
    free_planes: Receiver<Box<Planes>>,
    out: Sender<Converted>,
) -> Duration {
    let mut busy = Duration::ZERO;
    for msg in input {
        let msg = match msg {
            Read::Unreadable(k, e) => Converted::Unreadable(k, e),
            Read::Frame(index, slot) => {
                let Ok(mut planes) = free_planes.recv() else {
                    break;
                };
                let t = Instant::now();
                let f = &slot.frame;
                let result = convert(&mut pipeline, f, expected).map(|_| ());
                if result.is_ok() {
                    let Planes { gray, rgb } = &mut *planes;
                    pipeline.swap_outputs(rgb, gray);
                }
                busy += t.elapsed();
                let (sequence, width, height) = (f.sequence, f.width, f.height);
                // The reader may have stopped already: then the slot is dropped.
                let _ = free_frames.send(slot);
                Converted::Frame {
                    index,
                    sequence,
                    width,
                    height,
                    planes,
                    result,
                }
            }
        };
        if out.send(msg).is_err() {
            break;
        }
    }
    busy
}

/// Registers and pastes the converted frames in order, on the calling thread.
fn mosaic_stage<O: RunObserver + ?Sized>(
    step: &mut ScanStep,
    observer: &mut O,
    inputs: Vec<Receiver<Converted>>,
    free_planes: Sender<Box<Planes>>,
    times: &mut RunTimes,
) -> Result<(), ScannerError> {
    // Frame k from converter k % n, until the converter whose turn it is has finished.
    for k in 0.. {
        let Ok(msg) = inputs[k % inputs.len()].recv() else {
            break;
        };
        times.frames += 1;
        match msg {
            Converted::Unreadable(k, e) => observer.unreadable(k, &e, step)?,
            Converted::Frame {
                index,
                sequence,
                width,
                height,
                planes,
                result,
            } => {
                let t = Instant::now();
                let outcome = step.process_converted(
                    sequence,
                    width,
                    height,
                    result.map(|()| (&planes.gray[..], &planes.rgb[..])),
                    true,
                    &mut [&mut ObserverSink(&mut *observer)],
                )?;
                account(times, &outcome, t.elapsed());
                let _ = free_planes.send(planes);
                observer.outcome(index, outcome, step)?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use crate::imaging::{BayerPattern, DemosaicMethod, FlatField};
    use crate::mosaic::{EngineConfig, TrackStatus};
    use crate::scanner::test_frames;
    use crate::sequence::{SequenceInfo, SequenceWriter};

    /// Keeps every outcome's pose and the indices of unreadable frames.
    #[derive(Default)]
    struct Collect {
        poses: Vec<(usize, Pose, TrackStatus)>,
        unreadable: Vec<usize>,
        scanned: usize,
    }

    impl RunObserver for Collect {
        fn unreadable(
            &mut self,
            index: usize,
            _: &SequenceError,
            _: &ScanStep,
        ) -> Result<(), ScannerError> {
            self.unreadable.push(index);
            Ok(())
        }
        fn scanned(&mut self, f: &Scanned<'_>, _: &mut Engine) -> Result<(), ScannerError> {
            assert_eq!(f.rgb.len(), 3 * f.gray.len());
            self.scanned += 1;
            Ok(())
        }
        fn outcome(
            &mut self,
            index: usize,
            outcome: StepOutcome,
            _: &ScanStep,
        ) -> Result<(), ScannerError> {
            let StepOutcome::Processed(r) = outcome else {
                panic!("frame {index}: {outcome:?}");
            };
            self.poses.push((index, r.pose, r.status));
            Ok(())
        }
    }

    /// A Bayer sequence of 48 frames (a smooth texture moving 2 px a frame) with frame 20
    /// corrupt.
    fn sequence(dir: &std::path::Path) -> Sequence {
        let info = SequenceInfo {
            width: 160,
            height: 120,
            pixel_format: PixelFormat::Bayer8(BayerPattern::Rggb),
            fps: 30.0,
            px_per_mm: None,
            lens: None,
        };
        let mut w = SequenceWriter::create(dir, &info).unwrap();
        for mut f in test_frames(48, 2) {
            f.format = info.pixel_format;
            w.write_frame(&f).unwrap();
        }
        std::fs::write(dir.join("frames").join("000020.pgm"), b"P5\n160 120\n255\n").unwrap();
        Sequence::open(dir).unwrap()
    }

    fn step() -> ScanStep {
        let engine = Engine::new(EngineConfig::default(), 160, 120).unwrap();
        // A gain sloping across the frame, so that the flat field changes every pixel.
        let gains: Vec<f32> = (0..160 * 120)
            .map(|i| 1.0 + 0.002 * (i % 160) as f32)
            .collect();
        let flat = FlatField::from_gains(160, 120, 1, &gains, None).unwrap();
        ScanStep::new(
            engine,
            FramePipeline::new(DemosaicMethod::Bilinear, Some(flat)),
        )
    }

    fn mosaic_bytes(step: &ScanStep) -> Vec<u8> {
        let mut png = Vec::new();
        crate::output::png::encode_png(
            step.canvas(),
            &mut png,
            std::path::Path::new("m.png"),
            None,
        )
        .unwrap();
        png
    }

    #[test]
    fn pipelined_run_equals_the_sequential_run_and_the_plain_step() {
        let dir = tempfile::tempdir().unwrap();
        let seq = sequence(dir.path());
        let mut runs = Vec::new();
        for mode in [RunMode::Sequential, RunMode::Pipelined] {
            let mut s = step();
            let mut c = Collect::default();
            let times = run_sequence(&seq, &mut s, mode, &mut c).unwrap();
            assert_eq!(times.frames, 48);
            assert_eq!(c.unreadable, [20], "{mode:?}");
            assert_eq!(c.scanned, 47);
            runs.push((c.poses, mosaic_bytes(&s), s.counters()));
        }
        // The reference: every readable frame through the step's own `process`.
        let mut s = step();
        let mut poses = Vec::new();
        for k in 0..seq.len() {
            let Ok(f) = seq.frame(k) else { continue };
            let StepOutcome::Processed(r) = s.process(&f, true, &mut []).unwrap() else {
                panic!("frame {k}");
            };
            poses.push((k, r.pose, r.status));
        }
        let reference = (poses, mosaic_bytes(&s), s.counters());
        assert_eq!(runs[0], reference, "sequential");
        assert_eq!(runs[1], reference, "pipelined");
        // Frame 20 missing shows as a gap; the track held: frame 47 is 94 px right of frame 0
        // (measured 94.005).
        assert_eq!(reference.2.missing, 1);
        let last = reference.0.last().unwrap().1;
        assert!(
            (last.x - 94.0).abs() < 0.5 && last.y.abs() < 0.5,
            "{last:?}"
        );
    }

    #[test]
    fn an_observer_error_stops_the_pipelined_run() {
        struct StopAt(usize);
        impl RunObserver for StopAt {
            fn unreadable(
                &mut self,
                _: usize,
                _: &SequenceError,
                _: &ScanStep,
            ) -> Result<(), ScannerError> {
                Ok(())
            }
            fn outcome(
                &mut self,
                index: usize,
                _: StepOutcome,
                _: &ScanStep,
            ) -> Result<(), ScannerError> {
                if index == self.0 {
                    return Err(ScannerError::Sink {
                        message: format!("stop at {index}"),
                    });
                }
                Ok(())
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let seq = sequence(dir.path());
        let mut s = step();
        let err = run_sequence(&seq, &mut s, RunMode::Pipelined, &mut StopAt(5)).unwrap_err();
        assert!(err.to_string().contains("stop at 5"), "{err}");
        assert_eq!(s.counters().processed, 6);
    }
}
