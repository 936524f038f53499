//! Step 9, save: the calibration profile written ([`crate::calibration::profile`]), to the
//! run's output or a new folder in the user's profile directory.

use crate::calibration::profile::{default_dir, CalibrationProfile};
use crate::calibration::CalibrationError;

use super::{Ctx, Next};

/// Step 9.
pub(super) fn save(ctx: &mut Ctx) -> Result<Next, CalibrationError> {
    let profile = CalibrationProfile::from_calibration(ctx.data, ctx.cam, ctx.light)?;
    let path = match &ctx.options.output {
        Some(p) => profile.save(p)?,
        None => profile.save_new(&default_dir()?)?,
    };
    ctx.data.saved = Some(path.clone());
    Ok(Next::Done(vec![
        format!("profile written to {}", path.display()),
        format!(
            "gain map {}x{}, software white balance R {:.4} B {:.4}",
            profile.flat.flat_field.width(),
            profile.flat.flat_field.height(),
            ctx.data.wb_software[0],
            ctx.data.wb_software[2]
        ),
    ]))
}
