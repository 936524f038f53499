//! Per-light flat fields: the white target read under one light, which each frame taken under
//! that light is divided by, so that the light's uneven irradiance (its LEDs, their spread, the
//! vignetting) leaves only the shading photometric stereo needs (see [`super::photometric`]).

use super::{check_plane, ReliefError};

/// The white target under one light, averaged over frames, in the frames' own units.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatField {
    pub width: usize,
    pub height: usize,
    pub white: Vec<f32>,
}

impl FlatField {
    /// The mean of `frames` (each `width` x `height`).
    pub fn from_frames(
        frames: &[&[f32]],
        width: usize,
        height: usize,
    ) -> Result<FlatField, ReliefError> {
        if frames.is_empty() {
            return Err(ReliefError::Empty);
        }
        let mut white = vec![0.0f32; width * height];
        for f in frames {
            check_plane("white frame", f.len(), width, height)?;
            for (w, &v) in white.iter_mut().zip(f.iter()) {
                *w += v;
            }
        }
        let k = frames.len() as f32;
        for w in &mut white {
            *w /= k;
        }
        Ok(FlatField {
            width,
            height,
            white,
        })
    }

    /// `image / white` in place; a pixel where the white reads under `min_white` (no light
    /// reaches it) becomes 0.
    pub fn apply(&self, image: &mut [f32], min_white: f32) -> Result<(), ReliefError> {
        check_plane("flat-fielded image", image.len(), self.width, self.height)?;
        for (v, &w) in image.iter_mut().zip(&self.white) {
            *v = if w > min_white { *v / w } else { 0.0 };
        }
        Ok(())
    }
}

/// A light of the head as drawn: its LEDs' centroid `(x, y, z)` (frame pixels, the sheet at
/// z = 0) and half the line they lie on, `(dx, dy)`; the ring has no line (its LEDs sit on a
/// circle around the lens, which a point at its centre approximates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawnLight {
    pub centre: [f64; 3],
    pub half_line: [f64; 2],
    /// LEDs along the line.
    pub leds: usize,
}

/// The square light and the ring of the brushcam head for a `width` x `height` frame, in frame
/// pixels: each side's six LEDs on a line of 0.85 of the frame's half-side, 1.25 half-heights
/// out from the centre (north, south) or a quarter half-height beyond the frame's edge (east,
/// west), 1.5 half-heights above the sheet; the ring 3 half-heights up. N, E, S, W, ring.
pub fn drawn_lights(width: u32, height: u32) -> [DrawnLight; 5] {
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let (hw, hh) = (width as f64 / 2.0, height as f64 / 2.0);
    let z = 1.5 * hh;
    let line = |centre: [f64; 3], half_line: [f64; 2]| DrawnLight {
        centre,
        half_line,
        leds: 6,
    };
    [
        line([cx, cy - 1.25 * hh, z], [0.85 * hw, 0.0]),
        line([cx + hw + 0.25 * hh, cy, z], [0.0, 0.85 * hh]),
        line([cx, cy + 1.25 * hh, z], [0.85 * hw, 0.0]),
        line([cx - hw - 0.25 * hh, cy, z], [0.0, 0.85 * hh]),
        DrawnLight {
            centre: [cx, cy, 3.0 * hh],
            half_line: [0.0, 0.0],
            leds: 1,
        },
    ]
}

/// The point source `(x, y, z)` (pixels, the sheet at z = 0) that best explains a light's flat
/// field up to a common factor: the irradiance of a point source on the sheet is `I z / d^3`, and
/// what is common to every light (the lens' vignetting) is divided out by `common`, the mean
/// flat field of all the lights (pass `None` to fit the raw field).
///
/// A coarse-to-fine search over the source position: the model is smooth and has one minimum in
/// the region a light head can be (beyond the frame's edges, up to a frame's height above), and
/// a search needs no derivatives. Fitted on a grid of about 48 x 36 samples.
pub fn fit_point_source(
    white: &[f32],
    common: Option<&[f32]>,
    width: usize,
    height: usize,
    start: [f64; 3],
) -> Result<[f64; 3], ReliefError> {
    let point = DrawnLight {
        centre: start,
        half_line: [0.0, 0.0],
        leds: 1,
    };
    fit_line_source(white, common, width, height, &point)
}

/// As [`fit_point_source`] for a light whose LEDs lie on a line (its length and direction as
/// drawn, `light.half_line`, `light.leds` of them evenly spread): the centroid `(x, y, z)` that
/// best explains the flat field, searched from `light.centre`. A point model fitted to a line of
/// LEDs is pulled towards the frame (the line's ends light the frame's corners more steeply
/// than one point at its centre would), which the line model does not suffer.
pub fn fit_line_source(
    white: &[f32],
    common: Option<&[f32]>,
    width: usize,
    height: usize,
    light: &DrawnLight,
) -> Result<[f64; 3], ReliefError> {
    check_plane("white frame", white.len(), width, height)?;
    if let Some(c) = common {
        check_plane("common flat field", c.len(), width, height)?;
    }
    let step = (width / 48).max(1);
    let mut samples = Vec::new();
    for y in (step / 2..height).step_by(step) {
        for x in (step / 2..width).step_by(step) {
            let i = y * width + x;
            let c = common.map_or(1.0, |c| c[i] as f64);
            if c > 1e-6 && white[i] > 0.0 {
                samples.push((x as f64, y as f64, (white[i] as f64 / c).ln()));
            }
        }
    }
    if samples.len() < 4 {
        return Err(ReliefError::Empty);
    }
    let k = light.leds.max(1);
    // LED offsets from the centroid along the line, evenly spread over (-1, 1) of its half.
    let offsets: Vec<(f64, f64)> = (0..k)
        .map(|j| {
            let f = if k == 1 {
                0.0
            } else {
                (j as f64 + 0.5) / k as f64 * 2.0 - 1.0
            };
            (f * light.half_line[0], f * light.half_line[1])
        })
        .collect();
    // Log model: ln E = ln I + ln(sum z / d^3); ln I is the mean residual (solved in closed form).
    // The search stays where a light head can be: within 4 frame sizes of the frame's centre
    // and above the sheet. A field that no position explains (the same under every light)
    // would otherwise walk the source off towards infinity.
    let reach = 4.0 * width.max(height) as f64;
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let cost = |s: [f64; 3]| -> f64 {
        if s[2] <= 1.0 || s[2] > reach || (s[0] - cx).abs() > reach || (s[1] - cy).abs() > reach {
            return f64::INFINITY;
        }
        let pred: Vec<f64> = samples
            .iter()
            .map(|&(x, y, _)| {
                let e: f64 = offsets
                    .iter()
                    .map(|&(ox, oy)| {
                        let d2 = (s[0] + ox - x).powi(2) + (s[1] + oy - y).powi(2) + s[2] * s[2];
                        s[2] / (d2 * d2.sqrt())
                    })
                    .sum();
                e.ln()
            })
            .collect();
        let off = samples.iter().zip(&pred).map(|(a, p)| a.2 - p).sum::<f64>() / pred.len() as f64;
        samples
            .iter()
            .zip(&pred)
            .map(|(a, p)| (a.2 - p - off).powi(2))
            .sum()
    };
    let mut best = light.centre;
    let mut best_cost = cost(best);
    let mut radius = 0.5 * (width.max(height) as f64);
    while radius > 0.05 {
        let mut improved = false;
        for d in [
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ] {
            let c = [
                best[0] + d[0] * radius,
                best[1] + d[1] * radius,
                best[2] + d[2] * radius,
            ];
            let v = cost(c);
            if v < best_cost {
                best = c;
                best_cost = v;
                improved = true;
            }
        }
        if !improved {
            radius *= 0.5;
        }
    }
    Ok(best)
}

/// The lights' positions from their flat fields (`whites[i]` lit by `drawn[i]` alone): each
/// fitted with [`fit_line_source`] after dividing by `common`, the mean of the fields of the
/// lights flagged in `in_common` (the square's four: what they share is the lens' vignetting),
/// each field scaled to a mean of 1 first so that no light outweighs the others.
pub fn fit_light_sources(
    whites: &[&[f32]],
    drawn: &[DrawnLight],
    in_common: &[bool],
    width: usize,
    height: usize,
) -> Result<Vec<[f64; 3]>, ReliefError> {
    let n = width * height;
    let mut common = vec![0.0f32; n];
    let mut count = 0usize;
    for (w, _) in whites.iter().zip(in_common).filter(|(_, &c)| c) {
        check_plane("white frame", w.len(), width, height)?;
        let mean = w.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        if mean <= 0.0 {
            continue;
        }
        for (c, &v) in common.iter_mut().zip(w.iter()) {
            *c += (v as f64 / mean) as f32;
        }
        count += 1;
    }
    let common = (count > 0).then(|| {
        for c in &mut common {
            *c /= count as f32;
        }
        common
    });
    whites
        .iter()
        .zip(drawn)
        .map(|(w, d)| fit_line_source(w, common.as_deref(), width, height, d))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_source_field_gives_its_source_back() {
        let (w, h) = (160usize, 120usize);
        let src = [80.0, -70.0, 90.0];
        let white: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let d2 = (src[0] - x).powi(2) + (src[1] - y).powi(2) + src[2] * src[2];
                (3e5 * src[2] / (d2 * d2.sqrt())) as f32
            })
            .collect();
        let got = fit_point_source(&white, None, w, h, [80.0, -30.0, 60.0]).unwrap();
        let e = ((got[0] - src[0]).powi(2) + (got[1] - src[1]).powi(2) + (got[2] - src[2]).powi(2))
            .sqrt();
        // Measured: 0.1 px (the search stops at a 0.05 px step).
        assert!(e < 1.0, "{got:?}");
        let ff = FlatField::from_frames(&[&white, &white], w, h).unwrap();
        let mut img = white.clone();
        ff.apply(&mut img, 0.0).unwrap();
        assert!(img.iter().all(|&v| (v - 1.0).abs() < 1e-6));
    }
}
