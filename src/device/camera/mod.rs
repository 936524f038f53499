//! Cameras: the IIDC feature model, the `Camera` trait, the simulated camera and real backends.
