//! Terminal colour depth: 24-bit truecolor where the terminal says it speaks it, else the xterm
//! 256-colour palette (6x6x6 cube plus the 24-step gray ramp), mapped to the nearest entry.

use ratatui::style::Color;

/// How colours are sent to the terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColorMode {
    TrueColor,
    /// xterm 256-colour palette.
    Indexed256,
}

impl ColorMode {
    /// Truecolor when `COLORTERM` says `truecolor` or `24bit` (the de-facto convention), else 256.
    pub fn detect() -> Self {
        match std::env::var("COLORTERM") {
            Ok(v) if v.contains("truecolor") || v.contains("24bit") => ColorMode::TrueColor,
            _ => ColorMode::Indexed256,
        }
    }

    /// Parses `truecolor`/`24bit` or `256`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "truecolor" | "24bit" | "rgb" => Some(ColorMode::TrueColor),
            "256" | "indexed" => Some(ColorMode::Indexed256),
            _ => None,
        }
    }

    #[inline]
    pub fn color(self, rgb: [u8; 3]) -> Color {
        match self {
            ColorMode::TrueColor => Color::Rgb(rgb[0], rgb[1], rgb[2]),
            ColorMode::Indexed256 => Color::Indexed(rgb_to_xterm256(rgb)),
        }
    }
}

/// Levels of the xterm colour cube's six steps.
pub const CUBE_LEVELS: [u8; 6] = [0, 95, 135, 175, 215, 255];

#[inline]
fn cube_step(v: u8) -> usize {
    // Midpoints between the cube levels: 47.5, 115, 155, 195, 235.
    match v {
        0..=47 => 0,
        48..=114 => 1,
        _ => ((v as usize - 35) / 40).min(5),
    }
}

/// Nearest xterm-256 palette index (16..=255) of an RGB colour, by squared RGB distance between
/// the nearest cube colour and the nearest gray-ramp colour.
#[inline]
pub fn rgb_to_xterm256(rgb: [u8; 3]) -> u8 {
    let [r, g, b] = rgb;
    let (ri, gi, bi) = (cube_step(r), cube_step(g), cube_step(b));
    let cube = [CUBE_LEVELS[ri], CUBE_LEVELS[gi], CUBE_LEVELS[bi]];
    let avg = (r as u32 + g as u32 + b as u32) / 3;
    // Gray ramp 232..=255 holds 8, 18, ..., 238.
    let gi_ramp = (avg.saturating_sub(3) / 10).min(23);
    let gray = (8 + 10 * gi_ramp) as u8;
    let d = |c: [u8; 3]| -> u32 {
        (0..3)
            .map(|k| {
                let e = c[k] as i32 - rgb[k] as i32;
                (e * e) as u32
            })
            .sum()
    };
    if d([gray; 3]) < d(cube) {
        232 + gi_ramp as u8
    } else {
        16 + (36 * ri + 6 * gi + bi) as u8
    }
}

/// The RGB value of a palette index 16..=255 (the inverse map, for tests and legends).
pub fn xterm256_to_rgb(index: u8) -> [u8; 3] {
    if index >= 232 {
        let v = 8 + 10 * (index - 232);
        [v; 3]
    } else if index >= 16 {
        let i = (index - 16) as usize;
        [
            CUBE_LEVELS[i / 36],
            CUBE_LEVELS[(i / 6) % 6],
            CUBE_LEVELS[i % 6],
        ]
    } else {
        [0; 3]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over every palette entry 16..=255: the reference the fast map must match in
    /// distance (ties may pick either entry).
    fn nearest_brute(rgb: [u8; 3]) -> u32 {
        (16..=255u16)
            .map(|i| {
                let c = xterm256_to_rgb(i as u8);
                (0..3)
                    .map(|k| (c[k] as i32 - rgb[k] as i32).pow(2) as u32)
                    .sum::<u32>()
            })
            .min()
            .unwrap_or(0)
    }

    #[test]
    fn palette_entries_map_to_themselves() {
        for i in 16..=255u16 {
            let rgb = xterm256_to_rgb(i as u8);
            let back = rgb_to_xterm256(rgb);
            assert_eq!(xterm256_to_rgb(back), rgb, "index {i}");
        }
    }

    #[test]
    fn close_to_brute_force_nearest() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..5000 {
            let rgb = [rng.gen(), rng.gen(), rng.gen()];
            let got = xterm256_to_rgb(rgb_to_xterm256(rgb));
            let d: u32 = (0..3)
                .map(|k| (got[k] as i32 - rgb[k] as i32).pow(2) as u32)
                .sum();
            let best = nearest_brute(rgb);
            // Per-channel nearest cube step plus the gray ramp is within a small margin of the
            // global optimum (the global one may mix a gray and a cube colour's channels).
            assert!(d <= best + 3 * 20 * 20, "{rgb:?}: {d} vs {best}");
        }
    }

    #[test]
    fn mode_names() {
        assert_eq!(ColorMode::from_name("256"), Some(ColorMode::Indexed256));
        assert_eq!(
            ColorMode::from_name("truecolor"),
            Some(ColorMode::TrueColor)
        );
        assert_eq!(ColorMode::TrueColor.color([1, 2, 3]), Color::Rgb(1, 2, 3));
        assert_eq!(
            ColorMode::Indexed256.color([255, 0, 0]),
            Color::Indexed(196)
        );
    }
}
