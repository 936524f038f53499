//! The illumination (flat-field) map from white-target snapshots (thesis sections 5.5, 5.6):
//! reject snapshots that show texture, that were taken at a position already used, or whose
//! illumination disagrees with the running median (the device moved, tilted or was lifted); combine
//! the rest per Bayer site robustly so that the paper's own texture and the noise blend away;
//! smooth each site's map (illumination is smooth); normalise to gains.
//!
//! [`flat_field_from_white_frames`] is the whole batch; [`SnapshotChecker`] is the per-snapshot
//! screening the guided workflow runs live.

use crate::imaging::flatfield::GAIN_MAX;
use crate::imaging::{FlatField, Frame};

use super::planes::{self, Layout, Planes};
use super::CalibrationError;

/// How the snapshots are combined per pixel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    /// Median of the snapshots.
    Median,
    /// Mean after dropping this fraction of the values at each end (0 = plain mean).
    TrimmedMean { fraction: f64 },
}

/// How each site's map is smoothed before it becomes gains.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Smoothing {
    None,
    /// Gaussian-weighted local linear fit with this standard deviation in frame pixels.
    LocalLinear {
        sigma_px: f64,
    },
}

/// What the gains bring each channel to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Normalisation {
    /// Each channel keeps its mean level (colour balance untouched).
    PerChannel,
    /// Every channel is brought to the green channel's mean level: a white target comes out
    /// neutral, so the map also white-balances.
    Neutral,
}

/// Options of the flat-field computation. `Default` suits 8-bit frames of a paper stack.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatFieldOptions {
    pub combine: Combine,
    pub smoothing: Smoothing,
    pub normalisation: Normalisation,
    /// A frame with the lights off, subtracted first (and kept in the map).
    pub dark: Option<Frame>,
    /// A snapshot whose high-pass residual has more than this fraction of outliers (beyond
    /// `outlier_sigmas` robust deviations) shows texture (print, an edge, dirt) and is rejected.
    pub max_outlier_fraction: f64,
    pub outlier_sigmas: f64,
    /// ... or whose mean absolute high-pass residual exceeds this fraction of its level (dense
    /// print, a halftone picture: too much texture for outliers to stand out).
    pub max_relative_texture: f64,
    /// A snapshot whose coarse illumination (16x16 site cells, level-normalised) deviates from
    /// the median of the snapshots by more than this RMS fraction is rejected as moved or lifted.
    pub max_shape_deviation: f64,
    /// Reject a snapshot whose fine texture correlates with an accepted one above this: it was
    /// taken at the same position, so it would not average the target's texture away.
    pub max_same_position_correlation: Option<f64>,
    /// Snapshots with more than this fraction of pixels at or above 250 are rejected.
    pub max_saturated_fraction: f64,
    /// Fewer usable snapshots than this is an error.
    pub min_frames: usize,
}

impl Default for FlatFieldOptions {
    fn default() -> Self {
        FlatFieldOptions {
            combine: Combine::TrimmedMean { fraction: 0.2 },
            smoothing: Smoothing::LocalLinear { sigma_px: 12.0 },
            normalisation: Normalisation::PerChannel,
            dark: None,
            max_outlier_fraction: 0.002,
            outlier_sigmas: 6.0,
            max_relative_texture: 0.05,
            max_shape_deviation: 0.03,
            max_same_position_correlation: Some(0.06),
            max_saturated_fraction: 0.0005,
            min_frames: 2,
        }
    }
}

/// Why a snapshot was left out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Rejection {
    /// Too many high-pass outliers, or too strong a residual: print, an edge or dirt in view.
    Texture {
        outlier_fraction: f64,
        relative_texture: f64,
    },
    /// Its illumination disagrees with the running median: moved during capture, lifted, tilted.
    Motion {
        shape_deviation: f64,
    },
    /// Taken where an accepted snapshot was (texture correlation with snapshot `with`).
    SamePosition {
        with: usize,
        correlation: f64,
    },
    Saturated {
        fraction: f64,
    },
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Texture {
                outlier_fraction,
                relative_texture,
            } => write!(
                f,
                "texture: {:.3} % of pixels off the smooth field, residual {:.1} % of the level",
                100.0 * outlier_fraction,
                100.0 * relative_texture
            ),
            Rejection::Motion { shape_deviation } => write!(
                f,
                "motion: illumination differs from the median by {:.2} % RMS",
                100.0 * shape_deviation
            ),
            Rejection::SamePosition { with, correlation } => write!(
                f,
                "not moved: same texture as snapshot {with} (correlation {correlation:.3})"
            ),
            Rejection::Saturated { fraction } => {
                write!(f, "saturated: {:.3} % of pixels >= 250", 100.0 * fraction)
            }
        }
    }
}

/// What the computation found.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FlatFieldStats {
    pub snapshots: usize,
    pub used: usize,
    /// (snapshot index, reason).
    pub rejected: Vec<(usize, Rejection)>,
    /// Mean level of each channel (R, G, B) of the combined white, digital numbers (dark removed).
    pub channel_mean: [f64; 3],
    /// Smallest and largest gain of each channel.
    pub gain_min: [f64; 3],
    pub gain_max: [f64; 3],
    /// Illumination non-uniformity of each channel: (max - min) / mean of the smoothed map.
    pub nonuniformity: [f64; 3],
    /// RMS of (combined - smoothed) / smoothed per channel: the noise left before smoothing.
    pub residual_rms: [f64; 3],
    /// Gains clamped to the Q4.12 range (dead or unlit pixels).
    pub clamped: usize,
    /// White balance folded into the gains, per channel (R, G, B): the factor each channel's
    /// mean level was multiplied by on top of evening out the light. `[1, 1, 1]` for
    /// [`Normalisation::PerChannel`]; `G/R, 1, G/B` of the white for [`Normalisation::Neutral`].
    #[serde(default = "unit_balance")]
    pub balance: [f64; 3],
}

fn unit_balance() -> [f64; 3] {
    [1.0; 3]
}

/// Per-snapshot measurements shared by the batch and the live checker.
#[derive(Debug, Clone)]
pub struct SnapshotMeasure {
    /// Coarse level-normalised illumination: 16x16 cells of every plane, concatenated.
    pub coarse: Vec<f64>,
    /// Fine texture (band-pass residual) of the first green plane, for the same-position test.
    pub texture: Vec<f32>,
    pub outlier_fraction: f64,
    /// Largest mean absolute high-pass residual over a plane's mean level.
    pub relative_texture: f64,
    pub saturated_fraction: f64,
}

/// Coarse cell side in plane pixels.
const CELL: usize = 16;
/// Radius of the box the high-pass residual is taken against, plane pixels.
const HIGHPASS_RADIUS: usize = 3;

/// Measures one snapshot (dark already subtracted from `planes` when there is one).
pub fn measure_snapshot(p: &Planes, raw: &Frame, outlier_sigmas: f64) -> SnapshotMeasure {
    let mut coarse = Vec::new();
    let mut worst_outliers = 0.0f64;
    let mut worst_relative = 0.0f64;
    let mut texture = Vec::new();
    let mut smooth = Vec::new();
    let green = (0..p.planes.len())
        .find(|&k| p.layout.channel(k) == 1)
        .unwrap_or(0);
    for (k, plane) in p.planes.iter().enumerate() {
        let (_, _, cells) = planes::block_means(plane, p.w, p.h, CELL);
        let m = cells.iter().sum::<f64>() / cells.len().max(1) as f64;
        coarse.extend(cells.iter().map(|v| v / m.max(1e-9)));
        planes::box_blur(plane, p.w, p.h, HIGHPASS_RADIUS, &mut smooth);
        let resid: Vec<f32> = plane.iter().zip(&smooth).map(|(a, b)| a - b).collect();
        // Robust deviation from a subsample's median absolute residual.
        let sample: Vec<f64> = resid.iter().step_by(7).map(|v| (*v as f64).abs()).collect();
        let sigma = (1.4826 * planes::median(&sample)).max(0.5);
        let limit = (outlier_sigmas * sigma) as f32;
        let out = resid.iter().filter(|v| v.abs() > limit).count();
        worst_outliers = worst_outliers.max(out as f64 / resid.len().max(1) as f64);
        let level = planes::mean(plane).max(1e-9);
        let mean_abs =
            resid.iter().map(|v| v.abs() as f64).sum::<f64>() / resid.len().max(1) as f64;
        worst_relative = worst_relative.max(mean_abs / level);
        if k == green {
            // A band (3x3 box minus the wider box): the target's fibre texture survives, most of
            // the pixel noise does not, so repeats stand out more clearly.
            let mut fine = Vec::new();
            planes::box_blur(plane, p.w, p.h, 1, &mut fine);
            texture = fine.iter().zip(&smooth).map(|(a, b)| a - b).collect();
        }
    }
    let sat = raw.data.iter().filter(|&&v| v >= 250).count();
    SnapshotMeasure {
        coarse,
        texture,
        outlier_fraction: worst_outliers,
        relative_texture: worst_relative,
        saturated_fraction: sat as f64 / raw.data.len().max(1) as f64,
    }
}

/// RMS of `a / b` around its mean, as a fraction.
fn shape_deviation(a: &[f64], b: &[f64]) -> f64 {
    let ratios: Vec<f64> = a
        .iter()
        .zip(b)
        .filter(|(_, &y)| y > 0.0)
        .map(|(x, y)| x / y)
        .collect();
    if ratios.is_empty() {
        return 0.0;
    }
    let m = ratios.iter().sum::<f64>() / ratios.len() as f64;
    (ratios.iter().map(|r| (r / m - 1.0).powi(2)).sum::<f64>() / ratios.len() as f64).sqrt()
}

fn median_coarse(maps: &[&[f64]]) -> Vec<f64> {
    let n = maps.first().map_or(0, |m| m.len());
    let mut col = Vec::with_capacity(maps.len());
    (0..n)
        .map(|i| {
            col.clear();
            col.extend(maps.iter().map(|m| m[i]));
            planes::median(&col)
        })
        .collect()
}

/// Screens snapshots one at a time, as the guided workflow takes them: texture, saturation, same
/// position as an accepted one, and agreement with the running median of the accepted ones.
pub struct SnapshotChecker {
    options: FlatFieldOptions,
    dark: Option<Planes>,
    accepted: Vec<SnapshotMeasure>,
}

impl SnapshotChecker {
    pub fn new(options: FlatFieldOptions) -> Result<Self, CalibrationError> {
        let dark = options.dark.as_ref().map(Planes::from_frame).transpose()?;
        Ok(SnapshotChecker {
            options,
            dark,
            accepted: Vec::new(),
        })
    }

    pub fn accepted(&self) -> usize {
        self.accepted.len()
    }

    /// Checks a snapshot; on `Ok(())` it joins the accepted set.
    pub fn check(&mut self, frame: &Frame) -> Result<Result<(), Rejection>, CalibrationError> {
        let mut p = Planes::from_frame(frame)?;
        subtract_dark(&mut p, self.dark.as_ref())?;
        let m = measure_snapshot(&p, frame, self.options.outlier_sigmas);
        if let Some(r) = screen(&self.options, &m, &self.accepted) {
            return Ok(Err(r));
        }
        if !self.accepted.is_empty() {
            let maps: Vec<&[f64]> = self.accepted.iter().map(|a| a.coarse.as_slice()).collect();
            let med = median_coarse(&maps);
            let dev = shape_deviation(&m.coarse, &med);
            if dev > self.options.max_shape_deviation {
                return Ok(Err(Rejection::Motion {
                    shape_deviation: dev,
                }));
            }
        }
        self.accepted.push(m);
        Ok(Ok(()))
    }
}

/// Texture, saturation and same-position tests against the accepted snapshots.
fn screen(
    options: &FlatFieldOptions,
    m: &SnapshotMeasure,
    accepted: &[SnapshotMeasure],
) -> Option<Rejection> {
    if m.saturated_fraction > options.max_saturated_fraction {
        return Some(Rejection::Saturated {
            fraction: m.saturated_fraction,
        });
    }
    if m.outlier_fraction > options.max_outlier_fraction
        || m.relative_texture > options.max_relative_texture
    {
        return Some(Rejection::Texture {
            outlier_fraction: m.outlier_fraction,
            relative_texture: m.relative_texture,
        });
    }
    if let Some(limit) = options.max_same_position_correlation {
        for (j, a) in accepted.iter().enumerate() {
            let c = planes::correlation(&m.texture, &a.texture);
            if c > limit {
                return Some(Rejection::SamePosition {
                    with: j,
                    correlation: c,
                });
            }
        }
    }
    None
}

fn subtract_dark(p: &mut Planes, dark: Option<&Planes>) -> Result<(), CalibrationError> {
    let Some(d) = dark else { return Ok(()) };
    if d.layout != p.layout || (d.w, d.h) != (p.w, p.h) {
        return Err(CalibrationError::Mismatch {
            what: format!(
                "dark frame {}x{} does not match the {}x{} white frames",
                d.frame_w, d.frame_h, p.frame_w, p.frame_h
            ),
        });
    }
    for (plane, dp) in p.planes.iter_mut().zip(&d.planes) {
        for (v, &dv) in plane.iter_mut().zip(dp) {
            *v = (*v - dv).max(0.0);
        }
    }
    Ok(())
}

/// Builds the flat field from white-target snapshots: screening, robust combination per Bayer
/// site (or per channel), smoothing and normalisation (see the module doc and
/// [`FlatFieldOptions`]). Bayer and gray frames give one gain a pixel; rgb8 and yuv420p frames one
/// per RGB channel. The dark frame, if any, is subtracted first and stored in the map.
pub fn flat_field_from_white_frames(
    frames: &[Frame],
    options: &FlatFieldOptions,
) -> Result<(FlatField, FlatFieldStats), CalibrationError> {
    let first = frames.first().ok_or(CalibrationError::NotEnoughSnapshots {
        used: 0,
        needed: options.min_frames.max(1),
        rejected: String::new(),
    })?;
    let dark = options.dark.as_ref().map(Planes::from_frame).transpose()?;
    for f in frames {
        if (f.format, f.width, f.height) != (first.format, first.width, first.height) {
            return Err(CalibrationError::Mismatch {
                what: format!(
                    "snapshot {} is {}x{} {}, the first is {}x{} {}",
                    f.sequence,
                    f.width,
                    f.height,
                    f.format,
                    first.width,
                    first.height,
                    first.format
                ),
            });
        }
    }
    // The snapshots are measured independently: on both cores.
    let all = planes::par_map(frames, |f| {
        let mut p = Planes::from_frame(f)?;
        subtract_dark(&mut p, dark.as_ref())?;
        let m = measure_snapshot(&p, f, options.outlier_sigmas);
        Ok::<_, CalibrationError>((p, m))
    })
    .into_iter()
    .collect::<Result<Vec<_>, _>>()?;
    // Texture, saturation and repeated positions, in order.
    let mut rejected: Vec<(usize, Rejection)> = Vec::new();
    let mut kept: Vec<usize> = Vec::new();
    {
        let mut accepted: Vec<SnapshotMeasure> = Vec::new();
        for (i, (_, m)) in all.iter().enumerate() {
            match screen(options, m, &accepted) {
                Some(Rejection::SamePosition { with, correlation }) => rejected.push((
                    i,
                    Rejection::SamePosition {
                        with: kept[with],
                        correlation,
                    },
                )),
                Some(r) => rejected.push((i, r)),
                None => {
                    accepted.push(m.clone());
                    kept.push(i);
                }
            }
        }
    }
    // Illumination shape against the median of every remaining snapshot (a batch has no order
    // to trust, so the first snapshot is judged like the others).
    if kept.len() >= 3 {
        let maps: Vec<&[f64]> = kept.iter().map(|&i| all[i].1.coarse.as_slice()).collect();
        let med = median_coarse(&maps);
        kept.retain(|&i| {
            let dev = shape_deviation(&all[i].1.coarse, &med);
            if dev > options.max_shape_deviation {
                rejected.push((
                    i,
                    Rejection::Motion {
                        shape_deviation: dev,
                    },
                ));
                false
            } else {
                true
            }
        });
    }
    rejected.sort_by_key(|(i, _)| *i);
    for (i, r) in &rejected {
        tracing::info!(snapshot = i, "flat field: rejected ({r})");
    }
    if kept.len() < options.min_frames.max(1) {
        return Err(CalibrationError::NotEnoughSnapshots {
            used: kept.len(),
            needed: options.min_frames.max(1),
            rejected: rejected
                .iter()
                .map(|(i, r)| format!("#{i} {r}"))
                .collect::<Vec<_>>()
                .join("; "),
        });
    }
    let used: Vec<&Planes> = kept.iter().map(|&i| &all[i].0).collect();
    let combined = combine(&used, options.combine);
    let (ff, stats) = gains_from_combined(&combined, options, dark.as_ref())?;
    Ok((
        ff,
        FlatFieldStats {
            snapshots: frames.len(),
            used: kept.len(),
            rejected,
            ..stats
        },
    ))
}

/// Per-pixel robust combination, each snapshot first scaled to the common level (so that a
/// flicker of the light does not weigh in).
pub fn combine(snapshots: &[&Planes], how: Combine) -> Planes {
    let base = snapshots[0];
    let levels: Vec<f64> = snapshots
        .iter()
        .map(|p| p.means().iter().sum::<f64>())
        .collect();
    let reference = planes::median(&levels).max(1e-9);
    let scale: Vec<f32> = levels
        .iter()
        .map(|&l| (reference / l.max(1e-9)) as f32)
        .collect();
    let n = snapshots.len();
    let (lo, hi) = match how {
        Combine::Median => (0, n),
        Combine::TrimmedMean { fraction } => {
            let cut = ((fraction.clamp(0.0, 0.49)) * n as f64).floor() as usize;
            (cut, n - cut)
        }
    };
    let ks: Vec<usize> = (0..base.planes.len()).collect();
    let planes = planes::par_map(&ks, |&k| {
        let sources: Vec<&[f32]> = snapshots.iter().map(|s| s.planes[k].as_slice()).collect();
        combine_plane(&sources, &scale, how, lo, hi)
    });
    Planes {
        planes,
        ..base.clone()
    }
}

/// Pixels combined at once: the snapshots' values of a block sit in `n` rows of this many, so
/// that the sorting network runs element-wise along rows (vectorised, no branch).
const COMBINE_BLOCK: usize = 256;

/// One plane of [`combine`]: every pixel's `n` scaled values sorted by an odd-even
/// transposition network (n rounds of compare-exchange, which sorts any input), then the median
/// or the mean of the sorted values `lo..hi`, summed in the same order as a sorted slice.
fn combine_plane(
    sources: &[&[f32]],
    scale: &[f32],
    how: Combine,
    lo: usize,
    hi: usize,
) -> Vec<f32> {
    let n = sources.len();
    let len = sources.first().map_or(0, |s| s.len());
    let mut out = vec![0f32; len];
    let mut buf = vec![0f32; n * COMBINE_BLOCK];
    for start in (0..len).step_by(COMBINE_BLOCK) {
        let b = COMBINE_BLOCK.min(len - start);
        for (j, (src, &sc)) in sources.iter().zip(scale).enumerate() {
            for (v, &x) in buf[j * b..(j + 1) * b]
                .iter_mut()
                .zip(&src[start..start + b])
            {
                *v = x * sc;
            }
        }
        for round in 0..n {
            for j in (round % 2..n.saturating_sub(1)).step_by(2) {
                let (low, high) = buf[j * b..(j + 2) * b].split_at_mut(b);
                for (x, y) in low.iter_mut().zip(high.iter_mut()) {
                    let (a, c) = (*x, *y);
                    *x = a.min(c);
                    *y = a.max(c);
                }
            }
        }
        let row = |j: usize| &buf[j * b..(j + 1) * b];
        let o = &mut out[start..start + b];
        match how {
            Combine::Median => {
                if n % 2 == 1 {
                    o.copy_from_slice(row(n / 2));
                } else {
                    for ((v, &a), &c) in o.iter_mut().zip(row(n / 2 - 1)).zip(row(n / 2)) {
                        *v = 0.5 * (a + c);
                    }
                }
            }
            Combine::TrimmedMean { .. } => {
                o.fill(-0.0);
                for j in lo..hi {
                    for (v, &x) in o.iter_mut().zip(row(j)) {
                        *v += x;
                    }
                }
                let d = (hi - lo).max(1) as f32;
                for v in o.iter_mut() {
                    *v /= d;
                }
            }
        }
    }
    out
}

/// Smooths a combined white and turns it into gains.
fn gains_from_combined(
    combined: &Planes,
    options: &FlatFieldOptions,
    dark: Option<&Planes>,
) -> Result<(FlatField, FlatFieldStats), CalibrationError> {
    let layout = combined.layout;
    let plane_sigma = match (options.smoothing, layout) {
        (Smoothing::None, _) => 0.0,
        // A site plane has half the frame's resolution.
        (Smoothing::LocalLinear { sigma_px }, Layout::Bayer(_)) => sigma_px / 2.0,
        (Smoothing::LocalLinear { sigma_px }, _) => sigma_px,
    };
    let smooth: Vec<Vec<f32>> = planes::par_map(&combined.planes, |p| {
        planes::local_linear_smooth(p, combined.w, combined.h, plane_sigma)
    });
    // Channel levels: mean of the smoothed planes of each channel.
    let mut sum = [0.0f64; 3];
    let mut count = [0usize; 3];
    let mut residual = [0.0f64; 3];
    let mut rcount = [0usize; 3];
    let mut lo = [f64::MAX; 3];
    let mut hi = [f64::MIN; 3];
    for (k, (s, c)) in smooth.iter().zip(&combined.planes).enumerate() {
        let ch = layout.channel(k);
        sum[ch] += planes::mean(s);
        count[ch] += 1;
        for (&sv, &cv) in s.iter().zip(c) {
            if sv > 0.0 {
                residual[ch] += ((cv - sv) as f64 / sv as f64).powi(2);
                rcount[ch] += 1;
            }
            lo[ch] = lo[ch].min(sv as f64);
            hi[ch] = hi[ch].max(sv as f64);
        }
    }
    let level: [f64; 3] = [0, 1, 2].map(|c| {
        if count[c] > 0 {
            sum[c] / count[c] as f64
        } else {
            0.0
        }
    });
    if level.iter().zip(&count).any(|(&l, &n)| n > 0 && l < 1.0) {
        return Err(CalibrationError::TooDark {
            channel_mean: level,
        });
    }
    let target: [f64; 3] = match options.normalisation {
        Normalisation::PerChannel => level,
        Normalisation::Neutral => [level[1]; 3],
    };
    let mut clamped = 0usize;
    let mut gmin = [f64::MAX; 3];
    let mut gmax = [f64::MIN; 3];
    let gain_planes: Vec<Vec<f32>> = smooth
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let ch = layout.channel(k);
            s.iter()
                .map(|&v| {
                    let g = target[ch] / (v as f64).max(1e-6);
                    let gc = g.clamp(1.0 / 4096.0, GAIN_MAX);
                    if gc != g {
                        clamped += 1;
                    }
                    gmin[ch] = gmin[ch].min(gc);
                    gmax[ch] = gmax[ch].max(gc);
                    gc as f32
                })
                .collect()
        })
        .collect();
    let gains_view = Planes {
        planes: gain_planes,
        ..combined.clone()
    };
    let gains = gains_view.interleave(|_, v| v);
    let dark_bytes = dark.map(|d| d.to_flat_layout_u8());
    let ff = FlatField::from_gains(
        combined.frame_w,
        combined.frame_h,
        layout.flat_channels(),
        &gains,
        dark_bytes,
    )
    .map_err(CalibrationError::Imaging)?;
    let fix = |a: [f64; 3]| {
        a.map(|v| {
            if v.is_finite() && v.abs() < f64::MAX {
                v
            } else {
                0.0
            }
        })
    };
    let stats = FlatFieldStats {
        snapshots: 0,
        used: 0,
        rejected: Vec::new(),
        balance: [0, 1, 2].map(|c| {
            if count[c] > 0 && level[c] > 0.0 {
                target[c] / level[c]
            } else {
                1.0
            }
        }),
        channel_mean: level,
        gain_min: fix(gmin),
        gain_max: fix(gmax),
        nonuniformity: [0, 1, 2].map(|c| {
            if level[c] > 0.0 && count[c] > 0 {
                (hi[c] - lo[c]) / level[c]
            } else {
                0.0
            }
        }),
        residual_rms: [0, 1, 2].map(|c| {
            if rcount[c] > 0 {
                (residual[c] / rcount[c] as f64).sqrt()
            } else {
                0.0
            }
        }),
        clamped,
    };
    Ok((ff, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::{BayerPattern, PixelFormat};

    /// The direct per-pixel combination (sort the scaled values, take the median or the trimmed
    /// mean): what the sorting network must reproduce.
    fn combine_reference(snapshots: &[&Planes], how: Combine) -> Planes {
        let levels: Vec<f64> = snapshots
            .iter()
            .map(|p| p.means().iter().sum::<f64>())
            .collect();
        let reference = planes::median(&levels).max(1e-9);
        let scale: Vec<f32> = levels
            .iter()
            .map(|&l| (reference / l.max(1e-9)) as f32)
            .collect();
        let n = snapshots.len();
        let (lo, hi) = match how {
            Combine::Median => (0, n),
            Combine::TrimmedMean { fraction } => {
                let cut = ((fraction.clamp(0.0, 0.49)) * n as f64).floor() as usize;
                (cut, n - cut)
            }
        };
        let mut out = snapshots[0].clone();
        let mut vals = vec![0f32; n];
        for (k, plane) in out.planes.iter_mut().enumerate() {
            for (i, o) in plane.iter_mut().enumerate() {
                for (j, s) in snapshots.iter().enumerate() {
                    vals[j] = s.planes[k][i] * scale[j];
                }
                vals.sort_unstable_by(|a, b| a.total_cmp(b));
                *o = match how {
                    Combine::Median if n % 2 == 1 => vals[n / 2],
                    Combine::Median => 0.5 * (vals[n / 2 - 1] + vals[n / 2]),
                    Combine::TrimmedMean { .. } => {
                        vals[lo..hi].iter().sum::<f32>() / (hi - lo).max(1) as f32
                    }
                };
            }
        }
        out
    }

    /// `count` white-ish Bayer snapshots of 70x46 (a plane size that is not a multiple of the
    /// combining block) with pixel noise and a flicker of the level.
    fn snapshots(count: usize) -> Vec<Planes> {
        let mut state = 5u32;
        (0..count)
            .map(|s| {
                let data: Vec<u8> = (0..140 * 92)
                    .map(|i| {
                        state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                        (150 + s as u32 * 3 + (i % 140) as u32 / 4 + (state >> 28)) as u8
                    })
                    .collect();
                let f = Frame::new(PixelFormat::Bayer8(BayerPattern::Rggb), 140, 92, data).unwrap();
                Planes::from_frame(&f).unwrap()
            })
            .collect()
    }

    #[test]
    fn the_sorting_network_combines_exactly_as_sorting_does() {
        for count in [1, 2, 5, 16] {
            let all = snapshots(count);
            let refs: Vec<&Planes> = all.iter().collect();
            for how in [
                Combine::Median,
                Combine::TrimmedMean { fraction: 0.2 },
                Combine::TrimmedMean { fraction: 0.0 },
            ] {
                // Same values in the same order of summation: equal to the bit.
                assert_eq!(
                    combine(&refs, how),
                    combine_reference(&refs, how),
                    "{count} snapshots, {how:?}"
                );
            }
        }
    }
}
