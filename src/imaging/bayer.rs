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

/// Reusable demosaicing state: the method and a few kilobytes of row scratch (the ring of padded
/// rows and the per-row kernel outputs), so a frame loop allocates nothing after its first frame.
#[derive(Debug, Clone, Default)]
pub struct Demosaicer {
    method: DemosaicMethod,
    scratch: Scratch,
    /// Skips the AVX2 build of the pass, so tests cover the baseline build on any machine.
    baseline_only: bool,
}

/// Row buffers of one pass. Ring rows are stored split into even and odd padded samples, so the
/// kernels read every neighbour at unit stride (pixel pairs `k` = x `2k` and `2k + 1`), which lets
/// the compiler vectorise them; the final interleave into packed RGB is written by hand
/// ([`pack_rgb_ssse3`]) in the AVX2 build and byte by byte in the baseline one.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Pixel pairs per row, `ceil(w / 2)`; an odd last pixel gets a phantom partner never written.
    pairs: usize,
    /// `RING` rows of `pairs + 2` even-index padded samples.
    even: Vec<u8>,
    /// `RING` rows of `pairs + 2` odd-index padded samples.
    odd: Vec<u8>,
    /// One padded row before splitting, `2 * pairs + 4`.
    line: Vec<u8>,
    /// Kernel outputs of the current row, `pairs` each: R, G, B of even then odd pixels, then the
    /// gray of even and odd pixels.
    out: Vec<u8>,
}

impl Demosaicer {
    pub fn new(method: DemosaicMethod) -> Self {
        Demosaicer {
            method,
            scratch: Scratch::default(),
            baseline_only: false,
        }
    }

    pub fn method(&self) -> DemosaicMethod {
        self.method
    }

    #[cfg(test)]
    pub(crate) fn baseline_only(mut self) -> Self {
        self.baseline_only = true;
        self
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
        let s = &mut self.scratch;
        let pairs = w.div_ceil(2);
        let half = pairs + 2;
        s.pairs = pairs;
        s.even.resize(RING * half, 0);
        s.odd.resize(RING * half, 0);
        s.line.resize(2 * half, 0);
        s.out.resize(8 * pairs, 0);
        let pass = Pass {
            method: self.method,
            raw,
            w,
            h,
            pattern,
        };
        #[cfg(target_arch = "x86_64")]
        if !self.baseline_only && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has just been checked to support AVX2.
            unsafe { pass_avx2(&pass, &mut self.scratch, rgb, gray, &mut prepare) };
            return Ok(());
        }
        run_pass::<false, F>(&pass, &mut self.scratch, rgb, gray, &mut prepare);
        Ok(())
    }
}

/// What one demosaicing pass works on.
struct Pass<'a> {
    method: DemosaicMethod,
    raw: &'a [u8],
    w: usize,
    h: usize,
    pattern: BayerPattern,
}

/// The pass compiled for AVX2: the same code, which the compiler vectorises 32 bytes wide (the
/// kernels, the even/odd split, the flat field), with the RGB interleave by SSSE3 byte shuffles
/// (SSE2, the baseline, has none).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pass_avx2<F: FnMut(usize, &[u8], &mut [u8])>(
    pass: &Pass<'_>,
    s: &mut Scratch,
    rgb: Option<&mut [u8]>,
    gray: Option<&mut [u8]>,
    prepare: &mut F,
) {
    run_pass::<true, F>(pass, s, rgb, gray, prepare)
}

/// Ring slot of virtual row `v` (rows `y - 2 ..= y + 2` occupy distinct slots).
#[inline(always)]
fn slot(v: isize) -> usize {
    (v + 2).rem_euclid(RING as isize) as usize
}

/// Prepares raw row `mirror(v)` into its ring slot: corrected, mirror-padded, split even/odd.
/// A plain function rather than a closure so it inlines into the AVX2 build.
#[inline(always)]
fn fill_ring_row<F: FnMut(usize, &[u8], &mut [u8])>(
    s: &mut Scratch,
    v: isize,
    raw: &[u8],
    w: usize,
    h: usize,
    prepare: &mut F,
) {
    let half = s.pairs + 2;
    let src_y = mirror(v, h);
    let line = &mut s.line[..2 * half];
    prepare(src_y, &raw[src_y * w..][..w], &mut line[PAD..PAD + w]);
    for x in (-(PAD as isize)..0).chain(w as isize..(2 * half - PAD) as isize) {
        line[(x + PAD as isize) as usize] = line[mirror(x, w) + PAD];
    }
    let even = &mut s.even[slot(v) * half..][..half];
    let odd = &mut s.odd[slot(v) * half..][..half];
    for ((e, o), two) in even
        .iter_mut()
        .zip(odd.iter_mut())
        .zip(line.chunks_exact(2))
    {
        *e = two[0];
        *o = two[1];
    }
}

/// The row loop of a pass (buffers already checked and sized). `AVX2`: the pass runs inside
/// [`pass_avx2`], so the CPU has AVX2 and the SSSE3 interleave may be used.
#[inline(always)]
fn run_pass<const AVX2: bool, F: FnMut(usize, &[u8], &mut [u8])>(
    pass: &Pass<'_>,
    s: &mut Scratch,
    rgb: Option<&mut [u8]>,
    gray: Option<&mut [u8]>,
    prepare: &mut F,
) {
    let Pass {
        raw, w, h, pattern, ..
    } = *pass;
    let pairs = s.pairs;
    let half = pairs + 2;
    for v in -2..=2 {
        fill_ring_row(s, v, raw, w, h, prepare);
    }

    let (mut rgb, mut gray) = (rgb, gray);
    for y in 0..h {
        if y > 0 {
            fill_ring_row(s, y as isize + 2, raw, w, h, prepare);
        }
        let plane = |dy: isize| Plane {
            e: &s.even[slot(y as isize + dy) * half..][..half],
            o: &s.odd[slot(y as isize + dy) * half..][..half],
        };
        let rows = Rows {
            m2: plane(-2),
            m1: plane(-1),
            z: plane(0),
            p1: plane(1),
            p2: plane(2),
        };
        let sites = pattern.sites();
        let (first, second) = (sites[2 * (y & 1)], sites[2 * (y & 1) + 1]);
        let g_first = first == BayerChannel::Green;
        let colour = if g_first { second } else { first };
        let c_is_red = colour == BayerChannel::Red;
        let rgb_row = rgb.as_deref_mut().map(|o| &mut o[3 * w * y..][..3 * w]);
        let gray_row = gray.as_deref_mut().map(|o| &mut o[w * y..][..w]);
        let mode = (rgb_row.is_some(), gray_row.is_some());
        let outs = Outputs::split(&mut s.out, pairs);
        dispatch_row(pass.method, g_first, c_is_red, mode, &rows, pairs, outs);
        let outs = Outputs::split(&mut s.out, pairs);
        if let Some(rgb_row) = rgb_row {
            pack_rgb::<AVX2>(&outs, rgb_row);
        }
        if let Some(gray_row) = gray_row {
            pack_gray(&outs, gray_row);
        }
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

/// Even- and odd-index samples of one padded ring row; padded index `i = x + PAD`.
struct Plane<'a> {
    e: &'a [u8],
    o: &'a [u8],
}

/// The five ring rows around the output row.
struct Rows<'a> {
    m2: Plane<'a>,
    m1: Plane<'a>,
    z: Plane<'a>,
    p1: Plane<'a>,
    p2: Plane<'a>,
}

/// Per-pair kernel outputs of one row (each `pairs` long).
struct Outputs<'a> {
    r0: &'a mut [u8],
    g0: &'a mut [u8],
    b0: &'a mut [u8],
    r1: &'a mut [u8],
    g1: &'a mut [u8],
    b1: &'a mut [u8],
    y0: &'a mut [u8],
    y1: &'a mut [u8],
}

impl<'a> Outputs<'a> {
    fn split(buf: &'a mut [u8], n: usize) -> Self {
        let (r0, rest) = buf.split_at_mut(n);
        let (g0, rest) = rest.split_at_mut(n);
        let (b0, rest) = rest.split_at_mut(n);
        let (r1, rest) = rest.split_at_mut(n);
        let (g1, rest) = rest.split_at_mut(n);
        let (b1, rest) = rest.split_at_mut(n);
        let (y0, rest) = rest.split_at_mut(n);
        let y1 = &mut rest[..n];
        Outputs {
            r0,
            g0,
            b0,
            r1,
            g1,
            b1,
            y0,
            y1,
        }
    }
}

/// Interleaves the per-pair R, G, B outputs into a packed RGB8 row. `AVX2`: the CPU has AVX2
/// (so SSSE3), and whole blocks of 32 pixels go through [`pack_rgb_ssse3`]; the rest (and every
/// pixel in the baseline build) byte by byte. Byte stores, not a 6-byte array copied in: the
/// array was stored byte-wise and read back as 4 + 2 bytes, a store-forwarding stall on every
/// pixel pair that made this loop 3/4 of the whole demosaicing pass.
#[inline(always)]
fn pack_rgb<const AVX2: bool>(o: &Outputs<'_>, row: &mut [u8]) {
    let full = row.len() / 6;
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if AVX2 {
        // SAFETY: `AVX2` is only set in `pass_avx2`, entered after the CPU was checked for AVX2,
        // which implies SSSE3; the output slices hold `pairs >= full` values.
        done = unsafe { pack_rgb_ssse3(o, &mut row[..6 * full]) };
    }
    let (head, tail) = row.split_at_mut(6 * full);
    let rest = done..full;
    for ((((((px, &r0), &g0), &b0), &r1), &g1), &b1) in head[6 * done..]
        .chunks_exact_mut(6)
        .zip(&o.r0[rest.clone()])
        .zip(&o.g0[rest.clone()])
        .zip(&o.b0[rest.clone()])
        .zip(&o.r1[rest.clone()])
        .zip(&o.g1[rest.clone()])
        .zip(&o.b1[rest])
    {
        px[0] = r0;
        px[1] = g0;
        px[2] = b0;
        px[3] = r1;
        px[4] = g1;
        px[5] = b1;
    }
    if let [r, g, b] = tail {
        (*r, *g, *b) = (o.r0[full], o.g0[full], o.b0[full]);
    }
}

/// `pshufb` masks that spread 16 pixels of planar R, G and B into 48 packed bytes:
/// `[block][channel]`, block `j` being output bytes `16 j .. 16 j + 16`; -128 zeroes a byte.
const RGB_SPREAD: [[[i8; 16]; 3]; 3] = {
    let mut m = [[[-128i8; 16]; 3]; 3];
    let mut q = 0;
    while q < 48 {
        m[q / 16][q % 3][q % 16] = (q / 3) as i8;
        q += 1;
    }
    m
};

/// The interleave of [`pack_rgb`] 32 pixels (16 pairs) a step: even and odd samples of each
/// channel are unpacked into pixel order, then spread into packed RGB with byte shuffles.
/// Returns the pairs written (a multiple of 16; `row.len()` is 6 a pair).
///
/// # Safety
/// The CPU must have SSSE3; every slice of `o` holds at least `row.len() / 6` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "ssse3")]
unsafe fn pack_rgb_ssse3(o: &Outputs<'_>, row: &mut [u8]) -> usize {
    use std::arch::x86_64::*;
    let blocks = row.len() / 6 / 16;
    let mask = |j: usize, c: usize| _mm_loadu_si128(RGB_SPREAD[j][c].as_ptr() as *const __m128i);
    let m = [
        [mask(0, 0), mask(0, 1), mask(0, 2)],
        [mask(1, 0), mask(1, 1), mask(1, 2)],
        [mask(2, 0), mask(2, 1), mask(2, 2)],
    ];
    let out = row.as_mut_ptr();
    for b in 0..blocks {
        let k = 16 * b;
        let ld = |s: &[u8]| {
            debug_assert!(s.len() >= k + 16);
            _mm_loadu_si128(s.as_ptr().add(k) as *const __m128i)
        };
        let (r0, r1) = (ld(o.r0), ld(o.r1));
        let (g0, g1) = (ld(o.g0), ld(o.g1));
        let (b0, b1) = (ld(o.b0), ld(o.b1));
        let halves = [
            (
                _mm_unpacklo_epi8(r0, r1),
                _mm_unpacklo_epi8(g0, g1),
                _mm_unpacklo_epi8(b0, b1),
            ),
            (
                _mm_unpackhi_epi8(r0, r1),
                _mm_unpackhi_epi8(g0, g1),
                _mm_unpackhi_epi8(b0, b1),
            ),
        ];
        for (h, &(r, g, bl)) in halves.iter().enumerate() {
            let dst = out.add(96 * b + 48 * h);
            for (j, mj) in m.iter().enumerate() {
                let v = _mm_or_si128(
                    _mm_or_si128(_mm_shuffle_epi8(r, mj[0]), _mm_shuffle_epi8(g, mj[1])),
                    _mm_shuffle_epi8(bl, mj[2]),
                );
                _mm_storeu_si128(dst.add(16 * j) as *mut __m128i, v);
            }
        }
    }
    16 * blocks
}

/// Interleaves the per-pair gray outputs into a gray row.
#[inline(always)]
fn pack_gray(o: &Outputs<'_>, row: &mut [u8]) {
    let full = row.len() / 2;
    let (head, tail) = row.split_at_mut(2 * full);
    for ((px, &a), &b) in head.chunks_exact_mut(2).zip(o.y0.iter()).zip(o.y1.iter()) {
        px[0] = a;
        px[1] = b;
    }
    if let Some(last) = tail.first_mut() {
        *last = o.y0[full];
    }
}

/// Picks the monomorphised row loop, so the per-pixel code holds no run-time choices.
#[inline(always)]
fn dispatch_row(
    method: DemosaicMethod,
    g_first: bool,
    c_is_red: bool,
    (want_rgb, want_gray): (bool, bool),
    rows: &Rows<'_>,
    pairs: usize,
    out: Outputs<'_>,
) {
    macro_rules! modes {
        ($k:ty, $g:literal, $c:literal) => {
            match (want_rgb, want_gray) {
                (true, true) => row_loop::<$k, $g, $c, true, true>(rows, pairs, out),
                (true, false) => row_loop::<$k, $g, $c, true, false>(rows, pairs, out),
                (false, _) => row_loop::<$k, $g, $c, false, true>(rows, pairs, out),
            }
        };
    }
    macro_rules! go {
        ($k:ty) => {
            match (g_first, c_is_red) {
                (false, false) => modes!($k, false, false),
                (false, true) => modes!($k, false, true),
                (true, false) => modes!($k, true, false),
                (true, true) => modes!($k, true, true),
            }
        };
    }
    match method {
        DemosaicMethod::Bilinear => go!(Bilinear),
        DemosaicMethod::Mhc => go!(Mhc),
    }
}

/// The 5x5 neighbourhood of one site (only the taps the kernels use), as 16-bit values.
struct Nb {
    c: i16,
    l1: i16,
    r1: i16,
    l2: i16,
    r2: i16,
    u1: i16,
    d1: i16,
    u2: i16,
    d2: i16,
    ul: i16,
    ur: i16,
    dl: i16,
    dr: i16,
}

/// Interpolation at the two kinds of site of a row whose non-green colour is "C" (the other colour
/// is "D"). Both return `(c, g, d)`, clamped to 0..=255.
trait Kernel {
    fn at_colour(n: &Nb) -> (i16, i16, i16);
    fn at_green(n: &Nb) -> (i16, i16, i16);
}

struct Bilinear;

impl Kernel for Bilinear {
    #[inline(always)]
    fn at_colour(n: &Nb) -> (i16, i16, i16) {
        let g = (n.u1 + n.d1 + n.l1 + n.r1 + 2) >> 2;
        let d = (n.ul + n.ur + n.dl + n.dr + 2) >> 2;
        (n.c, g, d)
    }

    #[inline(always)]
    fn at_green(n: &Nb) -> (i16, i16, i16) {
        let c = (n.l1 + n.r1 + 1) >> 1;
        let d = (n.u1 + n.d1 + 1) >> 1;
        (c, n.c, d)
    }
}

struct Mhc;

impl Kernel for Mhc {
    /// G at a colour site: `[4 | 2 x4 cross | -1 x4 at distance 2] / 8`; the other colour:
    /// `[6 | 2 x4 diagonal | -3/2 x4 at distance 2] / 8`, both as published (kept in sixteenths
    /// for the half-integer taps). Sums stay within +-7200, so 16 bits suffice.
    #[inline(always)]
    fn at_colour(n: &Nb) -> (i16, i16, i16) {
        let cross = n.u1 + n.d1 + n.l1 + n.r1;
        let far = n.u2 + n.d2 + n.l2 + n.r2;
        let diag = n.ul + n.ur + n.dl + n.dr;
        let g = (4 * n.c + 2 * cross - far + 4) >> 3;
        let d = (12 * n.c + 4 * diag - 3 * far + 8) >> 4;
        (n.c, clamp8(g), clamp8(d))
    }

    /// At a green site, the colour to the left and right: `[5 | 4 x2 horizontal | -1 x2 at
    /// horizontal distance 2 | -1 x4 diagonal | 1/2 x2 at vertical distance 2] / 8`; the colour
    /// above and below uses the transposed kernel.
    #[inline(always)]
    fn at_green(n: &Nb) -> (i16, i16, i16) {
        let horiz = n.l1 + n.r1;
        let vert = n.u1 + n.d1;
        let far_h = n.l2 + n.r2;
        let far_v = n.u2 + n.d2;
        let diag = n.ul + n.ur + n.dl + n.dr;
        let common = 10 * n.c - 2 * diag + 8;
        let c = (common + 8 * horiz - 2 * far_h + far_v) >> 4;
        let d = (common + 8 * vert - 2 * far_v + far_h) >> 4;
        (clamp8(c), n.c, clamp8(d))
    }
}

#[inline(always)]
fn clamp8(v: i16) -> i16 {
    v.clamp(0, 255)
}

/// Mean of R, G, B rounded to nearest (`(r + g + b + 1) / 3`; a third never ties).
#[inline(always)]
pub(crate) fn gray_of(r: u8, g: u8, b: u8) -> u8 {
    gray16(r as u16 + g as u16 + b as u16)
}

/// `(s + 1) / 3` for sums `s <= 765`, as a multiply-high (exact in that range, checked by a test),
/// which vectorises where a division does not.
#[inline(always)]
fn gray16(s: u16) -> u8 {
    (((s + 1) as u32 * 21846) >> 16) as u8
}

/// One output row: kernel outputs for every pixel pair, at unit stride.
#[inline(always)]
fn row_loop<
    K: Kernel,
    const G_FIRST: bool,
    const C_IS_RED: bool,
    const RGB: bool,
    const GRAY: bool,
>(
    rows: &Rows<'_>,
    pairs: usize,
    out: Outputs<'_>,
) {
    let n = pairs;
    fn at<'a>(p: &Plane<'a>, n: usize) -> (&'a [u8], &'a [u8]) {
        (&p.e[..n + 2], &p.o[..n + 2])
    }
    let (m2e, m2o) = at(&rows.m2, n);
    let (m1e, m1o) = at(&rows.m1, n);
    let (ze, zo) = at(&rows.z, n);
    let (p1e, p1o) = at(&rows.p1, n);
    let (p2e, p2o) = at(&rows.p2, n);
    let Outputs {
        r0,
        g0,
        b0,
        r1,
        g1,
        b1,
        y0,
        y1,
    } = out;
    let (r0, g0, b0) = (&mut r0[..n], &mut g0[..n], &mut b0[..n]);
    let (r1, g1, b1) = (&mut r1[..n], &mut g1[..n], &mut b1[..n]);
    let (y0, y1) = (&mut y0[..n], &mut y1[..n]);
    let v = |s: &[u8], i: usize| s[i] as i16;
    for k in 0..n {
        // Pixel 2k sits at even padded index 2k + 2, pixel 2k + 1 at odd index 2k + 3.
        let even = Nb {
            c: v(ze, k + 1),
            l1: v(zo, k),
            r1: v(zo, k + 1),
            l2: v(ze, k),
            r2: v(ze, k + 2),
            u1: v(m1e, k + 1),
            d1: v(p1e, k + 1),
            u2: v(m2e, k + 1),
            d2: v(p2e, k + 1),
            ul: v(m1o, k),
            ur: v(m1o, k + 1),
            dl: v(p1o, k),
            dr: v(p1o, k + 1),
        };
        let odd = Nb {
            c: v(zo, k + 1),
            l1: v(ze, k + 1),
            r1: v(ze, k + 2),
            l2: v(zo, k),
            r2: v(zo, k + 2),
            u1: v(m1o, k + 1),
            d1: v(p1o, k + 1),
            u2: v(m2o, k + 1),
            d2: v(p2o, k + 1),
            ul: v(m1e, k + 1),
            ur: v(m1e, k + 2),
            dl: v(p1e, k + 1),
            dr: v(p1e, k + 2),
        };
        let (c0, gg0, d0) = if G_FIRST {
            K::at_green(&even)
        } else {
            K::at_colour(&even)
        };
        let (c1, gg1, d1) = if G_FIRST {
            K::at_colour(&odd)
        } else {
            K::at_green(&odd)
        };
        let (rr0, bb0, rr1, bb1) = if C_IS_RED {
            (c0, d0, c1, d1)
        } else {
            (d0, c0, d1, c1)
        };
        if RGB {
            r0[k] = rr0 as u8;
            g0[k] = gg0 as u8;
            b0[k] = bb0 as u8;
            r1[k] = rr1 as u8;
            g1[k] = gg1 as u8;
            b1[k] = bb1 as u8;
        }
        if GRAY {
            y0[k] = gray16((rr0 + gg0 + bb0) as u16);
            y1[k] = gray16((rr1 + gg1 + bb1) as u16);
        }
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
        let (rgb, w, h) = hopper();
        scenes.push(("grace_hopper.jpg".to_string(), rgb, w, h));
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
    fn baseline_and_avx2_builds_agree() {
        // 70 wide: two 32-pixel blocks of the SSSE3 interleave, three pairs after them.
        for (w, h) in [(64usize, 48usize), (70, 9), (37, 23), (3, 2)] {
            let raw = random_bytes(w * h, 31);
            for method in [DemosaicMethod::Bilinear, DemosaicMethod::Mhc] {
                let mut base = Demosaicer::new(method).baseline_only();
                for p in BayerPattern::ALL {
                    let (mut rgb, mut gray) = (vec![0; 3 * w * h], vec![0; w * h]);
                    base.demosaic_rgb_gray(&raw, w as u32, h as u32, p, &mut rgb, &mut gray)
                        .unwrap();
                    let reference = match method {
                        DemosaicMethod::Bilinear => naive_bilinear(&raw, w, h, p),
                        DemosaicMethod::Mhc => naive_mhc(&raw, w, h, p),
                    };
                    assert_eq!(rgb, reference, "{method} {p:?} {w}x{h}");
                    assert_eq!(rgb, run(method, &raw, w, h, p));
                    let mut fast_gray = vec![0; w * h];
                    Demosaicer::new(method)
                        .demosaic_gray(&raw, w as u32, h as u32, p, &mut fast_gray)
                        .unwrap();
                    assert_eq!(gray, fast_gray);
                }
            }
        }
    }

    #[test]
    fn multiply_high_gray_is_the_rounded_mean() {
        for s in 0..=765u16 {
            assert_eq!(gray16(s) as u16, (s + 1) / 3, "sum {s}");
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
