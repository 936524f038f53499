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

use std::sync::Arc;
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
use crate::calibration::{CalibrationCamera, ManualStep, Step, Workflow, WorkflowOptions};
use crate::device::camera::mock::{controller_lights, fixed_lights, sim_renderer};
use crate::device::camera::{
    CameraError, CameraHandle, CameraIdentity, Feature, FeatureInfo, FeatureMode, VideoMode,
};
use crate::device::preset::DevicePreset;
use crate::geometry::Pose;
use crate::imaging::{Frame, PixelFormat};
use crate::sim::{CameraModel, LightLevels, Renderer, SensorModel, Surface};

use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::engine_link::EngineLink;
use super::super::state::ConsoleState;
use super::histogram::{draw_chart, saturation_line};

/// The wizard.
pub struct CalibrationOverlay {
    workflow: Workflow,
    rng: ChaCha8Rng,
    /// The simulated scanner was switched to a paper stack (and must be switched back).
    on_paper: bool,
    was_scripted: bool,
    started: bool,
    message: Option<String>,
    /// Where the active-profile mark goes; `None`: the user's profile directory.
    profiles_dir: Option<std::path::PathBuf>,
    /// The devices' settings when the wizard began (Esc puts them back), and the profile then
    /// in force.
    before: Option<(DevicePreset, Option<String>)>,
}

impl CalibrationOverlay {
    /// A wizard with the default options and the console's resolution.
    pub fn new(state: &ConsoleState) -> Self {
        Self::with_options(WorkflowOptions {
            px_per_mm: state.px_per_mm,
            // A frame a UI tick at most, never blocking the screen.
            frame_timeout: Duration::from_millis(5),
            ..WorkflowOptions::default()
        })
    }

    pub fn with_options(options: WorkflowOptions) -> Self {
        CalibrationOverlay {
            workflow: Workflow::new(options),
            rng: ChaCha8Rng::seed_from_u64(0x000c_a11b),
            on_paper: false,
            was_scripted: false,
            started: false,
            message: None,
            profiles_dir: None,
            before: None,
        }
    }

    /// Keeps the active-profile mark in `dir` instead of the user's profile directory.
    pub fn with_profiles_dir(mut self, dir: std::path::PathBuf) -> Self {
        self.profiles_dir = Some(dir);
        self
    }

    pub fn workflow(&self) -> &Workflow {
        &self.workflow
    }

    /// First tick: the simulated scanner goes onto a paper stack; the engine starts tapping.
    fn begin(&mut self, host: &mut OverlayHost<'_>) {
        self.started = true;
        // What Esc restores: the devices' read-back, not what the panels last drew.
        if let Err(e) = host.rig.read_back_all() {
            tracing::warn!("reading the settings before the wizard: {e}");
        }
        let snap = host.rig.store.snapshot();
        self.before = Some((
            DevicePreset::from_state(&snap, "settings from before the wizard"),
            snap.profile,
        ));
        if let Some(e) = host.engine {
            e.set_frame_tap(true);
        }
        let Some(control) = host.rig.mock.clone() else {
            return;
        };
        self.was_scripted = host.rig.is_scripted();
        let model = match host.state.format {
            PixelFormat::Yuv420p => CameraModel::webcam(),
            f => CameraModel::fo323c().with_format(f),
        };
        let lights = match &host.rig.light_state {
            Some(s) => controller_lights(s.clone()),
            None => fixed_lights(LightLevels::default()),
        };
        let paper = Arc::new(Surface::white_paper(7));
        control.set_renderer(sim_renderer(
            Renderer::new(paper, model, SensorModel::default(), 7),
            lights,
        ));
        control.set_pose(Pose::new(1024.0, 1024.0, 0.0));
        self.on_paper = true;
    }

    /// Puts the simulated scanner back on its document and stops the tap.
    fn end(&mut self, host: &mut OverlayHost<'_>) {
        if let Some(e) = host.engine {
            e.set_frame_tap(false);
        }
        if !self.on_paper {
            return;
        }
        self.on_paper = false;
        let (Some(control), Some(surface)) = (host.rig.mock.clone(), host.rig.surface.clone())
        else {
            return;
        };
        let model = match host.state.format {
            PixelFormat::Yuv420p => CameraModel::webcam(),
            f => CameraModel::fo323c().with_format(f),
        };
        let lights = match &host.rig.light_state {
            Some(s) => controller_lights(s.clone()),
            None => fixed_lights(LightLevels::default()),
        };
        control.set_renderer(sim_renderer(
            Renderer::new(surface, model, SensorModel::default(), 1),
            lights,
        ));
        control.set_pose(host.rig.home);
        if self.was_scripted {
            host.rig.set_scripted(true);
        }
    }

    /// Puts back the camera and light settings from before the wizard (Esc) and says so.
    fn restore(&mut self, host: &mut OverlayHost<'_>) {
        let Some((before, profile)) = self.before.take() else {
            host.state
                .info("calibration wizard closed (nothing was changed)");
            return;
        };
        let report = before.apply(&mut host.rig.camera, Some(&mut *host.rig.light));
        host.rig.store.set_profile(profile);
        let text = format!(
            "calibration wizard left: settings from before it restored ({})",
            report.summary()
        );
        if report.refused.is_empty() {
            host.state.info(text);
        } else {
            host.state.error(text);
        }
    }

    /// Applies the finished calibration: the gain map to the engine, the profile marked active.
    fn apply(&mut self, host: &mut OverlayHost<'_>) {
        match (self.workflow.applied_flat_field(), host.engine) {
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
        if let Some(saved) = self.workflow.data().saved.clone() {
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
}

/// The console's camera handle with frames from the engine's tap.
struct ConsoleCamera<'a> {
    handle: &'a mut CameraHandle,
    engine: Option<&'a EngineLink>,
}

impl CalibrationCamera for ConsoleCamera<'_> {
    fn identity(&mut self) -> Result<CameraIdentity, CameraError> {
        Ok(CameraHandle::identity(self.handle).clone())
    }
    fn profile_name(&self) -> String {
        CameraHandle::profile(self.handle).name()
    }
    fn feature_info(&mut self, feature: Feature) -> Result<FeatureInfo, CameraError> {
        CameraHandle::feature_info(self.handle, feature)
    }
    fn get_raw(&mut self, feature: Feature) -> Result<u32, CameraError> {
        CameraHandle::get_raw(self.handle, feature)
    }
    fn set_raw(&mut self, feature: Feature, raw: u32) -> Result<(), CameraError> {
        CameraHandle::set_raw(self.handle, feature, raw)
    }
    fn get_absolute(&mut self, feature: Feature) -> Result<f64, CameraError> {
        CameraHandle::get_absolute(self.handle, feature)
    }
    fn set_absolute(&mut self, feature: Feature, value: f64) -> Result<(), CameraError> {
        CameraHandle::set_absolute(self.handle, feature, value)
    }
    fn get_mode(&mut self, feature: Feature) -> Result<FeatureMode, CameraError> {
        CameraHandle::get_mode(self.handle, feature)
    }
    fn set_manual(&mut self, feature: Feature) -> Result<(), CameraError> {
        CameraHandle::set_feature_mode(self.handle, feature, FeatureMode::Manual)
    }
    fn current_mode(&mut self) -> Result<VideoMode, CameraError> {
        CameraHandle::current_mode(self.handle)
    }
    fn frame(&mut self, timeout: Duration) -> Result<Option<Frame>, CameraError> {
        match self.engine {
            Some(e) => Ok(e.tapped_frame()),
            None => CalibrationCamera::frame(self.handle, timeout),
        }
    }
}

impl Overlay for CalibrationOverlay {
    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        let phase = self.workflow.phase().clone();
        match key.code {
            KeyCode::Esc => {
                self.end(host);
                self.restore(host);
                return OverlayOutcome::Close;
            }
            KeyCode::Enter | KeyCode::Char('a') => match phase {
                Phase::Manual(_) => self.workflow.confirm(),
                Phase::Review => self.workflow.accept(),
                Phase::Done => {
                    self.end(host);
                    self.apply(host);
                    return OverlayOutcome::Close;
                }
                _ => {}
            },
            KeyCode::Char('s') if matches!(phase, Phase::Manual(_)) => {
                self.workflow.skip("skipped in the wizard")
            }
            KeyCode::Char('r') => self.workflow.redo(),
            KeyCode::Char('+') | KeyCode::Right => self.workflow.adjust(1),
            KeyCode::Char('-') | KeyCode::Left => self.workflow.adjust(-1),
            _ => {}
        }
        OverlayOutcome::Keep
    }

    fn tick(&mut self, host: &mut OverlayHost<'_>) {
        if !self.started {
            self.begin(host);
        }
        if *self.workflow.phase() != Phase::Measuring {
            return;
        }
        let mock = host.rig.mock.clone();
        let rng = &mut self.rng;
        let mut mover = |_i: usize| {
            if let Some(c) = &mock {
                c.set_pose(Pose::new(
                    rng.gen_range(0.0..4096.0),
                    rng.gen_range(0.0..4096.0),
                    rng.gen_range(-3.1..3.1),
                ));
            }
        };
        let mut cam = ConsoleCamera {
            handle: &mut host.rig.camera,
            engine: host.engine,
        };
        if let Err(e) = self
            .workflow
            .poll(&mut cam, &mut *host.rig.light, &mut mover)
        {
            self.message = Some(e.to_string());
        }
    }

    fn area(&self, screen: Rect) -> Rect {
        super::super::component::centered(screen, 90, 90)
    }
}

impl Component for CalibrationOverlay {
    fn draw(&mut self, state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let wf = &self.workflow;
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
