//! Least-squares photometric stereo: per pixel, the albedo-scaled normal `b = rho n` that best
//! explains the intensities under K >= 3 known lights.
//!
//! Image convention: each image is divided by its light's flat field (the white target under that
//! light, see the calibration), so a flat sheet of albedo `rho` reads `rho / rho_white` everywhere.
//! Under a Lambertian surface a pixel then reads `I_k = rho (n . l_k) / l_k.z` (`l_k` the unit
//! direction to light `k` at that pixel; the `/ l_k.z` is the flat field's own `n . l` for the flat
//! normal), which is linear in `b`: `I_k = b . m_k` with `m_k = l_k / l_k.z`. The 3x3 normal
//! equations are solved per pixel because near lights change direction across the frame.
//! Shadowed readings (`n . l < 0` clips to 0) break the model: with more than three lights the
//! darkest reading is dropped where it is under `shadow_fraction` of the brightest.

use super::{check_plane, ReliefError};

/// Where a light is, as the pixel grid of the images sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LightDir {
    /// The same direction everywhere (need not be unit length).
    Distant([f64; 3]),
    /// A point source at `(x, y, z)` in pixel units, the sheet at z = 0 (z towards the camera).
    Point([f64; 3]),
}

impl LightDir {
    /// The unit direction to the light at pixel `(x, y)`.
    #[inline]
    pub fn at(&self, x: f64, y: f64) -> [f64; 3] {
        let v = match *self {
            LightDir::Distant(d) => d,
            LightDir::Point(p) => [p[0] - x, p[1] - y, p[2]],
        };
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-300);
        [v[0] / n, v[1] / n, v[2] / n]
    }

    /// The same light seen from an image whose pixel `(x, y)` is this one's `(x + dx, y + dy)`
    /// (a crop, or a frame pasted at an offset).
    pub fn shifted(&self, dx: f64, dy: f64) -> LightDir {
        match *self {
            LightDir::Distant(d) => LightDir::Distant(d),
            LightDir::Point(p) => LightDir::Point([p[0] - dx, p[1] - dy, p[2]]),
        }
    }
}

/// One image and the light it was taken under.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    pub image: &'a [f32],
    pub light: LightDir,
}

/// Options of [`photometric_stereo`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PsOptions {
    /// With more than 3 lights, a reading under this fraction of the pixel's brightest is taken
    /// for a shadow and left out.
    pub shadow_fraction: f32,
    /// Pixels whose brightest reading is under this are left flat with albedo 0 (no signal).
    pub min_signal: f32,
}

impl Default for PsOptions {
    fn default() -> Self {
        PsOptions {
            shadow_fraction: 0.05,
            min_signal: 1e-3,
        }
    }
}

/// Albedo (relative to the white target), unit normals and the RMS residual of the fit per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct PsResult {
    pub width: usize,
    pub height: usize,
    pub albedo: Vec<f32>,
    pub normals: Vec<[f32; 3]>,
    pub residual: Vec<f32>,
}

/// Solves `b` per pixel from the observations (see the module doc for the image convention).
pub fn photometric_stereo(
    width: usize,
    height: usize,
    observations: &[Observation<'_>],
    options: &PsOptions,
) -> Result<PsResult, ReliefError> {
    if observations.len() < 3 {
        return Err(ReliefError::TooFewLights {
            got: observations.len(),
        });
    }
    for o in observations {
        check_plane("photometric stereo image", o.image.len(), width, height)?;
    }
    // The directions must span 3-D at the centre (the same test holds elsewhere unless a point
    // light sits on the sheet).
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    let m0: Vec<[f64; 3]> = observations
        .iter()
        .map(|o| scaled(o.light.at(cx, cy)))
        .collect();
    if solve(&m0, &vec![1.0; m0.len()], None).is_none() {
        return Err(ReliefError::DegenerateLights);
    }
    let n = width * height;
    let mut out = PsResult {
        width,
        height,
        albedo: vec![0.0; n],
        normals: vec![[0.0, 0.0, 1.0]; n],
        residual: vec![0.0; n],
    };
    let k = observations.len();
    let mut m = vec![[0.0f64; 3]; k];
    let mut v = vec![0.0f64; k];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let mut brightest = 0.0f32;
            let mut darkest = (f32::MAX, 0usize);
            for (j, o) in observations.iter().enumerate() {
                let val = o.image[i];
                m[j] = scaled(o.light.at(x as f64, y as f64));
                v[j] = val as f64;
                brightest = brightest.max(val);
                if val < darkest.0 {
                    darkest = (val, j);
                }
            }
            if brightest < options.min_signal {
                continue;
            }
            let skip =
                (k > 3 && darkest.0 < options.shadow_fraction * brightest).then_some(darkest.1);
            let Some(b) = solve(&m, &v, skip) else {
                continue;
            };
            let len = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
            if len <= 0.0 || b[2] <= 0.0 {
                continue;
            }
            out.albedo[i] = len as f32;
            out.normals[i] = [
                (b[0] / len) as f32,
                (b[1] / len) as f32,
                (b[2] / len) as f32,
            ];
            let mut r2 = 0.0;
            let mut used = 0.0;
            for j in 0..k {
                if Some(j) == skip {
                    continue;
                }
                let e = m[j][0] * b[0] + m[j][1] * b[1] + m[j][2] * b[2] - v[j];
                r2 += e * e;
                used += 1.0;
            }
            out.residual[i] = (r2 / used).sqrt() as f32;
        }
    }
    Ok(out)
}

/// `l / l.z`: the flat-field-normalised light vector.
#[inline]
fn scaled(l: [f64; 3]) -> [f64; 3] {
    let z = l[2].max(1e-6);
    [l[0] / z, l[1] / z, 1.0]
}

/// Least squares `argmin |M b - v|` over the rows not skipped, by the 3x3 normal equations
/// (Cramer's rule); `None` when they are singular.
fn solve(m: &[[f64; 3]], v: &[f64], skip: Option<usize>) -> Option<[f64; 3]> {
    let mut a = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for (j, (row, &val)) in m.iter().zip(v).enumerate() {
        if Some(j) == skip {
            continue;
        }
        for p in 0..3 {
            r[p] += row[p] * val;
            for q in 0..3 {
                a[p][q] += row[p] * row[q];
            }
        }
    }
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(&a);
    let scale = a[0][0].abs() * a[1][1].abs() * a[2][2].abs();
    if !d.is_finite() || d.abs() <= 1e-9 * scale.max(1e-300) {
        return None;
    }
    let mut b = [0.0; 3];
    for (c, bc) in b.iter_mut().enumerate() {
        let mut ac = a;
        for p in 0..3 {
            ac[p][c] = r[p];
        }
        *bc = det(&ac) / d;
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four segments at 50 degrees of elevation, as the square light's (N, E, S, W).
    fn square_lights() -> [LightDir; 4] {
        let (c, s) = (50f64.to_radians().cos(), 50f64.to_radians().sin());
        [
            LightDir::Distant([0.0, -c, s]),
            LightDir::Distant([c, 0.0, s]),
            LightDir::Distant([0.0, c, s]),
            LightDir::Distant([-c, 0.0, s]),
        ]
    }

    /// A hemisphere of radius 40 px on a 101 x 101 grid with albedo varying across it; the images
    /// are the closed-form Lambertian readings. Every pixel is recovered to rounding.
    #[test]
    fn recovers_a_sphere_and_its_albedo_exactly() {
        let (w, h) = (101usize, 101usize);
        let lights = square_lights();
        let mut truth = vec![None; w * h];
        let mut images = vec![vec![0.0f32; w * h]; 4];
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = (x as f64 - 50.0, y as f64 - 50.0);
                let r2 = dx * dx + dy * dy;
                if r2 > 30.0 * 30.0 {
                    continue;
                }
                let z = (1600.0 - r2).sqrt();
                let n = [dx / 40.0, dy / 40.0, z / 40.0];
                let rho = 0.3 + 0.5 * x as f64 / w as f64;
                truth[y * w + x] = Some((n, rho));
                for (img, l) in images.iter_mut().zip(&lights) {
                    let d = l.at(x as f64, y as f64);
                    let dot = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
                    img[y * w + x] = (rho * dot.max(0.0) / d[2]) as f32;
                }
            }
        }
        let obs: Vec<Observation> = images
            .iter()
            .zip(&lights)
            .map(|(image, &light)| Observation { image, light })
            .collect();
        let r = photometric_stereo(w, h, &obs, &PsOptions::default()).unwrap();
        let mut worst = (0.0f64, 0.0f64);
        for (i, t) in truth.iter().enumerate() {
            let Some((n, rho)) = t else { continue };
            let e = r.normals[i];
            let dot = (n[0] * e[0] as f64 + n[1] * e[1] as f64 + n[2] * e[2] as f64).min(1.0);
            worst.0 = worst.0.max(dot.acos().to_degrees());
            worst.1 = worst.1.max((r.albedo[i] as f64 - rho).abs());
        }
        // Measured: 0.017 degrees and 5e-8 (the images are f32).
        assert!(worst.0 < 0.05 && worst.1 < 1e-5, "{worst:?}");
    }

    #[test]
    fn point_lights_change_direction_across_the_frame_and_a_flat_sheet_stays_flat() {
        let (w, h) = (64usize, 48usize);
        let lights = [
            LightDir::Point([32.0, -40.0, 60.0]),
            LightDir::Point([100.0, 24.0, 60.0]),
            LightDir::Point([32.0, 88.0, 60.0]),
            LightDir::Point([-36.0, 24.0, 60.0]),
        ];
        // A flat sheet of albedo 0.7, flat-field corrected: 0.7 everywhere under every light.
        let img = vec![0.7f32; w * h];
        let obs: Vec<Observation> = lights
            .iter()
            .map(|&light| Observation { image: &img, light })
            .collect();
        let r = photometric_stereo(w, h, &obs, &PsOptions::default()).unwrap();
        for i in 0..w * h {
            assert!(
                (r.albedo[i] - 0.7).abs() < 1e-5 && r.normals[i][2] > 0.99999,
                "{i}"
            );
        }
    }

    #[test]
    fn refuses_too_few_or_degenerate_lights_and_bad_planes() {
        let img = vec![0.5f32; 4];
        let l = LightDir::Distant([0.0, 0.0, 1.0]);
        let two = [Observation {
            image: &img,
            light: l,
        }; 2];
        assert_eq!(
            photometric_stereo(2, 2, &two, &PsOptions::default()),
            Err(ReliefError::TooFewLights { got: 2 })
        );
        let three = [Observation {
            image: &img,
            light: l,
        }; 3];
        assert_eq!(
            photometric_stereo(2, 2, &three, &PsOptions::default()),
            Err(ReliefError::DegenerateLights)
        );
        let short = [Observation {
            image: &img[..3],
            light: l,
        }; 3];
        assert!(matches!(
            photometric_stereo(2, 2, &short, &PsOptions::default()),
            Err(ReliefError::PlaneSize { .. })
        ));
    }
}
