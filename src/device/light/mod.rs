//! The LED light controller: the `LightController` trait, the serial driver and the simulated controller.
