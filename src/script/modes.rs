//! Script steps for camera modes (issue 15 point 5): `camera mode N|WxH [fps F]`,
//! `camera roi WxH+X+Y|full`, `camera trigger free-run|software|external [line N]` and
//! `camera trigger fire [N]`. Parsed here from the step's words, run against the rig's camera.

use crate::device::camera::{
    CameraError, CameraHandle, Roi, TriggerMode, TriggerSetting, TriggerSource, VideoMode,
};

/// Which video mode a `camera mode` step picks.
#[derive(Debug, Clone, PartialEq)]
pub enum ModePick {
    /// By its number in the `camera modes` list.
    Index(usize),
    /// By size (the first mode of that size).
    Size(u32, u32),
}

/// A camera-modes step.
#[derive(Debug, Clone, PartialEq)]
pub enum ModeStep {
    Mode {
        pick: ModePick,
        fps: Option<f64>,
    },
    /// `None`: the whole mode.
    Roi(Option<Roi>),
    Trigger(TriggerSetting),
    Fire(u64),
}

/// Parses the words after `camera` (each with its column); errors carry the column.
pub fn parse(words: &[(&str, usize)], end_column: usize) -> Result<ModeStep, (usize, String)> {
    let mut it = words.iter().copied();
    let mut next = |what: &str| it.next().ok_or((end_column, format!("expected {what}")));
    let (verb, col) = next("one of: mode, roi, trigger")?;
    let step = match verb {
        "mode" => {
            let (w, c) = next("a mode number or size WxH")?;
            let pick = if let Ok(i) = w.parse::<usize>() {
                ModePick::Index(i)
            } else {
                let r = Roi::parse(w).map_err(|_| {
                    (
                        c,
                        format!("`{w}`: expected a mode number or size WxH (640x480)"),
                    )
                })?;
                ModePick::Size(r.width, r.height)
            };
            let fps = match next("fps") {
                Ok(("fps", _)) => {
                    let (v, c) = next("a frame rate")?;
                    match v.parse::<f64>() {
                        Ok(f) if f.is_finite() && f > 0.0 => Some(f),
                        _ => return Err((c, format!("`{v}`: expected a frame rate (fps)"))),
                    }
                }
                Ok((other, c)) => return Err((c, format!("`{other}`: expected fps F"))),
                Err(_) => None,
            };
            ModeStep::Mode { pick, fps }
        }
        "roi" => {
            let (w, c) = next("a region WxH+X+Y or full")?;
            if w == "full" {
                ModeStep::Roi(None)
            } else {
                ModeStep::Roi(Some(Roi::parse(w).map_err(|e| (c, e))?))
            }
        }
        "trigger" => {
            let (w, c) = next("free-run, software, external or fire")?;
            if w == "fire" {
                let n = match next("a count") {
                    Ok((v, c)) => match v.parse::<u64>() {
                        Ok(n) if (1..=1_000_000).contains(&n) => n,
                        _ => return Err((c, format!("`{v}`: expected a count 1..=1000000"))),
                    },
                    Err(_) => 1,
                };
                ModeStep::Fire(n)
            } else {
                let mode = TriggerMode::parse(w).map_err(|e| (c, e))?;
                let source = match (mode, next("line N")) {
                    (TriggerMode::External, Ok(("line", _))) => {
                        let (v, c) = next("a line number")?;
                        let n = v
                            .parse::<u8>()
                            .map_err(|_| (c, format!("`{v}`: expected a line number 0..3")))?;
                        TriggerSource::Line(n)
                    }
                    (_, Ok((other, c))) => {
                        return Err((c, format!("unexpected `{other}` at the end of the step")))
                    }
                    (TriggerMode::Software, Err(_)) => TriggerSource::Software,
                    (_, Err(_)) => TriggerSource::Line(0),
                };
                ModeStep::Trigger(TriggerSetting { mode, source })
            }
        }
        other => {
            return Err((
                col,
                format!("`{other}`: expected one of: mode, roi, trigger"),
            ))
        }
    };
    if let Some((w, c)) = it.next() {
        return Err((c, format!("unexpected `{w}` at the end of the step")));
    }
    Ok(step)
}

/// Runs a step; the message says what the camera reads back, the flag that the frame size may
/// have changed (the caller rebuilds what depends on it).
pub fn run(cam: &mut CameraHandle, step: &ModeStep) -> Result<(String, bool), CameraError> {
    match step {
        ModeStep::Mode { pick, fps } => {
            let modes = cam.modes()?;
            let found = match pick {
                ModePick::Index(i) => modes.get(*i),
                ModePick::Size(w, h) => modes.iter().find(|m| m.width == *w && m.height == *h),
            };
            let Some(mode) = found.cloned() else {
                let list: Vec<String> = modes
                    .iter()
                    .enumerate()
                    .map(|(i, m)| format!("{i}: {m}"))
                    .collect();
                let wanted = match pick {
                    ModePick::Index(i) => format!("number {i}"),
                    ModePick::Size(w, h) => format!("{w}x{h}"),
                };
                return Err(CameraError::not_supported(
                    &cam.identity().id,
                    format!("video mode {wanted} (offered: {})", list.join("; ")),
                ));
            };
            cam.set_mode(mode, *fps)?;
            Ok((format!("mode {}", describe(&cam.current_mode()?)), true))
        }
        ModeStep::Roi(roi) => {
            let roi = match roi {
                Some(r) => *r,
                None => {
                    let l = cam.roi_limits()?.ok_or_else(|| {
                        CameraError::not_supported(&cam.identity().id, "region of interest")
                    })?;
                    Roi::full(l.max_width, l.max_height)
                }
            };
            cam.set_roi(roi)?;
            Ok((format!("roi {} read back", cam.roi()?), true))
        }
        ModeStep::Trigger(t) => {
            cam.set_trigger(*t)?;
            Ok((format!("trigger {} read back", cam.trigger()?), false))
        }
        ModeStep::Fire(n) => {
            for _ in 0..*n {
                cam.fire_trigger()?;
            }
            Ok((format!("{n} software trigger(s) fired"), false))
        }
    }
}

fn describe(m: &VideoMode) -> String {
    m.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<(&str, usize)> {
        s.split_whitespace().zip(1..).collect()
    }

    #[test]
    fn steps_parse_and_bad_words_are_named() {
        let p = |s: &str| parse(&words(s), 99);
        assert_eq!(
            p("mode 1 fps 15").unwrap(),
            ModeStep::Mode {
                pick: ModePick::Index(1),
                fps: Some(15.0)
            }
        );
        assert_eq!(
            p("mode 640x480").unwrap(),
            ModeStep::Mode {
                pick: ModePick::Size(640, 480),
                fps: None
            }
        );
        assert_eq!(p("roi full").unwrap(), ModeStep::Roi(None));
        assert_eq!(
            p("trigger external line 2").unwrap(),
            ModeStep::Trigger(TriggerSetting {
                mode: TriggerMode::External,
                source: TriggerSource::Line(2)
            })
        );
        assert_eq!(p("trigger fire 3").unwrap(), ModeStep::Fire(3));
        assert_eq!(p("trigger fire").unwrap(), ModeStep::Fire(1));
        assert!(p("roi 640x480+1").unwrap_err().1.contains("WxH+X+Y"));
        assert!(p("trigger sometimes").unwrap_err().1.contains("free-run"));
        assert!(p("trigger fire 0").unwrap_err().1.contains("1..=1000000"));
        assert!(p("mode 1 fps 15 extra")
            .unwrap_err()
            .1
            .contains("unexpected `extra`"));
        assert_eq!(p("focus").unwrap_err().0, 1);
        assert_eq!(p("").unwrap_err().0, 99);
    }
}
