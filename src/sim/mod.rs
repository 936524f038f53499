//! Scene simulator: renders camera frames of a planar surface at known rigid poses.
