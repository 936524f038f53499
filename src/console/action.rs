//! Operator actions and the default key bindings. Actions are plain data (serde, so bindings can
//! live in a config file later); the app turns them into device and engine calls.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// Panels that take the arrow keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Focus {
    Camera,
    Light,
    Preview,
}

impl Focus {
    pub fn next(self) -> Self {
        match self {
            Focus::Camera => Focus::Light,
            Focus::Light => Focus::Preview,
            Focus::Preview => Focus::Camera,
        }
    }

    pub fn previous(self) -> Self {
        self.next().next()
    }
}

/// Everything the operator can ask for.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    Quit,
    Help,
    FocusNext,
    FocusPrevious,
    /// Start or pause mosaicking.
    ToggleMosaicking,
    Reset,
    Save,
    /// Live camera view instead of the mosaic.
    ToggleLiveView,
    Fit,
    ToggleFollow,
    ZoomIn,
    ZoomOut,
    /// Pan the preview by cells.
    Pan(i8, i8),
    ToggleHistogramLog,
    /// Next preview graphics mode: half-blocks, kitty, sixel (those the terminal speaks).
    TogglePreviewGraphics,
    /// Steer the simulated scanner: world pixels and radians.
    Steer(f64, f64, f64),
    /// Switch the simulated scanner between its scripted path and key steering.
    ToggleScriptedPath,
    /// Select the previous / next row of the focused panel.
    Up,
    Down,
    /// Step the selected value: `Fine(+1)` is one step up, `Coarse(-1)` a big step down.
    Fine(i8),
    Coarse(i8),
    /// Type an exact value for the selected row.
    BeginEdit,
    /// Toggle auto mode of the selected camera feature.
    ToggleAuto,
    /// One-push adjustment of the selected camera feature.
    OnePush,
    LightsOff,
    /// Open the calibration wizard overlay (issue 6).
    Calibrate,
    /// Pick a calibration profile or settings preset and apply it.
    PickSettings,
    /// Save the settings in force as a preset.
    SavePreset,
    /// Reconnect the camera after a loss or a hang.
    Reconnect,
    /// Open the focus view: nine areas with their sharpness (issue 15).
    FocusView,
    /// Open the camera-modes overlay: video modes, region of interest, trigger (issue 15).
    CameraModes,
    /// Open the linearity test: shutter doubled to saturation, chart per channel (issue 15).
    Linearity,
    /// Open the relief capture: a set lit by each segment at every rest (issue 17).
    Relief,
    /// Start or stop recording the raw stream into a sequence folder.
    ToggleRecording,
    /// Answers of the confirmation dialogs (not bound to keys directly).
    ConfirmQuit,
    ConfirmReset,
    ConfirmSaveQuit,
}

/// Steering step of the simulated scanner per key press, world pixels (Shift: four times more).
pub const STEER_STEP: f64 = 6.0;
/// Turning step per key press, radians (about 1 degree).
pub const TURN_STEP: f64 = 0.0175;

/// The default binding of a key in normal mode (no dialog or text entry open).
pub fn default_binding(key: KeyEvent, focus: Focus) -> Option<Action> {
    // Terminals differ in whether an upper-case letter carries SHIFT; the letter's case decides.
    let shift = key.modifiers.contains(KeyModifiers::SHIFT)
        || matches!(key.code, KeyCode::Char(c) if c.is_ascii_uppercase());
    let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
    let steer = if shift { 4.0 * STEER_STEP } else { STEER_STEP };
    Some(match key.code {
        KeyCode::Char('c') if ctrl => Action::Quit,
        KeyCode::Char('q') => Action::Quit,
        KeyCode::Char('?') | KeyCode::F(1) => Action::Help,
        KeyCode::Tab => Action::FocusNext,
        KeyCode::BackTab => Action::FocusPrevious,
        KeyCode::Char(' ') => Action::ToggleMosaicking,
        KeyCode::Char('R') => Action::Reset,
        KeyCode::Char('s') => Action::Save,
        KeyCode::Char('v') => Action::ToggleLiveView,
        KeyCode::Char('f') => Action::Fit,
        KeyCode::Char('F') => Action::ToggleFollow,
        KeyCode::Char('+') | KeyCode::Char('=') => Action::ZoomIn,
        KeyCode::Char('-') => Action::ZoomOut,
        KeyCode::Char('g') => Action::ToggleHistogramLog,
        KeyCode::Char('b') => Action::TogglePreviewGraphics,
        KeyCode::Char('i') | KeyCode::Char('I') => Action::Steer(0.0, -steer, 0.0),
        KeyCode::Char('k') | KeyCode::Char('K') => Action::Steer(0.0, steer, 0.0),
        KeyCode::Char('j') | KeyCode::Char('J') => Action::Steer(-steer, 0.0, 0.0),
        KeyCode::Char('l') | KeyCode::Char('L') => Action::Steer(steer, 0.0, 0.0),
        KeyCode::Char('u') => Action::Steer(0.0, 0.0, -TURN_STEP),
        KeyCode::Char('o') => Action::Steer(0.0, 0.0, TURN_STEP),
        KeyCode::Char('p') => Action::ToggleScriptedPath,
        KeyCode::Char('a') => Action::ToggleAuto,
        KeyCode::Char('1') => Action::OnePush,
        KeyCode::Char('0') => Action::LightsOff,
        KeyCode::Char('c') => Action::Calibrate,
        KeyCode::Char('P') => Action::PickSettings,
        KeyCode::Char('w') => Action::SavePreset,
        KeyCode::Char('x') => Action::Reconnect,
        KeyCode::Char('z') => Action::FocusView,
        KeyCode::Char('m') => Action::CameraModes,
        KeyCode::Char('n') => Action::Linearity,
        KeyCode::Char('d') => Action::Relief,
        KeyCode::Char('r') => Action::ToggleRecording,
        KeyCode::Enter => Action::BeginEdit,
        KeyCode::Up if focus == Focus::Preview => Action::Pan(0, -1),
        KeyCode::Down if focus == Focus::Preview => Action::Pan(0, 1),
        KeyCode::Left if focus == Focus::Preview => Action::Pan(-1, 0),
        KeyCode::Right if focus == Focus::Preview => Action::Pan(1, 0),
        KeyCode::Up => Action::Up,
        KeyCode::Down => Action::Down,
        KeyCode::Left => Action::Fine(-1),
        KeyCode::Right => Action::Fine(1),
        KeyCode::PageUp => Action::Coarse(1),
        KeyCode::PageDown => Action::Coarse(-1),
        _ => return None,
    })
}

/// Every binding with its description, for the help overlay (one source of truth with
/// [`default_binding`], checked by a test).
pub const HELP: &[(&str, &str)] = &[
    ("Space", "start / pause mosaicking"),
    ("s", "save session (mosaic.png, poses.csv, settings.toml)"),
    ("R", "reset the mosaic (asks when unsaved)"),
    ("q, Ctrl-C", "quit (asks when the mosaic is unsaved)"),
    ("Tab / Shift-Tab", "focus camera, light, preview panel"),
    ("Up / Down", "select feature or light segment"),
    ("Left / Right", "fine step of the selected value"),
    ("PgUp / PgDn", "coarse step of the selected value"),
    ("Enter", "type an exact value (Enter apply, Esc cancel)"),
    ("a", "toggle auto mode of the selected feature"),
    ("1", "one-push adjustment of the selected feature"),
    ("0", "all lights off"),
    ("v", "live camera view / mosaic"),
    ("f", "fit the whole mosaic"),
    ("F", "follow the camera"),
    ("+ / -", "zoom in / out"),
    ("arrows (preview)", "pan"),
    ("g", "histogram linear / log"),
    ("b", "preview: half-blocks / kitty / sixel graphics"),
    ("i j k l (I J K L)", "steer the simulated scanner (x4)"),
    ("u / o", "turn the simulated scanner"),
    ("p", "scripted path / key steering"),
    ("x", "reconnect the camera"),
    ("c", "calibration wizard"),
    ("z", "focus view: nine areas, sharpness, tilt hint"),
    ("m", "camera modes: video mode, region of interest, trigger"),
    (
        "n",
        "linearity test on the white target: response chart, onset, saturation",
    ),
    (
        "d",
        "relief capture: at each rest a set lit by each segment, saved as relief-N/",
    ),
    ("r", "record the raw stream to recording-N/ (again: stop)"),
    ("P", "apply a calibration profile or settings preset"),
    ("w", "save the settings in force as a preset"),
    ("? / F1", "this help"),
];

#[cfg(test)]
mod tests {
    use super::*;

    fn key(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    #[test]
    fn arrows_depend_on_focus() {
        assert_eq!(
            default_binding(key(KeyCode::Up), Focus::Camera),
            Some(Action::Up)
        );
        assert_eq!(
            default_binding(key(KeyCode::Up), Focus::Preview),
            Some(Action::Pan(0, -1))
        );
        assert_eq!(
            default_binding(key(KeyCode::PageDown), Focus::Light),
            Some(Action::Coarse(-1))
        );
        assert_eq!(Focus::Camera.next().next().next(), Focus::Camera);
        assert_eq!(Focus::Light.previous(), Focus::Camera);
    }

    #[test]
    fn every_single_key_in_help_is_bound() {
        for (keys, _) in HELP {
            for k in keys.split([',', '/', ' ']).map(str::trim) {
                if k.chars().count() == 1 {
                    let c = k.chars().next().unwrap_or(' ');
                    let ev = KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE);
                    assert!(
                        default_binding(ev, Focus::Camera).is_some(),
                        "help lists unbound {c:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn actions_serialise() {
        let t = toml::to_string(&std::collections::BTreeMap::from([("k", Action::Save)])).unwrap();
        assert!(t.contains("save"), "{t}");
    }
}
