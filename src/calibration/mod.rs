//! Guided white-target calibration (thesis section 5.6) and calibration profiles.
