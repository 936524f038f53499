//! The simulated sensor and light: camera settings, LED levels, the illumination field of the
//! four-segment square light and the ring light, vignetting, and the sensor's response and noise.
//!
//! Signal chain of one pixel of channel `c` (R, G or B) at sensor position `(x, y)`:
//! 1. Collected electrons `e = rho * L_c(x, y) * S_c * Q * t`: surface reflectance `rho`, the
//!    illumination field `L_c` (light pattern x vignetting x the "brighter is redder" tint, see
//!    [`SensorModel::illumination_field`]), channel sensitivity `S_c`, the photo-electron rate `Q`
//!    and the exposure time `t`.
//! 2. Shot and read noise: `e + N(0, sqrt(e + read^2))` (Gaussian approximation of Poisson).
//! 3. The soft well response [`SensorModel::well_response`]: linear up to the knee at
//!    `knee_fraction * full_well_e` (the true linear limit), then an exponential approach to the full
//!    well with matching slope, so the response bends smoothly instead of clipping (thesis Fig. 16).
//!    It acts before the analogue gain, which is why raising the light at minimum gain shows the bend
//!    while pixel values are still far below 255 (sec. 5.6).
//! 4. Digital number `d = response * dn_per_e * 10^(gain_db/20) * wb_c + brightness`, with `wb_c`
//!    the white-balance factor on R and B (1 on G); noise in DN therefore rises with gain.
//! 5. Gamma `255 (d/255)^(1/gamma)`, rounding and 8-bit clipping.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Camera settings the simulated sensor responds to. Neutral values by default.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorSettings {
    /// Shutter time in seconds.
    pub exposure_s: f64,
    /// Analogue gain in dB (0 = the minimum).
    pub gain_db: f64,
    /// White-balance multiplier of the red channel (1 = neutral).
    pub wb_red: f64,
    /// White-balance multiplier of the blue channel (1 = neutral).
    pub wb_blue: f64,
    /// Gamma: output `255 (d/255)^(1/gamma)`; 1 is linear.
    pub gamma: f64,
    /// Black-level offset in digital numbers (0 = neutral).
    pub brightness: f64,
}

impl Default for SensorSettings {
    fn default() -> Self {
        SensorSettings {
            exposure_s: 0.001,
            gain_db: 0.0,
            wb_red: 1.0,
            wb_blue: 1.0,
            gamma: 1.0,
            brightness: 0.0,
        }
    }
}

/// Levels of the LED controller's channels, each `0.0..=1.0` (level / maximum).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LightLevels {
    pub north: f64,
    pub east: f64,
    pub south: f64,
    pub west: f64,
    pub ring: f64,
}

impl LightLevels {
    pub const OFF: LightLevels = LightLevels {
        north: 0.0,
        east: 0.0,
        south: 0.0,
        west: 0.0,
        ring: 0.0,
    };

    /// The four square-light segments at `level`, ring off.
    pub fn square(level: f64) -> Self {
        LightLevels {
            north: level,
            east: level,
            south: level,
            west: level,
            ring: 0.0,
        }
    }

    /// Every channel at `level`.
    pub fn all(level: f64) -> Self {
        LightLevels {
            ring: level,
            ..Self::square(level)
        }
    }

    fn as_array(&self) -> [f64; 5] {
        [self.north, self.east, self.south, self.west, self.ring].map(|v| v.clamp(0.0, 1.0))
    }
}

impl Default for LightLevels {
    /// The square light at half power: well exposed, linear, at the default settings.
    fn default() -> Self {
        Self::square(0.5)
    }
}

/// Per-pixel, per-channel multiplicative illumination truth (light pattern x vignetting x tint),
/// in sensor pixel coordinates of the distorted output image.
#[derive(Debug, Clone, PartialEq)]
pub struct IlluminationField {
    pub width: u32,
    pub height: u32,
    /// R, G, B planes, row-major.
    pub planes: [Vec<f32>; 3],
}

impl IlluminationField {
    /// Value of channel `c` (0 R, 1 G, 2 B) at pixel `(x, y)`.
    pub fn at(&self, c: usize, x: u32, y: u32) -> f32 {
        self.planes[c][(y * self.width + x) as usize]
    }

    /// The field a Bayer sensor samples: each pixel's own channel.
    pub fn bayer_plane(&self, pattern: crate::imaging::BayerPattern) -> Vec<f32> {
        let mut out = vec![0.0; (self.width * self.height) as usize];
        for y in 0..self.height {
            for x in 0..self.width {
                let c = channel_index(pattern.channel_at(x, y));
                let i = (y * self.width + x) as usize;
                out[i] = self.planes[c][i];
            }
        }
        out
    }
}

pub(crate) use crate::imaging::channel_index;

/// Parameters of the simulated sensor and light head. `Default` is a plausible VGA-class CCD behind
/// the thesis' light: red sensitivity about half of green (the thesis needed a software red gain of
/// 550/256), the knee at 85 % of a 4000-electron well, full well at about 160 DN at minimum gain.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// Well capacity in electrons (the asymptote of the soft response).
    pub full_well_e: f64,
    /// Fraction of the full well where the response stops being linear.
    pub knee_fraction: f64,
    /// Digital numbers per electron at 0 dB gain.
    pub dn_per_e: f64,
    /// Read noise in electrons (RMS).
    pub read_noise_e: f64,
    /// Electrons per second for reflectance 1 under illumination 1 and sensitivity 1.
    pub electrons_per_s: f64,
    /// Relative R, G, B sensitivity under the white LEDs.
    pub channel_sensitivity: [f64; 3],
    /// Exponents of the "brighter areas are redder" tint (thesis Fig. 15): channel `c` gets
    /// `L^(1 + tint[c])`, so where the light is above 1 red grows faster than green.
    pub tint: [f64; 3],
    /// Focal length of the cos^4 vignetting, in half-diagonals of the frame.
    pub vignetting_focal: f64,
    /// Seed of the LEDs' individual intensity spread (fixed: it is a property of the light head).
    pub led_seed: u64,
    /// Relative intensity spread between LEDs of a segment (standard deviation).
    pub led_spread: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            full_well_e: 4000.0,
            knee_fraction: 0.85,
            dn_per_e: 0.04,
            read_noise_e: 8.0,
            electrons_per_s: 3.8e6,
            channel_sensitivity: [0.47, 1.0, 0.78],
            tint: [0.15, 0.0, -0.05],
            vignetting_focal: 2.5,
            led_seed: 0x11_6475,
            led_spread: 0.15,
        }
    }
}

/// Number of LEDs along one segment of the square light, and on the ring.
const LEDS_PER_SEGMENT: usize = 6;
const RING_LEDS: usize = 12;

impl SensorModel {
    /// The true linear limit in electrons: the response is exactly linear up to here.
    pub fn linear_limit_e(&self) -> f64 {
        self.knee_fraction * self.full_well_e
    }

    /// The linear limit in digital numbers at the given settings for channel `c` (before gamma).
    pub fn linear_limit_dn(&self, c: usize, settings: &SensorSettings) -> f64 {
        self.linear_limit_e() * self.dn_per_e * gain_linear(settings.gain_db) * wb(c, settings)
            + settings.brightness
    }

    /// The soft well response in electrons: identity below the knee, then
    /// `knee + (fw - knee) (1 - exp(-(e - knee) / (fw - knee)))`, continuous in value and slope.
    #[inline]
    pub fn well_response(&self, e: f64) -> f64 {
        let knee = self.linear_limit_e();
        if e <= knee {
            e
        } else {
            let room = self.full_well_e - knee;
            knee + room * (1.0 - (-(e - knee) / room).exp())
        }
    }

    /// Noise-free expected output (before rounding, after gamma and clipping to 0..=255) of channel
    /// `c` for reflectance `rho` under illumination field value `field`.
    pub fn expected_dn(&self, c: usize, rho: f64, field: f64, settings: &SensorSettings) -> f64 {
        let e =
            rho * field * self.channel_sensitivity[c] * self.electrons_per_s * settings.exposure_s;
        let d =
            self.well_response(e) * self.dn_per_e * gain_linear(settings.gain_db) * wb(c, settings)
                + settings.brightness;
        apply_gamma(d.clamp(0.0, 255.0), settings.gamma)
    }

    /// The true illumination field of a `width` x `height` sensor at the given light levels: the sum
    /// of each segment's pattern (the N, E, S and W segments each strongest near their own edge and
    /// uneven along it, the ring nearly flat) times cos^4 vignetting, per channel with the tint. At
    /// level 1 each square segment averages 0.25 over the frame and the ring 0.2.
    pub fn illumination_field(
        &self,
        width: u32,
        height: u32,
        lights: &LightLevels,
    ) -> IlluminationField {
        let patterns = self.segment_patterns(width, height);
        self.combine(width, height, &patterns, lights)
    }

    /// The five unit patterns (N, E, S, W, ring) with vignetting folded in, one plane each.
    pub(crate) fn segment_patterns(&self, width: u32, height: u32) -> [Vec<f32>; 5] {
        let (w, h) = (width as usize, height as usize);
        let (hw, hh) = (width as f64 / 2.0, height as f64 / 2.0);
        let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        let mut rng = ChaCha8Rng::seed_from_u64(self.led_seed);
        // LED positions relative to the frame centre, in pixels, and their heights above the surface.
        let mut segments: Vec<Vec<(f64, f64, f64, f64)>> = Vec::new();
        let z_square = 1.5 * hh;
        let spread =
            |rng: &mut ChaCha8Rng| (1.0 + self.led_spread * rng.gen_range(-1.7..1.7)).max(0.2);
        for side in 0..4 {
            let mut leds = Vec::new();
            for k in 0..LEDS_PER_SEGMENT {
                let f = (k as f64 + 0.5) / LEDS_PER_SEGMENT as f64 * 2.0 - 1.0;
                let (x, y) = match side {
                    0 => (f * 0.85 * hw, -1.25 * hh),
                    1 => (hw + 0.25 * hh, f * 0.85 * hh),
                    2 => (f * 0.85 * hw, 1.25 * hh),
                    _ => (-hw - 0.25 * hh, f * 0.85 * hh),
                };
                leds.push((x, y, z_square, spread(&mut rng)));
            }
            segments.push(leds);
        }
        let ring_r = 0.6 * hh;
        let ring: Vec<(f64, f64, f64, f64)> = (0..RING_LEDS)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / RING_LEDS as f64;
                (
                    ring_r * a.cos(),
                    ring_r * a.sin(),
                    3.0 * hh,
                    spread(&mut rng),
                )
            })
            .collect();
        segments.push(ring);
        let f_vig = self.vignetting_focal * (hw * hw + hh * hh).sqrt();
        let targets = [0.25f64, 0.25, 0.25, 0.25, 0.2];
        let mut out: [Vec<f32>; 5] = Default::default();
        for (s, leds) in segments.iter().enumerate() {
            let mut plane = vec![0.0f64; w * h];
            for y in 0..h {
                let dy0 = y as f64 - cy;
                for x in 0..w {
                    let dx0 = x as f64 - cx;
                    // Irradiance of a point source on the plane: I cos(incidence) / d^2 = I z / d^3.
                    let mut e = 0.0;
                    for &(lx, ly, lz, li) in leds {
                        let (dx, dy) = (dx0 - lx, dy0 - ly);
                        let d2 = dx * dx + dy * dy + lz * lz;
                        e += li * lz / (d2 * d2.sqrt());
                    }
                    let r2 = (dx0 * dx0 + dy0 * dy0) / (f_vig * f_vig);
                    let cos4 = 1.0 / ((1.0 + r2) * (1.0 + r2));
                    plane[y * w + x] = e * cos4;
                }
            }
            let mean = plane.iter().sum::<f64>() / plane.len() as f64;
            let k = if mean > 0.0 { targets[s] / mean } else { 0.0 };
            out[s] = plane.iter().map(|v| (v * k) as f32).collect();
        }
        out
    }

    pub(crate) fn combine(
        &self,
        width: u32,
        height: u32,
        patterns: &[Vec<f32>; 5],
        lights: &LightLevels,
    ) -> IlluminationField {
        let n = width as usize * height as usize;
        let levels = lights.as_array();
        let mut planes = [vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]];
        for i in 0..n {
            let mut l = 0.0f64;
            for (p, lv) in patterns.iter().zip(levels) {
                l += p[i] as f64 * lv;
            }
            for (c, plane) in planes.iter_mut().enumerate() {
                plane[i] = if l > 0.0 {
                    (l * l.powf(self.tint[c])) as f32
                } else {
                    0.0
                };
            }
        }
        IlluminationField {
            width,
            height,
            planes,
        }
    }
}

#[inline]
pub(crate) fn gain_linear(gain_db: f64) -> f64 {
    10f64.powf(gain_db / 20.0)
}

#[inline]
pub(crate) fn wb(c: usize, s: &SensorSettings) -> f64 {
    match c {
        0 => s.wb_red,
        2 => s.wb_blue,
        _ => 1.0,
    }
}

#[inline]
pub(crate) fn apply_gamma(d: f64, gamma: f64) -> f64 {
    if gamma == 1.0 || d <= 0.0 {
        d
    } else {
        255.0 * (d / 255.0).powf(1.0 / gamma)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn well_response_is_linear_then_bends_smoothly() {
        let s = SensorModel::default();
        let knee = s.linear_limit_e();
        assert_eq!(knee, 3400.0);
        assert_eq!(s.well_response(1000.0), 1000.0);
        assert_eq!(s.well_response(knee), knee);
        // Slope continuity at the knee.
        let h = 1e-3;
        let slope = (s.well_response(knee + h) - knee) / h;
        assert!((slope - 1.0).abs() < 1e-3, "{slope}");
        // Strictly below the line and the full well above the knee, approaching the well.
        for e in [3600.0, 4000.0, 6000.0, 20000.0] {
            let r = s.well_response(e);
            assert!(r < e && r < s.full_well_e && r > knee, "{e} -> {r}");
        }
        assert!(s.full_well_e - s.well_response(1e6) < 1e-6);
    }

    #[test]
    fn each_segment_is_strongest_near_its_edge_and_ring_is_flat() {
        let s = SensorModel::default();
        let (w, h) = (128u32, 96u32);
        let p = s.segment_patterns(w, h);
        let at = |plane: &Vec<f32>, x: u32, y: u32| plane[(y * w + x) as usize];
        // North: top edge brighter than bottom edge at the middle column.
        assert!(at(&p[0], 64, 2) > 2.0 * at(&p[0], 64, 93));
        assert!(at(&p[1], 125, 48) > 2.0 * at(&p[1], 2, 48));
        assert!(at(&p[2], 64, 93) > 2.0 * at(&p[2], 64, 2));
        assert!(at(&p[3], 2, 48) > 2.0 * at(&p[3], 125, 48));
        // Ring: roughly flat (vignetting and a gentle falloff) across the middle half.
        let ring_c = at(&p[4], 64, 48);
        let ring_e = at(&p[4], 32, 48);
        assert!((ring_c - ring_e).abs() / ring_c < 0.1, "{ring_c} {ring_e}");
        let north_c = at(&p[0], 64, 48);
        assert!((at(&p[0], 32, 2) - at(&p[0], 64, 2)).abs() / north_c > 0.0);
        for (k, plane) in p.iter().enumerate() {
            let mean = plane.iter().sum::<f32>() / plane.len() as f32;
            let target = if k == 4 { 0.2 } else { 0.25 };
            assert!((mean - target).abs() < 1e-4, "segment {k} mean {mean}");
        }
    }

    #[test]
    fn field_scales_with_levels_and_brighter_is_redder() {
        let s = SensorModel::default();
        let half = s.illumination_field(64, 48, &LightLevels::square(0.5));
        let full = s.illumination_field(64, 48, &LightLevels::square(1.0));
        let off = s.illumination_field(64, 48, &LightLevels::OFF);
        assert!(off.planes[1].iter().all(|&v| v == 0.0));
        // Green has no tint: the field is linear in the levels.
        for i in [0usize, 100, 1500] {
            assert!((full.planes[1][i] - 2.0 * half.planes[1][i]).abs() < 1e-5);
        }
        // Red/green ratio grows with brightness, within one field.
        let ratio = |f: &IlluminationField, i: usize| f.planes[0][i] / f.planes[1][i];
        let (mut lo, mut hi) = (0usize, 0usize);
        for i in 0..full.planes[1].len() {
            if full.planes[1][i] < full.planes[1][lo] {
                lo = i;
            }
            if full.planes[1][i] > full.planes[1][hi] {
                hi = i;
            }
        }
        assert!(ratio(&full, hi) > ratio(&full, lo) * 1.02);
    }

    #[test]
    fn expected_dn_follows_the_documented_chain() {
        let s = SensorModel::default();
        let set = SensorSettings {
            gain_db: 6.0,
            wb_red: 2.0,
            ..SensorSettings::default()
        };
        // Below the knee: e = 0.5 * 1 * 0.47 * 3.8e6 * 0.001 = 893 e-, times 0.04 * 10^(6/20) * 2.
        let d = s.expected_dn(0, 0.5, 1.0, &set);
        let want = 893.0 * 0.04 * 10f64.powf(0.3) * 2.0;
        assert!((d - want).abs() < 1e-6, "{d} vs {want}");
        // Doubling exposure doubles the signal below the knee, and less than doubles above it.
        let e1 = SensorSettings::default();
        let e2 = SensorSettings {
            exposure_s: 0.002,
            ..e1
        };
        assert!(
            (s.expected_dn(1, 0.3, 1.0, &e2) - 2.0 * s.expected_dn(1, 0.3, 1.0, &e1)).abs() < 1e-9
        );
        assert!(s.expected_dn(1, 0.9, 1.0, &e2) < 1.98 * s.expected_dn(1, 0.9, 1.0, &e1));
        assert!((s.linear_limit_dn(1, &e1) - 136.0).abs() < 1e-9);
    }
}
