//! The terminal instrument console: app state, panels and the half-block mosaic preview.
