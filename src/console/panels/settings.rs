//! Calibration profiles and settings presets in the console: the picker overlay (`P`) lists the
//! calibration profiles and the saved presets (`presets/*.toml` and every session's
//! `settings.toml` under the sessions folder); Enter applies the selected one in full and says
//! what was applied and what the devices refused. `w` saves the settings in force (from the
//! device store) as a preset. Profiles and presets go through [`DevicePreset::apply`], so the
//! panels show what the devices read back afterwards.

use std::path::{Path, PathBuf};

use crossterm::event::{KeyCode, KeyEvent};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Clear, Paragraph, Widget};

use crate::calibration::CalibrationProfile;
use crate::device::preset::DevicePreset;
use crate::device::state::DeviceStore;

use super::super::app::{App, Done};
use super::super::component::{Component, Overlay, OverlayHost, OverlayOutcome};
use super::super::devices::Rig;
use super::super::state::ConsoleState;

/// What an entry of the picker is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickKind {
    /// A calibration profile (camera settings, lights and the gain map).
    Profile,
    /// A settings preset or a session's `settings.toml` (camera settings and lights).
    Preset,
}

/// One entry of the picker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PickItem {
    pub kind: PickKind,
    pub path: PathBuf,
}

/// The presets folder under the sessions folder.
pub fn presets_dir(sessions: &Path) -> PathBuf {
    sessions.join("presets")
}

/// Every calibration profile in `profiles` and every preset and session `settings.toml` under
/// `sessions`, profiles first, each group sorted by path.
pub fn list_items(profiles: Option<&Path>, sessions: &Path) -> Vec<PickItem> {
    let mut items = Vec::new();
    if let Some(dir) = profiles {
        if let Ok(list) = CalibrationProfile::list(dir) {
            let mut paths: Vec<_> = list.into_iter().map(|p| p.path).collect();
            paths.sort();
            items.extend(paths.into_iter().map(|path| PickItem {
                kind: PickKind::Profile,
                path,
            }));
        }
    }
    let mut presets: Vec<PathBuf> = Vec::new();
    let files = |dir: &Path| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .collect()
    };
    presets.extend(
        files(&presets_dir(sessions))
            .into_iter()
            .filter(|p| p.extension().is_some_and(|e| e == "toml")),
    );
    presets.extend(
        files(sessions)
            .into_iter()
            .map(|d| d.join("settings.toml"))
            .filter(|p| p.is_file()),
    );
    presets.sort();
    items.extend(presets.into_iter().map(|path| PickItem {
        kind: PickKind::Preset,
        path,
    }));
    items
}

/// Applies a calibration profile in full, as a device job: camera settings and lights (judged
/// by read-back), the gain map to the engine; the store names the profile in force. With
/// `only_if_fits`, a profile of another camera model or video mode is not applied (said why).
pub fn apply_profile(host: &mut OverlayHost<'_>, path: &Path, only_if_fits: bool) {
    let profile = match CalibrationProfile::load(path) {
        Ok(p) => p,
        Err(e) => {
            host.state.error(format!("calibration not applied: {e}"));
            return;
        }
    };
    let path = path.to_path_buf();
    let name = format!("applying calibration {}", path.display());
    host.device(
        name,
        Box::new(move |rig: &mut Rig| -> Done {
            let ident = rig.camera.identity().clone();
            let mode = rig.camera.current_mode().ok();
            let flat = profile.flat_field().clone();
            let fits = mode.as_ref().is_some_and(|m| {
                m.format == profile.flat.pixel_format
                    && (m.width, m.height) == (flat.width(), flat.height())
            }) && profile.camera.vendor == ident.vendor
                && profile.camera.model == ident.model;
            if !fits && only_if_fits {
                let text = format!(
                    "active calibration {} is for {} {} ({}x{} {}), not this camera: not applied",
                    path.display(),
                    profile.camera.vendor,
                    profile.camera.model,
                    flat.width(),
                    flat.height(),
                    profile.flat.pixel_format
                );
                return Box::new(move |app: &mut App| app.state.info(text));
            }
            let report = profile.apply(&mut rig.camera, &mut rig.light);
            rig.store.set_profile(Some(path.display().to_string()));
            // The lens' remap table is built here, on the device worker, not on the UI thread.
            let lens = crate::calibration::lens::store::undistort_map_for(
                &profile.flat.metadata,
                flat.width(),
                flat.height(),
                &path.display().to_string(),
            );
            Box::new(move |app: &mut App| {
                let gain_map = match (fits, app.engine()) {
                    (true, Some(e)) => {
                        e.set_flat_field(Some(flat));
                        match lens {
                            Ok(map) => {
                                let on = map.is_some();
                                e.set_lens(map);
                                if on {
                                    "gain map and lens"
                                } else {
                                    "gain map"
                                }
                            }
                            Err(err) => {
                                tracing::warn!("lens not applied: {err}");
                                "gain map (lens not applied: see the log)"
                            }
                        }
                    }
                    (true, None) => "no engine for the gain map",
                    (false, _) => "gain map not applied (another camera or video mode)",
                };
                let text = format!(
                    "calibration {} applied: {gain_map}, {}",
                    path.display(),
                    report.summary()
                );
                for line in report.applied.iter() {
                    tracing::info!("profile: {line}");
                }
                if report.refused.is_empty() && fits {
                    app.state.info(text);
                } else {
                    app.state.error(text);
                }
            })
        }),
    );
}

/// Applies a preset file (or a session's `settings.toml`) as a device job; the store names it.
pub fn apply_preset(host: &mut OverlayHost<'_>, path: &Path) {
    let preset = match DevicePreset::load(path) {
        Ok(p) => p,
        Err(e) => {
            host.state.error(format!("preset not applied: {e}"));
            return;
        }
    };
    let path = path.to_path_buf();
    let name = format!("applying preset {}", path.display());
    host.device(
        name,
        Box::new(move |rig: &mut Rig| -> Done {
            let report = preset.apply(&mut rig.camera, Some(&mut rig.light));
            rig.store.set_profile(Some(path.display().to_string()));
            Box::new(move |app: &mut App| {
                let text = format!("preset {} applied: {}", path.display(), report.summary());
                if report.refused.is_empty() {
                    app.state.info(text);
                } else {
                    app.state.error(text);
                }
            })
        }),
    );
}

/// Saves the settings in force (the device store's read-back) as a new preset under
/// `presets_dir(sessions)`; never overwrites one.
pub fn save_preset(
    store: &DeviceStore,
    state: &mut ConsoleState,
    sessions: &Path,
) -> Option<PathBuf> {
    let dir = presets_dir(sessions);
    if let Err(e) = std::fs::create_dir_all(&dir) {
        state.error(format!("cannot create {}: {e}", dir.display()));
        return None;
    }
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
        .to_string()
        .replace(':', "-");
    let mut path = dir.join(format!("{stamp}.toml"));
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = dir.join(format!("{stamp}-{n}.toml"));
    }
    let snap = store.snapshot();
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let preset = DevicePreset::from_state(&snap, name);
    match preset.save(&path) {
        Ok(()) => {
            state.info(format!("settings saved as preset {}", path.display()));
            Some(path)
        }
        Err(e) => {
            state.error(format!("saving the preset: {e}"));
            None
        }
    }
}

/// The picker overlay.
pub struct SettingsPicker {
    items: Vec<PickItem>,
    selected: usize,
}

impl SettingsPicker {
    pub fn new(items: Vec<PickItem>) -> Self {
        SettingsPicker { items, selected: 0 }
    }

    pub fn items(&self) -> &[PickItem] {
        &self.items
    }
}

impl Overlay for SettingsPicker {
    fn key(&mut self, key: KeyEvent, host: &mut OverlayHost<'_>) -> OverlayOutcome {
        let n = self.items.len();
        match key.code {
            KeyCode::Esc | KeyCode::Char('q') => OverlayOutcome::Close,
            KeyCode::Up if n > 0 => {
                self.selected = (self.selected + n - 1) % n;
                OverlayOutcome::Keep
            }
            KeyCode::Down if n > 0 => {
                self.selected = (self.selected + 1) % n;
                OverlayOutcome::Keep
            }
            KeyCode::Enter => {
                if let Some(item) = self.items.get(self.selected).cloned() {
                    match item.kind {
                        PickKind::Profile => apply_profile(host, &item.path, false),
                        PickKind::Preset => apply_preset(host, &item.path),
                    };
                }
                OverlayOutcome::Close
            }
            _ => OverlayOutcome::Keep,
        }
    }
}

impl Component for SettingsPicker {
    fn draw(&mut self, _state: &ConsoleState, area: Rect, buf: &mut Buffer) {
        Clear.render(area, buf);
        let mut lines: Vec<Line> = Vec::new();
        if self.items.is_empty() {
            lines.push(Line::raw(
                "no calibration profiles and no presets yet (c calibrates, w saves a preset)",
            ));
        }
        for (i, item) in self.items.iter().enumerate() {
            let kind = match item.kind {
                PickKind::Profile => "profile",
                PickKind::Preset => "preset ",
            };
            let text = format!("{kind}  {}", item.path.display());
            let style = if i == self.selected {
                Style::default()
                    .fg(Color::Black)
                    .bg(Color::Yellow)
                    .add_modifier(Modifier::BOLD)
            } else {
                Style::default()
            };
            lines.push(Line::styled(text, style));
        }
        Paragraph::new(lines)
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .border_style(Style::default().fg(Color::Yellow))
                    .title(" Apply a calibration profile or settings preset ")
                    .title_bottom(" Up/Down select · Enter apply · Esc close "),
            )
            .render(area, buf);
    }
}
