//! `brushcam camera modes` and `brushcam camera set-mode`: the video modes (the one in use
//! marked), the region of interest with its bounds, the trigger; and setting them, checked by
//! one grabbed frame whose size is reported.

use std::time::Duration;

use anyhow::{bail, Context};

use brushcam::device::camera::{
    CameraHandle, ModeState, Roi, TriggerMode, TriggerSetting, TriggerSource,
};

/// What `set-mode` was asked for.
pub struct SetModeArgs<'a> {
    pub mode: Option<&'a str>,
    pub fps: Option<f64>,
    pub roi: Option<&'a str>,
    pub trigger: Option<&'a str>,
    pub trigger_source: Option<&'a str>,
}

pub fn print_modes(state: &ModeState) {
    for line in state.lines(None) {
        println!("{line}");
    }
}

pub fn modes(cam: &mut CameraHandle) -> anyhow::Result<()> {
    println!("camera  {}", cam.identity());
    print_modes(&cam.mode_state()?);
    Ok(())
}

pub fn set_mode(cam: &mut CameraHandle, args: &SetModeArgs) -> anyhow::Result<()> {
    if args.mode.is_none() && args.fps.is_some() {
        bail!("--fps picks a rate of a mode: give the mode too (its number or WxH)");
    }
    if args.mode.is_none() && args.roi.is_none() && args.trigger.is_none() {
        bail!("nothing to set: give a MODE, --roi WxH+X+Y or --trigger free-run|external|software");
    }
    if let Some(m) = args.mode {
        let modes = cam.modes()?;
        let mode = match m.parse::<usize>() {
            Ok(i) => modes.get(i).cloned().with_context(|| {
                format!(
                    "mode {i}: the camera offers modes 0..={} (see `camera modes`)",
                    modes.len().saturating_sub(1)
                )
            })?,
            Err(_) => {
                let r = Roi::parse(m).map_err(anyhow::Error::msg)?;
                modes
                    .iter()
                    .find(|v| v.width == r.width && v.height == r.height)
                    .cloned()
                    .with_context(|| {
                        let sizes: Vec<String> = modes
                            .iter()
                            .map(|v| format!("{}x{}", v.width, v.height))
                            .collect();
                        format!(
                            "mode {m}: no mode of that size (offered: {})",
                            sizes.join(", ")
                        )
                    })?
            }
        };
        if let Some(f) = args.fps {
            if !mode.frame_rates.is_empty()
                && !mode.frame_rates.iter().any(|r| (r - f).abs() < 1e-6)
            {
                let rates: Vec<String> = mode.frame_rates.iter().map(|r| r.to_string()).collect();
                bail!("--fps {f}: mode {mode} runs at {} fps", rates.join(", "));
            }
        }
        cam.set_mode(mode, args.fps)?;
    }
    if let Some(r) = args.roi {
        let roi = if r == "full" {
            let l = cam
                .roi_limits()?
                .context("--roi: this camera has no ROI/Format7 control")?;
            Roi::full(l.max_width, l.max_height)
        } else {
            Roi::parse(r).map_err(|e| anyhow::anyhow!("--roi {e}"))?
        };
        cam.set_roi(roi)?;
    }
    if args.trigger.is_none() && args.trigger_source.is_some() {
        bail!("--trigger-source goes with --trigger external");
    }
    if let Some(t) = args.trigger {
        let mode = TriggerMode::parse(t).map_err(|e| anyhow::anyhow!("--trigger: {e}"))?;
        let source = match (mode, args.trigger_source) {
            (_, Some(s)) => {
                TriggerSource::parse(s).map_err(|e| anyhow::anyhow!("--trigger-source: {e}"))?
            }
            (TriggerMode::Software, None) => TriggerSource::Software,
            (_, None) => TriggerSource::Line(0),
        };
        cam.set_trigger(TriggerSetting { mode, source })?;
    }
    let state = cam.mode_state()?;
    print_modes(&state);
    check_frame(cam, &state)
}

/// Grabs one frame in the new settings and reports its size (a software-triggered camera is
/// fired once; an externally triggered one would wait for its line, so none is grabbed).
fn check_frame(cam: &mut CameraHandle, state: &ModeState) -> anyhow::Result<()> {
    if state.trigger.mode == TriggerMode::External {
        println!(
            "no frame grabbed: the camera waits for a trigger on {}",
            state.trigger.source
        );
        return Ok(());
    }
    cam.start()?;
    if state.trigger.mode == TriggerMode::Software {
        cam.fire_trigger()?;
    }
    let frame = cam.next_frame(Duration::from_secs(5));
    cam.stop()?;
    let frame = frame.context("grabbing a frame in the new mode")?;
    println!(
        "grabbed frame {}: {}x{} {}",
        frame.sequence, frame.width, frame.height, frame.format
    );
    Ok(())
}
