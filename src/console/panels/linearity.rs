//! The linearity test in the console (issue 15 point 3, thesis Fig. 16): the shutter doubled
//! from 50 us until the response saturates, each step a device job (set the shutter), then the
//! tapped live frames after it measured; the chart (a ratatui `Chart`: log2 exposure across, DN
//! up) grows with each step, per channel, with the fitted lines, the onset of non-linearity and
//! the saturation point as the analysis ([`crate::calibration::linearity`]) finds them. The
//! shutter is put back on close. The simulated scanner is put on a white paper stack for the
//! test ([`super::white_target`]); on real devices the operator puts it on the white target. The
//! samples plot the exposure the camera reports after each step (it rounds to its shutter steps),
//! and a finished sweep is saved as `linearity.csv` and `linearity.png` in the sessions folder
//! (`linearity-N/`, [`crate::output::linearity`]).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::{Axis, Block, Borders, Chart, Clear, Dataset, GraphType, Paragraph, Widget};

use crate::calibration::linearity::{analyse, saturated, Sample, CHANNEL_NAMES, DEFAULT_TOLERANCE};
use crate::calibration::planes::Planes;
use crate::device::camera::Feature;
use crate::output::linearity::{write, LinearityData};

use super::super::app::{DeviceJob, Done};
use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::devices::Rig;
use super::super::state::ConsoleState;
use super::white_target::WhiteTarget;

/// The first exposure and the number of doublings at most.
const START_S: f64 = 50e-6;
const MAX_STEPS: usize = 16;
/// Tapped frames skipped after a shutter change (frames exposed before it may still come).
const SETTLE_FRAMES: usize = 2;

/// The overlay.
pub struct LinearityOverlay {
    samples: Vec<Sample>,
    step: usize,
    /// The shutter job of the current step has answered.
    set_done: Arc<AtomicBool>,
    /// The shutter refused the step's exposure.
    failed: Arc<AtomicBool>,
    waiting_job: bool,
    skipped: usize,
    finished: bool,
    /// The shutter before the test, read by the first step's job.
    original_raw: Arc<Mutex<Option<u32>>>,
    started: bool,
    message: Option<String>,
    /// The exposure the camera reported after the current step's set, seconds.
    actual: Arc<Mutex<Option<f64>>>,
    white: WhiteTarget,
    /// The first step was asked for (the target is in place).
    sweeping: bool,
    /// Where a finished sweep's files go (a new `linearity-N/` in it).
    sessions: PathBuf,
    saved: Option<PathBuf>,
}

impl LinearityOverlay {
    /// The test, its files saved under `sessions`.
    pub fn new(sessions: &Path) -> Self {
        LinearityOverlay {
            samples: Vec::new(),
            step: 0,
            set_done: Arc::new(AtomicBool::new(false)),
            failed: Arc::new(AtomicBool::new(false)),
            waiting_job: false,
            skipped: 0,
            finished: false,
            original_raw: Arc::new(Mutex::new(None)),
            started: false,
            message: None,
            actual: Arc::new(Mutex::new(None)),
            white: WhiteTarget::default(),
            sweeping: false,
            sessions: sessions.to_path_buf(),
            saved: None,
        }
    }

    /// The folder a finished sweep was saved in.
    pub fn saved(&self) -> Option<&Path> {
        self.saved.as_deref()
    }

    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    fn exposure(&self) -> f64 {
        START_S * 2f64.powi(self.step as i32)
    }

    fn set_shutter(&mut self, host: &mut OverlayHost<'_>) {
        let exposure = self.exposure();
        let done = self.set_done.clone();
        done.store(false, Ordering::Release);
        self.waiting_job = true;
        self.skipped = 0;
        let failed = self.failed.clone();
        let original = self.original_raw.clone();
        let actual = self.actual.clone();
        let job: DeviceJob = Box::new(move |rig: &mut Rig| -> Done {
            {
                let mut o = original.lock().unwrap_or_else(|e| e.into_inner());
                if o.is_none() {
                    *o = rig.camera.get_raw(Feature::Shutter).ok();
                }
            }
            let reported = match rig.camera.set_absolute(Feature::Shutter, exposure) {
                Ok(()) => rig.camera.get_absolute(Feature::Shutter).ok(),
                Err(e) => {
                    // Past the shutter's range: the sweep ends with what it has.
                    tracing::warn!("linearity: shutter {exposure} s: {e}");
                    failed.store(true, Ordering::Release);
                    None
                }
            };
            *actual.lock().unwrap_or_else(|e| e.into_inner()) = reported;
            done.store(true, Ordering::Release);
            Box::new(|_| {})
        });
        host.device("linearity step", job);
    }

    /// The sweep is over: the files are saved (once), the camera and the scene put back.
    fn finish(&mut self, host: &mut OverlayHost<'_>) {
        self.finished = true;
        self.restore(host);
        if self.saved.is_some() || self.samples.is_empty() {
            return;
        }
        let report = match analyse(&self.samples, DEFAULT_TOLERANCE) {
            Ok(r) => r,
            Err(e) => {
                self.message = Some(format!("not saved: {e}"));
                return;
            }
        };
        let dir = match super::super::session::create_numbered_dir(&self.sessions, "linearity") {
            Ok(d) => d,
            Err(e) => {
                self.message = Some(format!("not saved: {e}"));
                return;
            }
        };
        let data = LinearityData {
            shutter: &self.samples,
            report: &report,
            light: &[],
            light_report: None,
        };
        match write(&dir, &data, false) {
            Ok([csv, png]) => {
                host.state.info(format!(
                    "linearity saved: {} and {}",
                    csv.display(),
                    png.display()
                ));
                self.saved = Some(dir);
            }
            Err(e) => self.message = Some(format!("not saved: {e}")),
        }
    }

    fn restore(&mut self, host: &mut OverlayHost<'_>) {
        if let Some(e) = host.engine {
            e.set_frame_tap(false);
        }
        self.white.end(host);
        let raw = self
            .original_raw
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        if let Some(raw) = raw {
            host.device(
                "linearity: shutter back",
                Box::new(move |rig: &mut Rig| -> Done {
                    if let Err(e) = rig.camera.set_raw(Feature::Shutter, raw) {
                        tracing::warn!("restoring the shutter: {e}");
                    }
                    Box::new(|_| {})
                }),
            );
        }
    }
}

impl Component for LinearityOverlay {
    fn draw(&mut self, _state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let block = Block::default()
            .borders(Borders::ALL)
            .title("linearity test (white target)");
        let inner = block.inner(area);
        block.render(area, buf);
        let [chart_area, text_area] =
            Layout::vertical([Constraint::Min(8), Constraint::Length(6)]).areas(inner);
        let report = analyse(&self.samples, DEFAULT_TOLERANCE).ok();
        let colours = [Color::Red, Color::Green, Color::Blue];
        let points: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|c| {
                self.samples
                    .iter()
                    .filter_map(|s| s.means[c].map(|m| (s.x.log2(), m)))
                    .collect()
            })
            .collect();
        let lo = START_S.log2();
        let hi = self
            .samples
            .last()
            .map_or(lo + 1.0, |s| s.x.log2())
            .max(lo + 1.0);
        let lines: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|c| {
                let fit = report.as_ref().and_then(|r| r.channels[c]);
                fit.map(|f| {
                    (0..=40)
                        .map(|k| {
                            let lx = lo + (hi - lo) * k as f64 / 40.0;
                            (lx, f.line(2f64.powf(lx)).clamp(0.0, 255.0))
                        })
                        .collect()
                })
                .unwrap_or_default()
            })
            .collect();
        let mut datasets = Vec::new();
        for c in 0..3 {
            if points[c].is_empty() {
                continue;
            }
            datasets.push(
                Dataset::default()
                    .name(CHANNEL_NAMES[c])
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::default().fg(colours[c]))
                    .data(&points[c]),
            );
            datasets.push(
                Dataset::default()
                    .marker(Marker::Dot)
                    .graph_type(GraphType::Scatter)
                    .style(Style::default().fg(Color::DarkGray))
                    .data(&lines[c]),
            );
        }
        let chart = Chart::new(datasets)
            .x_axis(
                Axis::default()
                    .title("shutter (log2 s)")
                    .bounds([lo, hi])
                    .labels([
                        format!("{:.0} us", START_S * 1e6),
                        format!("{:.1} ms", 2f64.powf(hi) * 1e3),
                    ]),
            )
            .y_axis(
                Axis::default()
                    .title("response (DN)")
                    .bounds([0.0, 255.0])
                    .labels(["0", "128", "255"]),
            );
        chart.render(chart_area, buf);
        let mut text: Vec<Line> = Vec::new();
        match &report {
            Some(r) => {
                for l in r.lines("s") {
                    text.push(Line::from(l));
                }
            }
            None => text.push(Line::from(format!(
                "measuring: step {} at {:.3} ms...",
                self.step + 1,
                self.exposure() * 1e3
            ))),
        }
        if self.finished {
            // Saturated when every channel reached its plateau by the analysis (the sweep's own
            // stop rule wants three flat steps, which a channel reaching it last may not get
            // before the shutter's range ends).
            let every = report.as_ref().is_some_and(|r| {
                let fits: Vec<_> = r.channels.iter().flatten().collect();
                !fits.is_empty() && fits.iter().all(|f| f.saturation.is_some())
            });
            text.push(Line::from(if every || saturated(&self.samples) {
                "done (saturated). Esc: close; the shutter is put back"
            } else {
                "stopped before saturation (shutter range). Esc: close"
            }));
        }
        if let Some(m) = &self.message {
            text.push(Line::styled(m.clone(), Style::default().fg(Color::Red)));
        }
        Paragraph::new(text).render(text_area, buf);
    }
}

impl Overlay for LinearityOverlay {
    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        if self.finished {
            return;
        }
        let Some(engine) = host.engine else {
            self.message = Some("start the engine (the live view) first".into());
            return;
        };
        engine.set_frame_tap(true);
        if !self.started {
            self.started = true;
            if let Err(e) = self.white.begin(host, "linearity-paper") {
                self.message = Some(e);
            }
            return;
        }
        if !self.white.ready(host) {
            return;
        }
        if !self.sweeping {
            // The white target is under the camera: the first step.
            self.sweeping = true;
            self.set_shutter(host);
            return;
        }
        if self.waiting_job && !self.set_done.load(Ordering::Acquire) {
            return;
        }
        self.waiting_job = false;
        if self.failed.load(Ordering::Acquire) {
            self.finish(host);
            return;
        }
        let Some(frame) = engine.tapped_frame() else {
            return;
        };
        if self.skipped < SETTLE_FRAMES {
            self.skipped += 1;
            return;
        }
        let means = match Planes::from_frame(&frame) {
            Ok(p) => p.channel_means(),
            Err(e) => {
                self.message = Some(e.to_string());
                return;
            }
        };
        let reported = *self.actual.lock().unwrap_or_else(|e| e.into_inner());
        self.samples.push(Sample {
            x: reported.unwrap_or_else(|| self.exposure()),
            means,
        });
        self.step += 1;
        if saturated(&self.samples) || self.step >= MAX_STEPS {
            self.finish(host);
        } else {
            self.set_shutter(host);
        }
    }

    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        match key.code {
            KeyCode::Esc | KeyCode::Char('q') => {
                self.restore(host);
                OverlayOutcome::Close
            }
            _ => OverlayOutcome::Keep,
        }
    }
}
