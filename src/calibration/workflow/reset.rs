//! Step 1, neutral camera: gamma 1.0, white balance, hue and saturation at mid-range, gain and
//! brightness at minimum, every feature manual, as far as the camera (after its quirk profile)
//! lets them be set; what could not be set is said, not hidden.

use crate::device::camera::{Feature, FeatureMode};

use crate::calibration::CalibrationError;

use super::Ctx;

/// Step 1: every feature to its neutral value where the camera lets it be set.
pub(super) fn reset_camera(ctx: &mut Ctx) -> Result<(), CalibrationError> {
    let id = ctx.cam.identity()?;
    ctx.data.identity = Some(id);
    ctx.data.camera_profile = ctx.cam.profile_name();
    ctx.data.mode = Some(ctx.cam.current_mode()?);
    let light_id = ctx.light.identify()?;
    ctx.data.light_steps = light_id.steps;
    let mut lines = Vec::new();
    for feature in [
        Feature::Shutter,
        Feature::Gamma,
        Feature::Gain,
        Feature::WhiteBalanceVR,
        Feature::WhiteBalanceUB,
        Feature::Hue,
        Feature::Saturation,
        Feature::Brightness,
    ] {
        let info = ctx.cam.feature_info(feature)?;
        if !info.present {
            lines.push(format!("{feature}: absent"));
            continue;
        }
        if !info.modes.manual {
            lines.push(format!(
                "{feature}: not settable (claimed or quirk profile), left as is"
            ));
            continue;
        }
        if ctx.cam.get_mode(feature).ok() != Some(FeatureMode::Manual) {
            if let Err(e) = ctx.cam.set_manual(feature) {
                lines.push(format!("{feature}: cannot switch to manual: {e}"));
            }
        }
        let mid = info.raw_min + (info.raw_max - info.raw_min).div_ceil(2);
        let result = match feature {
            // The shutter is step 5's business; it only has to be manual here.
            Feature::Shutter => {
                lines.push(format!("{feature}: manual"));
                continue;
            }
            Feature::Gamma => match info.absolute {
                Some(a) if (a.min..=a.max).contains(&1.0) => ctx
                    .cam
                    .set_absolute(feature, 1.0)
                    .map(|_| "1.0".to_string()),
                _ => {
                    lines.push(format!(
                        "{feature}: no absolute scale to find 1.0 on, left at raw {} (step 2 checks linearity)",
                        ctx.cam.get_raw(feature).map(|v| v.to_string()).unwrap_or("?".into())
                    ));
                    continue;
                }
            },
            Feature::Gain | Feature::Brightness => ctx
                .cam
                .set_raw(feature, info.raw_min)
                .map(|_| format!("minimum (raw {})", info.raw_min)),
            _ => ctx
                .cam
                .set_raw(feature, mid)
                .map(|_| format!("neutral (raw {mid}, mid-range)")),
        };
        match result {
            Ok(text) => lines.push(format!("{feature}: {text}")),
            Err(e) => lines.push(format!("{feature}: {e}")),
        }
    }
    ctx.data.reset = lines;
    ctx.data.wb_software = [1.0; 3];
    ctx.data.wb_camera = [
        ctx.cam.get_raw(Feature::WhiteBalanceVR).ok(),
        ctx.cam.get_raw(Feature::WhiteBalanceUB).ok(),
    ];
    Ok(())
}
