//! Naming and opening cameras: `backend:id` strings (`mock`, `mock:webcam`, `v4l:/dev/video0`,
//! `aravis:127.0.0.1`, `iidc:0x00b09d0100a1b2c3`), listing what is attached, and the opener a
//! [`CameraHandle`] calls (again on every reopen).

use std::path::Path;
use std::sync::Arc;

use crate::sim::{LightLevels, SensorModel, Surface};

use super::error::CameraError;
use super::handle::{CameraHandle, HandleOptions, Opener, ProfileChoice};
use super::mock::{fixed_lights, LightSource, MockControl, MockSpec};
use super::profile::ProfileLibrary;
use super::traits::Camera;

/// Which camera to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSpec {
    /// The simulated camera; `model` is `fo323c` or `webcam`.
    Mock {
        model: String,
    },
    V4l {
        path: String,
    },
    /// A GenICam camera by IP address (never by discovery).
    Aravis {
        address: String,
    },
    /// An IIDC camera by GUID (hex), or the first one found when empty.
    Iidc {
        guid: String,
    },
}

impl CameraSpec {
    /// Parses `backend[:id]`.
    pub fn parse(s: &str) -> Result<Self, CameraError> {
        let (backend, id) = match s.split_once(':') {
            Some((b, i)) => (b, i),
            None => (s, ""),
        };
        let bad = |why: &str| CameraError::NotConnected {
            device: s.to_string(),
            reason: why.to_string(),
        };
        Ok(match backend {
            "mock" => CameraSpec::Mock {
                model: if id.is_empty() {
                    "fo323c".into()
                } else {
                    id.into()
                },
            },
            "v4l" if !id.is_empty() => CameraSpec::V4l { path: id.into() },
            "aravis" if !id.is_empty() => CameraSpec::Aravis { address: id.into() },
            "iidc" => CameraSpec::Iidc { guid: id.into() },
            "v4l" | "aravis" => return Err(bad("needs a device: v4l:/dev/videoN, aravis:ADDRESS")),
            _ => {
                return Err(bad(
                    "unknown backend (mock, v4l:/dev/videoN, aravis:ADDRESS, iidc[:GUID])",
                ))
            }
        })
    }

    pub fn mock_spec(model: &str) -> Result<MockSpec, CameraError> {
        match model {
            "fo323c" => Ok(MockSpec::fo323c()),
            "webcam" => Ok(MockSpec::webcam()),
            other => Err(CameraError::not_supported(
                "mock",
                format!("mock model `{other}` (fo323c, webcam)"),
            )),
        }
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraSpec::Mock { model } => write!(f, "mock:{model}"),
            CameraSpec::V4l { path } => write!(f, "v4l:{path}"),
            CameraSpec::Aravis { address } => write!(f, "aravis:{address}"),
            CameraSpec::Iidc { guid } => write!(f, "iidc:{guid}"),
        }
    }
}

/// A simulated camera over the built-in printed surface, paced at its frame rate, lit by
/// `lights` (the light controller's levels, or fixed ones).
pub fn simulated_mock(
    model: &str,
    seed: u64,
    lights: Option<LightSource>,
) -> Result<MockControl, CameraError> {
    let mut spec = CameraSpec::mock_spec(model)?;
    spec.paced = true;
    let lights = lights.unwrap_or_else(|| fixed_lights(LightLevels::default()));
    Ok(MockControl::simulated(
        spec,
        Arc::new(Surface::builtin(seed)),
        SensorModel::default(),
        seed,
        lights,
    ))
}

/// The opener for a spec; mock specs use `mock` (one shared simulated device).
pub fn opener(spec: &CameraSpec, mock: Option<MockControl>) -> Result<Opener, CameraError> {
    Ok(match spec {
        CameraSpec::Mock { model } => {
            let control = match mock {
                Some(c) => c,
                None => simulated_mock(model, 1, None)?,
            };
            Arc::new(move || Ok(Box::new(control.camera()) as Box<dyn Camera>))
        }
        #[cfg(feature = "v4l")]
        CameraSpec::V4l { path } => {
            let path = path.clone();
            Arc::new(move || {
                Ok(Box::new(super::backend::v4l::V4lCamera::open(&path)?) as Box<dyn Camera>)
            })
        }
        #[cfg(feature = "aravis")]
        CameraSpec::Aravis { address } => {
            let address = address.clone();
            Arc::new(move || {
                Ok(
                    Box::new(super::backend::aravis::AravisCamera::open_gige(&address)?)
                        as Box<dyn Camera>,
                )
            })
        }
        #[cfg(feature = "iidc")]
        CameraSpec::Iidc { guid } => {
            let guid = guid.clone();
            Arc::new(move || {
                Ok(Box::new(super::backend::iidc::IidcCamera::open(&guid)?) as Box<dyn Camera>)
            })
        }
        #[allow(unreachable_patterns)]
        other => {
            return Err(CameraError::not_supported(
                &other.to_string(),
                "this backend (rebuild with its cargo feature: v4l, aravis, iidc)",
            ))
        }
    })
}

/// Opens a camera with its quirk profile chosen from the profile search path
/// ([`ProfileLibrary::search`]), `profiles` first when given.
pub fn open(
    spec: &CameraSpec,
    mock: Option<MockControl>,
    profiles: Option<&Path>,
) -> Result<CameraHandle, CameraError> {
    let profile = ProfileChoice::Library(ProfileLibrary::search(profiles)?);
    CameraHandle::open(
        opener(spec, mock)?,
        HandleOptions {
            label: spec.to_string(),
            profile,
            ..HandleOptions::default()
        },
    )
}

/// Cameras attached to this machine, by spec, without network discovery: the simulated models,
/// `/dev/video*` (with `v4l`) and the IIDC bus (with `iidc`). GenICam cameras are opened by
/// address and are not listed.
pub fn list() -> Vec<(CameraSpec, String)> {
    #[cfg_attr(not(any(feature = "v4l", feature = "iidc")), allow(unused_mut))]
    let mut out = vec![
        (
            CameraSpec::Mock {
                model: "fo323c".into(),
            },
            "simulated FO323C, 1024x768 Bayer RGGB".to_string(),
        ),
        (
            CameraSpec::Mock {
                model: "webcam".into(),
            },
            "simulated webcam, 320x240 YUV420P".to_string(),
        ),
    ];
    #[cfg(feature = "v4l")]
    out.extend(super::backend::v4l::enumerate());
    #[cfg(feature = "iidc")]
    match super::backend::iidc::enumerate() {
        Ok(list) => out.extend(list),
        Err(e) => tracing::warn!("IIDC enumeration: {e}"),
    }
    out
}
