//! The recorded-sequence folder format (`sequence.toml`, `frames/`, `white/`, `truth.csv`) and pose CSV files.
