//! The devices a script drives: the scanner layer's one rig ([`crate::scanner::rig`]), built in
//! lockstep (the simulated camera renders a frame only when the script grants one, so a run is
//! reproducible frame for frame; the simulated LED controller sits behind a pseudo-terminal, so
//! faults go through the real serial driver).

pub use crate::scanner::rig::{LightLink, LockstepOptions, Rig};
