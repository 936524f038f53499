//! What a relief looks like on screen or in a file: shaded relief (a fixed light from the north
//! west, the cartographers' convention), normals as colours, heights and albedo as 16-bit planes.

/// Lambertian shading of the normals under a light from the north-west at 45 degrees, 0..=1.
pub fn shaded(normals: &[[f32; 3]]) -> Vec<f32> {
    let l = [-0.5f32, -0.5, std::f32::consts::FRAC_1_SQRT_2];
    normals
        .iter()
        .map(|n| (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0))
        .collect()
}

/// Normals as packed RGB8, each component `(c + 1) / 2` (the usual normal-map encoding).
pub fn normals_rgb8(normals: &[[f32; 3]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(normals.len() * 3);
    for n in normals {
        for &c in n {
            out.push((((c + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
        }
    }
    out
}

/// Normals as packed 16-bit RGB, each component `(c + 1) / 2` of 65535.
pub fn normals_rgb16(normals: &[[f32; 3]]) -> Vec<u16> {
    let mut out = Vec::with_capacity(normals.len() * 3);
    for n in normals {
        for &c in n {
            out.push((((c + 1.0) * 0.5).clamp(0.0, 1.0) * 65535.0 + 0.5) as u16);
        }
    }
    out
}

/// A plane scaled into 16 bits: `(v - offset) / step`, clamped; returns the samples and the
/// `(offset, step)` that map them back (`v = offset + step * sample`). The range is the plane's own.
pub fn to_u16(plane: &[f32]) -> (Vec<u16>, f64, f64) {
    let (lo, hi) = plane
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    if plane.is_empty() || hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return (vec![0; plane.len()], lo.min(0.0) as f64, 1.0);
    }
    let step = (hi - lo) as f64 / 65535.0;
    let out = plane
        .iter()
        .map(|&v| (((v - lo) as f64 / step).round()).clamp(0.0, 65535.0) as u16)
        .collect();
    (out, lo as f64, step)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encodings_round_trip_their_ranges() {
        let (s, off, step) = to_u16(&[-1.0, 0.0, 3.0]);
        assert_eq!(s, vec![0, 16384, 65535]);
        assert!((off + 1.0).abs() < 1e-12 && (off + step * 65535.0 - 3.0).abs() < 1e-6);
        assert_eq!(normals_rgb8(&[[0.0, 0.0, 1.0]]), vec![128, 128, 255]);
        let lit = shaded(&[[0.0, 0.0, 1.0], [-0.6, -0.6, 0.53]]);
        assert!(lit[1] > lit[0]);
    }
}
