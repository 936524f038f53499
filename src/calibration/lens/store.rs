//! A lens calibration as profile tables: the `[lens]` table every reader of a profile already
//! understands ([`LensModel::from_profile_tables`]: `brushcam mosaic --flat-field`, the console),
//! a top-level `px_per_mm`, and a `[lens_calibration]` table of how it was measured. Text in,
//! text out: the caller reads and writes the file (through `crate::fsio`), so other tables, and
//! the gain images beside the profile, are left as they were.

use super::LensCalibration;
use crate::imaging::LensModel;

/// Name of the table of the calibration's figures.
pub const FIGURES_TABLE: &str = "lens_calibration";
/// Key of the surface scale at the profile's top level.
pub const SCALE_KEY: &str = "px_per_mm";

/// Why a profile's text could not take the calibration.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    #[error("{origin}: not a TOML profile: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}: {message}")]
    Encode { origin: String, message: String },
    #[error("{origin}: {key} = {value} is not a usable scale (a positive number)")]
    BadScale {
        origin: String,
        key: String,
        value: String,
    },
}

/// The calibration's figures, for `[lens_calibration]`.
fn figures(cal: &LensCalibration, created: &str) -> toml::Table {
    let mut t = toml::Table::new();
    let f = |v: f64| toml::Value::Float(v);
    t.insert("created".into(), toml::Value::String(created.to_string()));
    t.insert(
        "target".into(),
        toml::Value::String(format!("checkerboard {}", cal.board)),
    );
    t.insert(
        "squares_x".into(),
        toml::Value::Integer(cal.board.squares_x.into()),
    );
    t.insert(
        "squares_y".into(),
        toml::Value::Integer(cal.board.squares_y.into()),
    );
    t.insert("square_mm".into(), f(cal.board.square_mm));
    t.insert("width".into(), toml::Value::Integer(cal.width.into()));
    t.insert("height".into(), toml::Value::Integer(cal.height.into()));
    t.insert("views".into(), toml::Value::Integer(cal.views.len() as i64));
    t.insert(
        "views_rejected".into(),
        toml::Value::Integer(cal.rejected.len() as i64),
    );
    t.insert("rms_px".into(), f(cal.rms_px));
    t.insert("max_px".into(), f(cal.max_px));
    t.insert("rms_uncorrected_px".into(), f(cal.rms_uncorrected_px));
    t.insert(
        "held".into(),
        toml::Value::String("fx fy cx cy (fronto-parallel views: see calibration::lens)".into()),
    );
    t
}

/// `text` (a profile's TOML, or empty for a lens-only file) with `[lens]`, `px_per_mm` and
/// `[lens_calibration]` set to `cal`'s; every other table and key kept. `origin` names the
/// file in errors.
pub fn apply_to_profile_text(
    text: &str,
    cal: &LensCalibration,
    created: &str,
    origin: &str,
) -> Result<String, StoreError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| StoreError::Parse {
            origin: origin.to_string(),
            message: e.message().to_string(),
        })?;
    table.insert(SCALE_KEY.into(), toml::Value::Float(cal.px_per_mm));
    table.insert("lens".into(), toml::Value::Table(cal.lens.to_toml_table()));
    table.insert(
        FIGURES_TABLE.into(),
        toml::Value::Table(figures(cal, created)),
    );
    toml::to_string(&table).map_err(|e| StoreError::Encode {
        origin: origin.to_string(),
        message: e.to_string(),
    })
}

/// The `px_per_mm` of a profile's tables, if it has one.
pub fn scale_from_tables(tables: &toml::Table, origin: &str) -> Result<Option<f64>, StoreError> {
    match tables.get(SCALE_KEY) {
        None => Ok(None),
        Some(v) => {
            let value = match v {
                toml::Value::Float(f) => Some(*f),
                toml::Value::Integer(i) => Some(*i as f64),
                _ => None,
            };
            match value {
                Some(s) if s.is_finite() && s > 0.0 => Ok(Some(s)),
                _ => Err(StoreError::BadScale {
                    origin: origin.to_string(),
                    key: SCALE_KEY.into(),
                    value: v.to_string(),
                }),
            }
        }
    }
}

/// The lens and scale a profile's tables hold (`None` where absent; a `model = "none"` lens is
/// `None` too).
pub fn from_tables(
    tables: &toml::Table,
    origin: &str,
) -> Result<(Option<LensModel>, Option<f64>), String> {
    let lens = LensModel::from_profile_tables(tables, origin)
        .map_err(|e| e.to_string())?
        .flatten();
    let scale = scale_from_tables(tables, origin).map_err(|e| e.to_string())?;
    Ok((lens, scale))
}

/// The remap table of a profile's `[lens]` for `width` x `height` frames (`None` without a lens
/// or with `model = "none"`): built once when a profile is applied, so the live frame path only
/// looks pixels up.
pub fn undistort_map_for(
    tables: &toml::Table,
    width: u32,
    height: u32,
    origin: &str,
) -> Result<Option<crate::imaging::UndistortMap>, String> {
    let (lens, _) = from_tables(tables, origin)?;
    lens.map(|l| crate::imaging::UndistortMap::new(&l, width, height))
        .transpose()
        .map_err(|e| format!("{origin}: {e}"))
}
