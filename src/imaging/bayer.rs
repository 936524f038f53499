//! Demosaicing of raw 8-bit Bayer frames to packed RGB8 (and, fused, to gray): bilinear and
//! Malvar-He-Cutler (MHC) gradient-corrected linear interpolation, for all four CFA patterns.
//!
//! Written by hand rather than taken from a crate because the hot path needs what no crate offers in
//! one pass: flat-field correction applied to the raw rows as they enter the kernel, and the tracker's
//! gray image produced alongside (or instead of) the RGB image, without intermediate full-frame
//! buffers.
//!
//! How a pass works: raw rows are copied (or flat-field corrected) once into a ring of five padded
//! rows, two pixels of mirror padding on each side, so the per-pixel kernels never branch on borders.
//! Mirroring is "reflect-101" (`-1 -> 1`, `w -> w-2`), which keeps the colour-filter parity, so a border
//! pixel sees a neighbourhood with the right colours. Rows above and below the frame are mirrored the
//! same way. Kernels work on pixel pairs (a colour site and a green site), so each row runs one
//! branch-free loop chosen by the row's colour and phase.

use super::{BayerChannel, BayerPattern, ImagingError};

/// Which interpolation turns the mosaic into RGB.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum DemosaicMethod {
    /// Average of the nearest same-colour neighbours (3x3); the fastest, softens edges and makes
    /// colour fringes.
    #[default]
    Bilinear,
    /// Malvar, He and Cutler (ICASSP 2004): bilinear plus a Laplacian correction from the channel
    /// that is present (5x5 kernels); sharper, fewer fringes, about twice the work.
    Mhc,
}

impl std::fmt::Display for DemosaicMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DemosaicMethod::Bilinear => "bilinear",
            DemosaicMethod::Mhc => "mhc",
        })
    }
}

impl std::str::FromStr for DemosaicMethod {
    type Err = ImagingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "bilinear" => Ok(DemosaicMethod::Bilinear),
            "mhc" | "malvar" => Ok(DemosaicMethod::Mhc),
            other => Err(ImagingError::UnknownMethod {
                name: other.to_string(),
            }),
        }
    }
}

/// Padding on each side of a ring row; MHC reaches two pixels out.
const PAD: usize = 2;
/// Rows in the ring: y-2 ..= y+2.
const RING: usize = 5;

/// Reflect-101 mirroring of a coordinate into `0..n`, repeated for tiny sizes; for `n >= 2` it keeps
/// the parity of `i`, so a mirrored neighbour has the colour the CFA would have given it.
#[inline]
pub(crate) fn mirror(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n <= 1 {
        return 0;
    }
    let mut i = i;
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * (n - 1) - i;
        } else {
            return i as usize;
        }
    }
}

/// Reusable demosaicing state: the method and the ring of padded rows (a few kilobytes), so that a
/// frame loop allocates nothing after the first frame of a given width.
#[derive(Debug, Clone, Default)]
pub struct Demosaicer {
    method: DemosaicMethod,
    ring: Vec<u8>,
}

impl Demosaicer {
    pub fn new(method: DemosaicMethod) -> Self {
        Demosaicer {
            method,
            ring: Vec::new(),
        }
    }

    pub fn method(&self) -> DemosaicMethod {
        self.method
    }

    /// Demosaics `raw` into packed RGB8 `out` (3 bytes a pixel).
    pub fn demosaic(
        &mut self,
        raw: &[u8],
        width: u32,
        height: u32,
        pattern: BayerPattern,
        out: &mut [u8],
    ) -> Result<(), ImagingError> {
        self.run(raw, width, height, pattern, Some(out), None, copy_row)
    }

    /// Demosaics straight to gray (mean of R, G and B, see [`super::gray`]) without an RGB buffer.
    pub fn demosaic_gray(
        &mut self,
        raw: &[u8],
        width: u32,
        height: u32,
        pattern: BayerPattern,
        gray: &mut [u8],
    ) -> Result<(), ImagingError> {
        self.run(raw, width, height, pattern, None, Some(gray), copy_row)
    }

    /// Demosaics to RGB8 and gray in one pass.
    pub fn demosaic_rgb_gray(
        &mut self,
        raw: &[u8],
        width: u32,
        height: u32,
        pattern: BayerPattern,
        rgb: &mut [u8],
        gray: &mut [u8],
    ) -> Result<(), ImagingError> {
        self.run(raw, width, height, pattern, Some(rgb), Some(gray), copy_row)
    }

    /// The pass behind every entry point. `prepare(y, raw_row, dst)` turns raw row `y` into the
    /// values the kernel sees (a copy, or the flat-field correction), once per row and pass.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run<F>(
        &mut self,
        raw: &[u8],
        width: u32,
        height: u32,
        pattern: BayerPattern,
        rgb: Option<&mut [u8]>,
        gray: Option<&mut [u8]>,
        mut prepare: F,
    ) -> Result<(), ImagingError>
    where
        F: FnMut(usize, &[u8], &mut [u8]),
    {
        let (w, h) = (width as usize, height as usize);
        check_len("raw Bayer frame", width, height, w * h, raw.len(), true)?;
        if let Some(rgb) = rgb.as_deref() {
            check_len("RGB output", width, height, 3 * w * h, rgb.len(), false)?;
        }
        if let Some(gray) = gray.as_deref() {
            check_len("gray output", width, height, w * h, gray.len(), false)?;
        }
        let stride = w + 2 * PAD;
        self.ring.resize(RING * stride, 0);
        let slot = |v: isize| (v + 2).rem_euclid(RING as isize) as usize;

        let mut fill = |ring: &mut [u8], v: isize| {
            let src_y = mirror(v, h);
            let dst = &mut ring[slot(v) * stride..][..stride];
            prepare(src_y, &raw[src_y * w..][..w], &mut dst[PAD..PAD + w]);
            for x in [-2isize, -1, w as isize, w as isize + 1] {
                dst[(x + PAD as isize) as usize] = dst[mirror(x, w) + PAD];
            }
        };
        for v in -2..=2 {
            fill(&mut self.ring, v);
        }

        let mut rgb = rgb;
        let mut gray = gray;
        for y in 0..h {
            if y > 0 {
                fill(&mut self.ring, y as isize + 2);
            }
            let row = |dy: isize| &self.ring[slot(y as isize + dy) * stride..][..stride];
            let rows = Rows {
                m2: row(-2),
                m1: row(-1),
                z: row(0),
                p1: row(1),
                p2: row(2),
            };
            let rgb_row = rgb.as_deref_mut().map(|o| &mut o[3 * w * y..][..3 * w]);
            let gray_row = gray.as_deref_mut().map(|o| &mut o[w * y..][..w]);
            let sites = pattern.sites();
            let (first, second) = (sites[2 * (y & 1)], sites[2 * (y & 1) + 1]);
            let g_first = first == BayerChannel::Green;
            let colour = if g_first { second } else { first };
            let c_is_red = colour == BayerChannel::Red;
            dispatch_row(self.method, g_first, c_is_red, &rows, w, rgb_row, gray_row);
        }
        Ok(())
    }
}

/// The default row preparation: the raw values as they are.
#[inline]
pub(crate) fn copy_row(_y: usize, src: &[u8], dst: &mut [u8]) {
    dst.copy_from_slice(src);
}

fn check_len(
    what: &str,
    width: u32,
    height: u32,
    expected: usize,
    actual: usize,
    input: bool,
) -> Result<(), ImagingError> {
    if width == 0 || height == 0 {
        return Err(ImagingError::EmptyFrame { width, height });
    }
    if expected != actual {
        return Err(ImagingError::BufferLength {
            what: format!(
                "{what} of {width}x{height}{}",
                if input { "" } else { " (destination)" }
            ),
            expected,
            actual,
        });
    }
    Ok(())
}

/// Demosaics a raw Bayer frame bilinearly into packed RGB8 (`out.len() == 3 * width * height`).
///
/// Allocates a small ring of rows per call; a frame loop should keep a [`Demosaicer`] instead.
pub fn demosaic_bilinear(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(DemosaicMethod::Bilinear).demosaic(raw, width, height, pattern, out)
}

/// Demosaics a raw Bayer frame with the Malvar-He-Cutler kernels into packed RGB8.
///
/// Allocates a small ring of rows per call; a frame loop should keep a [`Demosaicer`] instead.
pub fn demosaic_mhc(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(DemosaicMethod::Mhc).demosaic(raw, width, height, pattern, out)
}

/// Demosaics with the given method (see [`demosaic_bilinear`], [`demosaic_mhc`]).
pub fn demosaic(
    raw: &[u8],
    width: u32,
    height: u32,
    pattern: BayerPattern,
    method: DemosaicMethod,
    out: &mut [u8],
) -> Result<(), ImagingError> {
    Demosaicer::new(method).demosaic(raw, width, height, pattern, out)
}

/// The five padded ring rows around the output row; pixel `x` sits at index `x + PAD`.
struct Rows<'a> {
    m2: &'a [u8],
    m1: &'a [u8],
    z: &'a [u8],
    p1: &'a [u8],
    p2: &'a [u8],
}

/// Picks the monomorphised row loop, so the per-pixel code holds no run-time choices.
fn dispatch_row(
    method: DemosaicMethod,
    g_first: bool,
    c_is_red: bool,
    rows: &Rows<'_>,
    w: usize,
    rgb: Option<&mut [u8]>,
    gray: Option<&mut [u8]>,
) {
    macro_rules! go {
        ($kernel:ty) => {
            match (g_first, c_is_red) {
                (false, false) => row_loop::<$kernel, false, false>(rows, w, rgb, gray),
                (false, true) => row_loop::<$kernel, false, true>(rows, w, rgb, gray),
                (true, false) => row_loop::<$kernel, true, false>(rows, w, rgb, gray),
                (true, true) => row_loop::<$kernel, true, true>(rows, w, rgb, gray),
            }
        };
    }
    match method {
        DemosaicMethod::Bilinear => go!(Bilinear),
        DemosaicMethod::Mhc => go!(Mhc),
    }
}

/// Interpolation at the two kinds of site of a row whose non-green colour is "C" (the other colour
/// is "D"). Both return `(c, g, d)` at padded index `i`.
trait Kernel {
    fn at_colour(r: &Rows<'_>, i: usize) -> (i32, i32, i32);
    fn at_green(r: &Rows<'_>, i: usize) -> (i32, i32, i32);
}

struct Bilinear;

impl Kernel for Bilinear {
    #[inline(always)]
    fn at_colour(r: &Rows<'_>, i: usize) -> (i32, i32, i32) {
        let z = r.z;
        let c = z[i] as i32;
        let g = (r.m1[i] as i32 + r.p1[i] as i32 + z[i - 1] as i32 + z[i + 1] as i32 + 2) >> 2;
        let d =
            (r.m1[i - 1] as i32 + r.m1[i + 1] as i32 + r.p1[i - 1] as i32 + r.p1[i + 1] as i32 + 2)
                >> 2;
        (c, g, d)
    }

    #[inline(always)]
    fn at_green(r: &Rows<'_>, i: usize) -> (i32, i32, i32) {
        let z = r.z;
        let g = z[i] as i32;
        let c = (z[i - 1] as i32 + z[i + 1] as i32 + 1) >> 1;
        let d = (r.m1[i] as i32 + r.p1[i] as i32 + 1) >> 1;
        (c, g, d)
    }
}

struct Mhc;

impl Kernel for Mhc {
    /// G at a colour site: `[4 | 2 x4 cross | -1 x4 at distance 2] / 8`; the other colour:
    /// `[6 | 2 x4 diagonal | -3/2 x4 at distance 2] / 8`, both as published (kept in sixteenths
    /// for the half-integer taps).
    #[inline(always)]
    fn at_colour(r: &Rows<'_>, i: usize) -> (i32, i32, i32) {
        let z = r.z;
        let c = z[i] as i32;
        let cross = r.m1[i] as i32 + r.p1[i] as i32 + z[i - 1] as i32 + z[i + 1] as i32;
        let far = r.m2[i] as i32 + r.p2[i] as i32 + z[i - 2] as i32 + z[i + 2] as i32;
        let diag =
            r.m1[i - 1] as i32 + r.m1[i + 1] as i32 + r.p1[i - 1] as i32 + r.p1[i + 1] as i32;
        let g = (4 * c + 2 * cross - far + 4) >> 3;
        let d = (12 * c + 4 * diag - 3 * far + 8) >> 4;
        (c, g, d)
    }

    /// At a green site, the colour to the left and right: `[5 | 4 x2 horizontal | -1 x2 at
    /// horizontal distance 2 | -1 x4 diagonal | 1/2 x2 at vertical distance 2] / 8`; the colour
    /// above and below uses the transposed kernel.
    #[inline(always)]
    fn at_green(r: &Rows<'_>, i: usize) -> (i32, i32, i32) {
        let z = r.z;
        let g = z[i] as i32;
        let horiz = z[i - 1] as i32 + z[i + 1] as i32;
        let vert = r.m1[i] as i32 + r.p1[i] as i32;
        let far_h = z[i - 2] as i32 + z[i + 2] as i32;
        let far_v = r.m2[i] as i32 + r.p2[i] as i32;
        let diag =
            r.m1[i - 1] as i32 + r.m1[i + 1] as i32 + r.p1[i - 1] as i32 + r.p1[i + 1] as i32;
        let common = 10 * g - 2 * diag + 8;
        let c = (common + 8 * horiz - 2 * far_h + far_v) >> 4;
        let d = (common + 8 * vert - 2 * far_v + far_h) >> 4;
        (c, g, d)
    }
}

#[inline(always)]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// Mean of R, G, B rounded to nearest (`(r + g + b + 1) / 3`; a third never ties).
#[inline(always)]
pub(crate) fn gray_of(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 + g as u32 + b as u32 + 1) / 3) as u8
}

/// Writes pixel `x` of the row from its `(c, g, d)` interpolation.
#[inline(always)]
fn put<const C_IS_RED: bool>(
    rgb: &mut Option<&mut [u8]>,
    gray: &mut Option<&mut [u8]>,
    x: usize,
    (c, g, d): (i32, i32, i32),
) {
    let (c, g, d) = (clamp_u8(c), clamp_u8(g), clamp_u8(d));
    let (r, b) = if C_IS_RED { (c, d) } else { (d, c) };
    if let Some(rgb) = rgb.as_deref_mut() {
        let px = &mut rgb[3 * x..3 * x + 3];
        px[0] = r;
        px[1] = g;
        px[2] = b;
    }
    if let Some(gray) = gray.as_deref_mut() {
        gray[x] = gray_of(r, g, b);
    }
}

/// One output row: pairs of (colour, green) or (green, colour) sites, then the odd last pixel.
fn row_loop<K: Kernel, const G_FIRST: bool, const C_IS_RED: bool>(
    rows: &Rows<'_>,
    w: usize,
    mut rgb: Option<&mut [u8]>,
    mut gray: Option<&mut [u8]>,
) {
    let at_even = |i: usize| {
        if G_FIRST {
            K::at_green(rows, i)
        } else {
            K::at_colour(rows, i)
        }
    };
    let at_odd = |i: usize| {
        if G_FIRST {
            K::at_colour(rows, i)
        } else {
            K::at_green(rows, i)
        }
    };
    let pairs = w / 2;
    for k in 0..pairs {
        let x = 2 * k;
        put::<C_IS_RED>(&mut rgb, &mut gray, x, at_even(x + PAD));
        put::<C_IS_RED>(&mut rgb, &mut gray, x + 1, at_odd(x + 1 + PAD));
    }
    if w % 2 == 1 {
        let x = w - 1;
        put::<C_IS_RED>(&mut rgb, &mut gray, x, at_even(x + PAD));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imaging::testutil::*;

    /// Straightforward bilinear: for each channel a pixel lacks, the rounded mean of the 3x3
    /// neighbours (mirrored offsets, duplicates counted) that carry that channel.
    fn naive_bilinear(raw: &[u8], w: usize, h: usize, p: BayerPattern) -> Vec<u8> {
        let mut out = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let own = reference_channel(p, x, y);
                for ch in 0..3 {
                    let v = if ch == own {
                        raw[y * w + x] as u32
                    } else {
                        let (mut sum, mut n) = (0u32, 0u32);
                        for dy in -1isize..=1 {
                            for dx in -1isize..=1 {
                                let sx = reflect(x as isize + dx, w);
                                let sy = reflect(y as isize + dy, h);
                                if (dx, dy) != (0, 0) && reference_channel(p, sx, sy) == ch {
                                    sum += raw[sy * w + sx] as u32;
                                    n += 1;
                                }
                            }
                        }
                        (sum + n / 2) / n
                    };
                    out[3 * (y * w + x) + ch] = v as u8;
                }
            }
        }
        out
    }

    /// The published MHC kernels, in sixteenths, indexed [dy + 2][dx + 2].
    const G_AT_RB: [[i32; 5]; 5] = [
        [0, 0, -2, 0, 0],
        [0, 0, 4, 0, 0],
        [-2, 4, 8, 4, -2],
        [0, 0, 4, 0, 0],
        [0, 0, -2, 0, 0],
    ];
    const ROW_NEIGHBOURS_AT_G: [[i32; 5]; 5] = [
        [0, 0, 1, 0, 0],
        [0, -2, 0, -2, 0],
        [-2, 8, 10, 8, -2],
        [0, -2, 0, -2, 0],
        [0, 0, 1, 0, 0],
    ];
    const COL_NEIGHBOURS_AT_G: [[i32; 5]; 5] = [
        [0, 0, -2, 0, 0],
        [0, -2, 8, -2, 0],
        [1, 0, 10, 0, 1],
        [0, -2, 8, -2, 0],
        [0, 0, -2, 0, 0],
    ];
    const RB_AT_BR: [[i32; 5]; 5] = [
        [0, 0, -3, 0, 0],
        [0, 4, 0, 4, 0],
        [-3, 0, 12, 0, -3],
        [0, 4, 0, 4, 0],
        [0, 0, -3, 0, 0],
    ];

    fn naive_mhc(raw: &[u8], w: usize, h: usize, p: BayerPattern) -> Vec<u8> {
        let mut out = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let own = reference_channel(p, x, y);
                let apply = |k: &[[i32; 5]; 5]| {
                    let mut s = 0;
                    for (dy, krow) in k.iter().enumerate() {
                        for (dx, &kv) in krow.iter().enumerate() {
                            let sx = reflect(x as isize + dx as isize - 2, w);
                            let sy = reflect(y as isize + dy as isize - 2, h);
                            s += kv * raw[sy * w + sx] as i32;
                        }
                    }
                    ((s + 8) >> 4).clamp(0, 255) as u8
                };
                // Colour of the horizontal neighbours (meaningful at green sites).
                let horiz = reference_channel(p, x + 1, y);
                for ch in 0..3 {
                    let v = if ch == own {
                        raw[y * w + x]
                    } else if ch == 1 {
                        apply(&G_AT_RB)
                    } else if own != 1 {
                        apply(&RB_AT_BR)
                    } else if ch == horiz {
                        apply(&ROW_NEIGHBOURS_AT_G)
                    } else {
                        apply(&COL_NEIGHBOURS_AT_G)
                    };
                    out[3 * (y * w + x) + ch] = v;
                }
            }
        }
        out
    }

    fn run(method: DemosaicMethod, raw: &[u8], w: usize, h: usize, p: BayerPattern) -> Vec<u8> {
        let mut out = vec![0u8; 3 * w * h];
        demosaic(raw, w as u32, h as u32, p, method, &mut out).unwrap();
        out
    }

    /// Counts pixels whose mirrored 5x5 truth neighbourhood is flat but whose colour differs.
    fn flat_mismatches(truth: &[u8], got: &[u8], w: usize, h: usize) -> (usize, usize) {
        let (mut checked, mut bad) = (0, 0);
        for y in 0..h {
            for x in 0..w {
                let centre = &truth[3 * (y * w + x)..][..3];
                let flat = (-2isize..=2).all(|dy| {
                    (-2isize..=2).all(|dx| {
                        let (sx, sy) = (reflect(x as isize + dx, w), reflect(y as isize + dy, h));
                        &truth[3 * (sy * w + sx)..][..3] == centre
                    })
                });
                if flat {
                    checked += 1;
                    if &got[3 * (y * w + x)..][..3] != centre {
                        bad += 1;
                    }
                }
            }
        }
        (checked, bad)
    }

    #[test]
    fn flat_colour_blocks_come_back_exactly_for_all_patterns() {
        let (w, h) = (83, 61);
        let truth = colour_blocks(w, h, 12);
        for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
            for p in BayerPattern::ALL {
                let raw = mosaic(&truth, w, h, p);
                let got = run(method, &raw, w, h, p);
                let (checked, bad) = flat_mismatches(&truth, &got, w, h);
                assert!(
                    checked > w * h / 3,
                    "{method} {p:?}: only {checked} flat pixels"
                );
                assert_eq!(
                    bad, 0,
                    "{method} {p:?}: {bad} of {checked} flat pixels wrong"
                );
            }
        }
    }

    #[test]
    fn a_swapped_pattern_fails_the_colour_check() {
        let (w, h) = (60, 48);
        let truth = colour_blocks(w, h, 12);
        for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
            for p in BayerPattern::ALL {
                let raw = mosaic(&truth, w, h, p);
                for q in BayerPattern::ALL.into_iter().filter(|&q| q != p) {
                    let got = run(method, &raw, w, h, q);
                    let (checked, bad) = flat_mismatches(&truth, &got, w, h);
                    assert!(
                        bad > checked / 2,
                        "{method}: mosaic {p:?} read as {q:?} passed ({bad} of {checked} wrong)"
                    );
                }
            }
        }
    }

    #[test]
    fn bilinear_matches_the_naive_reference_pixel_for_pixel() {
        for (w, h, seed) in [(64, 48, 1), (37, 23, 2), (2, 2, 3), (3, 5, 4), (2, 7, 5)] {
            let raw = random_bytes(w * h, seed);
            for p in BayerPattern::ALL {
                let got = run(DemosaicMethod::Bilinear, &raw, w, h, p);
                assert_eq!(got, naive_bilinear(&raw, w, h, p), "{w}x{h} {p:?}");
            }
        }
    }

    #[test]
    fn mhc_matches_the_published_kernels_pixel_for_pixel() {
        for (w, h, seed) in [
            (64, 48, 11),
            (37, 23, 12),
            (2, 2, 13),
            (5, 3, 14),
            (4, 9, 15),
        ] {
            let raw = random_bytes(w * h, seed);
            for p in BayerPattern::ALL {
                let got = run(DemosaicMethod::Mhc, &raw, w, h, p);
                assert_eq!(got, naive_mhc(&raw, w, h, p), "{w}x{h} {p:?}");
            }
        }
    }

    #[test]
    fn tiny_frames_do_not_panic() {
        for (w, h) in [(1, 1), (1, 4), (5, 1), (2, 1), (1, 2), (3, 3)] {
            let raw = random_bytes(w * h, 7);
            for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
                for p in BayerPattern::ALL {
                    let rgb = run(method, &raw, w, h, p);
                    // The pixel's own channel is always kept.
                    for (i, &v) in raw.iter().enumerate() {
                        let ch = reference_channel(p, i % w, i / w);
                        assert_eq!(rgb[3 * i + ch], v, "{w}x{h} {method} {p:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn mhc_is_close_to_the_truth_on_smooth_gradients() {
        let (w, h) = (96, 72);
        let mut truth = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let px = [
                    60.0 + 1.2 * fx + 0.3 * fy,
                    120.0 + 60.0 * (fx / 30.0).sin() * (fy / 40.0).cos(),
                    200.0 - 0.9 * fy - 0.4 * fx + 20.0 * (fx / 25.0 + fy / 35.0).sin(),
                ];
                for c in 0..3 {
                    truth[3 * (y * w + x) + c] = px[c].round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        for p in BayerPattern::ALL {
            let raw = mosaic(&truth, w, h, p);
            let got = run(DemosaicMethod::Mhc, &raw, w, h, p);
            let mut max_err = 0;
            for y in 2..h - 2 {
                for x in 2..w - 2 {
                    for c in 0..3 {
                        let i = 3 * (y * w + x) + c;
                        max_err = max_err.max((got[i] as i32 - truth[i] as i32).abs());
                    }
                }
            }
            assert!(max_err <= 3, "{p:?}: max interior error {max_err}");
            let db = psnr(&truth, &got, w, h, 3, 2);
            assert!(db > 42.0, "{p:?}: PSNR {db:.1} dB");
        }
    }

    #[test]
    fn mhc_beats_bilinear_on_texture() {
        let mut scenes = vec![(
            "zone plate".to_string(),
            zone_plate(256, 192, 400.0),
            256,
            192,
        )];
        if let Some((rgb, w, h)) = hopper() {
            scenes.push(("grace_hopper.jpg".to_string(), rgb, w, h));
        }
        for (name, truth, w, h) in scenes {
            for p in BayerPattern::ALL {
                let raw = mosaic(&truth, w, h, p);
                let bil = psnr(
                    &truth,
                    &run(DemosaicMethod::Bilinear, &raw, w, h, p),
                    w,
                    h,
                    3,
                    2,
                );
                let mhc = psnr(&truth, &run(DemosaicMethod::Mhc, &raw, w, h, p), w, h, 3, 2);
                println!("{name} {p:?}: bilinear {bil:.2} dB, MHC {mhc:.2} dB");
                assert!(
                    mhc > bil + 1.0,
                    "{name} {p:?}: MHC {mhc:.2} dB vs bilinear {bil:.2} dB"
                );
            }
        }
    }

    #[test]
    fn fused_gray_equals_the_mean_of_the_rgb_output() {
        let (w, h) = (45, 31);
        let raw = random_bytes(w * h, 21);
        for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
            let mut d = Demosaicer::new(method);
            for p in BayerPattern::ALL {
                let (mut rgb, mut gray, mut gray_only) =
                    (vec![0; 3 * w * h], vec![0; w * h], vec![0; w * h]);
                d.demosaic_rgb_gray(&raw, w as u32, h as u32, p, &mut rgb, &mut gray)
                    .unwrap();
                d.demosaic_gray(&raw, w as u32, h as u32, p, &mut gray_only)
                    .unwrap();
                assert_eq!(rgb, run(method, &raw, w, h, p));
                let expect: Vec<u8> = rgb
                    .chunks_exact(3)
                    .map(|c| ((c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0).round() as u8)
                    .collect();
                assert_eq!(gray, expect, "{method} {p:?}");
                assert_eq!(gray_only, expect, "{method} {p:?}");
            }
        }
    }

    #[test]
    fn wrong_buffer_sizes_are_errors() {
        let raw = vec![0u8; 12];
        let mut out = vec![0u8; 36];
        let err = demosaic_bilinear(&raw, 4, 4, BayerPattern::Rggb, &mut out).unwrap_err();
        assert!(
            matches!(
                err,
                ImagingError::BufferLength {
                    expected: 16,
                    actual: 12,
                    ..
                }
            ),
            "{err}"
        );
        let err = demosaic_mhc(&raw, 4, 3, BayerPattern::Rggb, &mut out[..30]).unwrap_err();
        assert!(err.to_string().contains("destination"), "{err}");
        let err = demosaic_mhc(&[], 0, 3, BayerPattern::Rggb, &mut []).unwrap_err();
        assert!(matches!(err, ImagingError::EmptyFrame { .. }), "{err}");
        assert_eq!(
            "mhc".parse::<DemosaicMethod>().unwrap(),
            DemosaicMethod::Mhc
        );
        assert!("vng".parse::<DemosaicMethod>().is_err());
    }
}
