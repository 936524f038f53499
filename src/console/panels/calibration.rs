//! The calibration wizard overlay (`c`, issue 6): runs the guided white-target calibration
//! ([`crate::calibration::Workflow`]) from the UI tick, one step a screen, with the histogram of
//! the frame the step last measured and the step's measurement; Enter accepts, `r` redoes, `+`/`-`
//! adjust the step's quantity by hand. Before step 1 it prompts for the thesis' manual set-up
//! (open the aperture, focus on texture, polariser to its dimmest): Enter when done, `s` skips
//! (noted as not confirmed). Esc leaves and puts back the camera and light settings
//! from before the wizard. At the end Enter applies the new gain map to the engine, keeps the
//! settings found and marks the profile active (and in force in the device store).
//!
//! Every device call goes through the camera handle and the tracked light controller, so the
//! panels behind the wizard show what the devices read back at every step.
//!
//! Frames come from the engine link's tap (the capture thread copies the newest raw frame while
//! the wizard is open), or straight from the camera when no engine runs. On the simulated scanner
//! the wizard puts a paper stack under the camera and moves it between snapshots itself.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crossterm::event::{KeyCode, KeyEvent};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget, Wrap};

use crate::calibration::workflow::Phase;
use crate::calibration::{ManualStep, Step, Workflow, WorkflowOptions, WorkflowView};
use crate::device::preset::DevicePreset;
use crate::geometry::Pose;
use crate::scanner::calibration::RigCamera;

use super::super::app::{App, Done};
use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::devices::Rig;
use super::super::state::ConsoleState;
use super::histogram::{draw_chart, saturation_line};
use super::white_target::WhiteTarget;

/// What a wizard step's device job needs: the workflow (it measures with the devices on the
/// worker thread), the simulated mover's random stream, the settings from before the wizard and
/// the last error.
struct Measure {
    workflow: Workflow,
    rng: ChaCha8Rng,
    /// The devices' settings when the wizard began (Esc puts them back), and the profile then
    /// in force.
    before: Option<(DevicePreset, Option<String>)>,
    message: Option<String>,
}

/// The wizard.
pub struct CalibrationOverlay {
    /// Locked by the UI thread only while the devices are home (keys and ticks run then), by a
    /// step's device job while it measures.
    measure: Arc<Mutex<Measure>>,
    /// What the screen shows, copied after every step's poll.
    view: WorkflowView,
    message: Option<String>,
    /// The paper stack under the simulated scanner while the wizard measures.
    white: WhiteTarget,
    started: bool,
    /// Where the active-profile mark goes; `None`: the user's profile directory.
    profiles_dir: Option<std::path::PathBuf>,
}

fn lock(m: &Mutex<Measure>) -> MutexGuard<'_, Measure> {
    // A job that panicked mid-step leaves the workflow as it was then; still the best there is.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl CalibrationOverlay {
    /// A wizard with the default options and the console's resolution.
    pub fn new(state: &ConsoleState) -> Self {
        Self::with_options(WorkflowOptions {
            px_per_mm: state.px_per_mm,
            // A frame a step job at most (the job runs on the device worker, not the UI thread).
            frame_timeout: Duration::from_millis(40),
            ..WorkflowOptions::default()
        })
    }

    pub fn with_options(options: WorkflowOptions) -> Self {
        let workflow = Workflow::new(options);
        let view = workflow.view();
        CalibrationOverlay {
            measure: Arc::new(Mutex::new(Measure {
                workflow,
                rng: ChaCha8Rng::seed_from_u64(0x000c_a11b),
                before: None,
                message: None,
            })),
            view,
            message: None,
            white: WhiteTarget::default(),
            started: false,
            profiles_dir: None,
        }
    }

    /// Keeps the active-profile mark in `dir` instead of the user's profile directory.
    pub fn with_profiles_dir(mut self, dir: std::path::PathBuf) -> Self {
        self.profiles_dir = Some(dir);
        self
    }

    /// What the wizard shows now.
    pub fn view(&self) -> &WorkflowView {
        &self.view
    }

    /// Copies what the screen shows out of the workflow (the devices are home: it is free).
    fn refresh_view(&mut self) {
        let m = lock(&self.measure);
        self.view = m.workflow.view();
        self.message = m.message.clone();
    }

    /// First tick: the settings to restore are read back (a device job), the simulated scanner
    /// goes onto a paper stack; the engine starts tapping.
    fn begin(&mut self, host: &mut OverlayHost<'_>) {
        self.started = true;
        let measure = self.measure.clone();
        host.device(
            "reading the settings before the wizard",
            Box::new(move |rig: &mut Rig| -> Done {
                // What Esc restores: the devices' read-back, not what the panels last drew.
                if let Err(e) = rig.read_back_all() {
                    tracing::warn!("reading the settings before the wizard: {e}");
                }
                let snap = rig.store.snapshot();
                lock(&measure).before = Some((
                    DevicePreset::from_state(&snap, "settings from before the wizard"),
                    snap.profile,
                ));
                Box::new(|_: &mut App| {})
            }),
        );
        if let Some(e) = host.engine {
            e.set_frame_tap(true);
        }
        if let Err(e) = self.white.begin(host, "wizard-paper") {
            lock(&self.measure).message = Some(e);
        }
    }

    /// Puts the paper stack under the simulated camera once its renderer is built; `false`
    /// while it is still being built (measuring waits).
    fn paper_ready(&mut self, host: &mut OverlayHost<'_>) -> bool {
        self.white.ready(host)
    }

    /// Puts the simulated scanner back on its document and stops the tap.
    fn end(&mut self, host: &mut OverlayHost<'_>) {
        if let Some(e) = host.engine {
            e.set_frame_tap(false);
        }
        self.white.end(host);
    }

    /// Puts back the camera and light settings from before the wizard (Esc), as a device job,
    /// and says so.
    fn restore(&mut self, host: &mut OverlayHost<'_>) {
        let Some((before, profile)) = lock(&self.measure).before.take() else {
            host.state
                .info("calibration wizard closed (nothing was changed)");
            return;
        };
        host.device(
            "restoring the settings from before the wizard",
            Box::new(move |rig: &mut Rig| -> Done {
                let report = before.apply(&mut rig.camera, Some(&mut rig.light));
                rig.store.set_profile(profile);
                Box::new(move |app: &mut App| {
                    let text = format!(
                        "calibration wizard left: settings from before it restored ({})",
                        report.summary()
                    );
                    if report.refused.is_empty() {
                        app.state.info(text);
                    } else {
                        app.state.error(text);
                    }
                })
            }),
        );
    }

    /// Applies the finished calibration: the gain map to the engine, the profile marked active.
    fn apply(&mut self, host: &mut OverlayHost<'_>) {
        let m = lock(&self.measure);
        match (m.workflow.applied_flat_field(), host.engine) {
            (Some(ff), Some(e)) => {
                e.set_flat_field(Some(ff));
                host.state
                    .info("calibration applied: the engine corrects with the new gain map");
            }
            (Some(_), None) => host
                .state
                .info("calibration saved (no engine running to apply it)"),
            (None, _) => host.state.error("no flat field to apply"),
        }
        if let Some(saved) = m.workflow.data().saved.clone() {
            let dir = match &self.profiles_dir {
                Some(d) => Ok(d.clone()),
                None => crate::calibration::profile::default_dir(),
            };
            // The settings the wizard found stay on the devices; they are this profile's.
            host.rig
                .store
                .set_profile(Some(saved.display().to_string()));
            match dir.and_then(|d| crate::calibration::profile::set_active(&d, &saved)) {
                Ok(()) => tracing::info!(profile = %saved.display(), "active calibration profile"),
                Err(e) => host.state.error(format!("marking the profile active: {e}")),
            }
        }
    }

    /// One poll of the measuring step, as a device job.
    fn measure_job(&mut self, host: &mut OverlayHost<'_>) {
        let measure = self.measure.clone();
        // Frames from the engine's tap while the engine owns the stream, else from the camera.
        let tap = host.engine.map(|e| e.tap());
        let name = format!("calibration: {}", self.view.step().title());
        host.device(
            name,
            Box::new(move |rig: &mut Rig| -> Done {
                let mut guard = lock(&measure);
                let Measure {
                    workflow,
                    rng,
                    message,
                    ..
                } = &mut *guard;
                let mock = rig.mock.clone();
                let mut mover = |_i: usize| {
                    if let Some(c) = &mock {
                        c.set_pose(Pose::new(
                            rng.gen_range(0.0..4096.0),
                            rng.gen_range(0.0..4096.0),
                            rng.gen_range(-3.1..3.1),
                        ));
                    }
                };
                let credits = RigCamera::credits_of(rig);
                let mut cam = match tap {
                    Some(t) => RigCamera::with_tap(&mut rig.camera, move || t.take()),
                    None => RigCamera::new(&mut rig.camera, credits),
                };
                if let Err(e) = workflow.poll(&mut cam, &mut rig.light, &mut mover) {
                    *message = Some(e.to_string());
                }
                Box::new(|_: &mut App| {})
            }),
        );
    }
}

impl Overlay for CalibrationOverlay {
    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        let phase = lock(&self.measure).workflow.phase().clone();
        match key.code {
            KeyCode::Esc => {
                self.end(host);
                self.restore(host);
                return OverlayOutcome::Close;
            }
            KeyCode::Enter | KeyCode::Char('a') => match phase {
                Phase::Manual(_) => lock(&self.measure).workflow.confirm(),
                Phase::Review => lock(&self.measure).workflow.accept(),
                Phase::Done => {
                    self.end(host);
                    self.apply(host);
                    return OverlayOutcome::Close;
                }
                _ => {}
            },
            KeyCode::Char('s')
                if matches!(phase, Phase::Manual(_))
                    || lock(&self.measure).workflow.step().skippable() =>
            {
                lock(&self.measure).workflow.skip("skipped in the wizard")
            }
            KeyCode::Char('r') => lock(&self.measure).workflow.redo(),
            KeyCode::Char('+') | KeyCode::Right => lock(&self.measure).workflow.adjust(1),
            KeyCode::Char('-') | KeyCode::Left => lock(&self.measure).workflow.adjust(-1),
            _ => {}
        }
        self.refresh_view();
        OverlayOutcome::Keep
    }

    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        if !self.started {
            self.begin(host);
        }
        // The step job before this one is done (ticks run with the devices home).
        self.refresh_view();
        if !self.paper_ready(host) || *self.view.phase() != Phase::Measuring {
            return;
        }
        self.measure_job(host);
    }

    fn area(&self, screen: Rect) -> Rect {
        super::super::component::centered(screen, 90, 90)
    }
}

impl Component for CalibrationOverlay {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let wf = &self.view;
        let step = wf.step();
        let block = Block::default()
            .borders(Borders::ALL)
            .border_style(
                Style::default()
                    .fg(Color::Yellow)
                    .add_modifier(Modifier::BOLD),
            )
            .title(match wf.manual_step() {
                Some(m) => format!(
                    " Calibration · before the measured steps, {} of {}: {} ",
                    m.letter(),
                    ManualStep::ALL.len(),
                    m.title()
                ),
                None => format!(
                    " Calibration · step {} of {}: {} ",
                    step.number(),
                    Step::ALL.len(),
                    step.title()
                ),
            })
            .title_bottom(if wf.manual_step().is_some() {
                " Enter done · s skip · Esc leave "
            } else if step.skippable() {
                " Enter accept · r redo · s skip · Esc leave "
            } else {
                " Enter accept · r redo · +/- adjust by hand · Esc leave "
            });
        let inner = block.inner(area);
        block.render(area, buf);
        let [steps_area, body] =
            Layout::horizontal([Constraint::Length(34), Constraint::Min(10)]).areas(inner);
        // The manual set-up and the steps, with where the wizard is.
        let current = wf.manual_step();
        let mut lines: Vec<Line> = ManualStep::ALL
            .iter()
            .map(|&m| {
                let record = wf.manual_records().iter().find(|r| r.step == m);
                let (mark, style) = match record {
                    Some(r) if r.confirmed => ("✓", Style::default().fg(Color::Green)),
                    Some(_) => ("–", Style::default().fg(Color::Yellow)),
                    None if current == Some(m) => (
                        "▶",
                        Style::default()
                            .fg(Color::Yellow)
                            .add_modifier(Modifier::BOLD),
                    ),
                    None => (" ", Style::default().fg(Color::DarkGray)),
                };
                Line::from(Span::styled(format!("{mark} {m}"), style))
            })
            .collect();
        lines.extend(Step::ALL.iter().map(|&s| {
            let (mark, style) = if current.is_some() {
                (" ", Style::default().fg(Color::DarkGray))
            } else if s < step || *wf.phase() == Phase::Done {
                ("✓", Style::default().fg(Color::Green))
            } else if s == step {
                (
                    "▶",
                    Style::default()
                        .fg(Color::Yellow)
                        .add_modifier(Modifier::BOLD),
                )
            } else {
                (" ", Style::default().fg(Color::DarkGray))
            };
            Line::from(Span::styled(format!("{mark} {s}"), style))
        }));
        Paragraph::new(lines).render(steps_area, buf);
        let [chart_area, sat_area, text_area] = Layout::vertical([
            Constraint::Percentage(45),
            Constraint::Length(1),
            Constraint::Min(3),
        ])
        .areas(body);
        match wf.histogram() {
            Some(h) => {
                draw_chart(h, state.histogram_log, chart_area, buf);
                Paragraph::new(saturation_line(h)).render(sat_area, buf);
            }
            None => Paragraph::new("no frame measured yet").render(chart_area, buf),
        }
        let mut text: Vec<Line> = Vec::new();
        match wf.phase() {
            Phase::Manual(m) => {
                text.push(Line::styled(
                    format!("by hand: {}", m.title()),
                    Style::default()
                        .fg(Color::Cyan)
                        .add_modifier(Modifier::BOLD),
                ));
                text.push(Line::raw(m.instruction()));
                text.push(Line::styled(
                    "Enter when done, s to skip (noted as not confirmed)",
                    Style::default().fg(Color::Green),
                ));
            }
            Phase::Measuring if self.white.building() => {
                text.push(Line::styled(
                    "putting the simulated scanner on a stack of white paper…",
                    Style::default().fg(Color::Cyan),
                ));
            }
            Phase::Measuring => {
                text.push(Line::styled(
                    format!("measuring… {}", step.instruction()),
                    Style::default().fg(Color::Cyan),
                ));
                if let Some(h) = &wf.hint {
                    text.push(Line::raw(h.clone()));
                }
            }
            Phase::Review => text.push(Line::styled(
                if step.adjustable() {
                    "result (Enter accept, r redo, +/- adjust by hand):"
                } else {
                    "result (Enter accept, r redo):"
                },
                Style::default().fg(Color::Green),
            )),
            Phase::Failed(m) => text.push(Line::styled(
                format!("failed: {m} (r redo)"),
                Style::default().fg(Color::Red),
            )),
            Phase::Done => text.push(Line::styled(
                "calibrated: Enter applies the gain map to the engine and makes this profile active",
                Style::default().fg(Color::Green).add_modifier(Modifier::BOLD),
            )),
        }
        let shown = match wf.phase() {
            Phase::Done => wf.outcomes().last(),
            _ => wf.current_outcome(),
        };
        if let Some(o) = shown {
            if *wf.phase() != Phase::Measuring {
                text.extend(o.lines.iter().map(|l| Line::raw(l.clone())));
            }
        }
        if let Some(m) = &self.message {
            text.push(Line::styled(m.clone(), Style::default().fg(Color::Red)));
        }
        Paragraph::new(text)
            .wrap(Wrap { trim: false })
            .render(text_area, buf);
    }
}
