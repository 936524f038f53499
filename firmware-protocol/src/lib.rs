//! Wire protocol of the brushcam LED power controller.
//!
//! `no_std` and allocation-free so that the same code runs in the controller firmware and in the host.
#![cfg_attr(not(feature = "std"), no_std)]
