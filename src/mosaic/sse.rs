//! Exhaustive sum-of-squared-errors template search (thesis Eq. 1): the SSE of a template at every
//! integer offset of a search window, in one pass.
//!
//! Hand-written because it is the engine's hottest loop: the loop order (template pixel outermost,
//! window column innermost) lets the compiler vectorise across candidate offsets, and an AVX2
//! build of the same code is selected at run time where the CPU has it. imageproc's
//! `match_template` is about 8x slower than OpenCV's; it serves as the test oracle here.

/// Geometry of one search: the template's centre candidates span `x0..x0+wx`, `y0..y0+wy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub x0: usize,
    pub y0: usize,
    pub wx: usize,
    pub wy: usize,
}

/// Fills `sse[dy * wx + dx]` with the SSE of `template` (`n` x `n`, centred) at centre
/// `(x0 + dx, y0 + dy)` of `image`. The caller guarantees the window lies inside the image.
pub fn sse_window(
    image: &[u8],
    width: usize,
    template: &[u8],
    n: usize,
    win: Window,
    sse: &mut Vec<u32>,
) {
    sse.clear();
    sse.resize(win.wx * win.wy, 0);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            if row_kernel_fits(image.len(), width, n, win) {
                // SAFETY: the CPU supports AVX2 (checked just above) and every 16-byte row load
                // stays inside `image` (checked by `row_kernel_fits`).
                unsafe { sse_window_avx2_rows(image, width, template, n, win, sse) };
            } else {
                // SAFETY: the CPU supports AVX2 (checked just above).
                unsafe { sse_window_avx2(image, width, template, n, win, sse) };
            }
            return;
        }
    }
    sse_window_generic(image, width, template, n, win, sse);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sse_window_avx2(
    image: &[u8],
    width: usize,
    template: &[u8],
    n: usize,
    win: Window,
    sse: &mut [u32],
) {
    sse_kernel(image, width, template, n, win, sse)
}

/// Whether [`sse_window_avx2_rows`] applies: templates up to 16 wide, and the 16-byte load of
/// the last candidate's last row ends inside the image.
#[cfg(target_arch = "x86_64")]
fn row_kernel_fits(len: usize, width: usize, n: usize, win: Window) -> bool {
    let h = n / 2;
    if n == 0 || n > 16 || win.wx == 0 || win.wy == 0 || win.x0 < h || win.y0 < h {
        return false;
    }
    let last = (win.y0 + win.wy - 1 + n - 1 - h) * width + win.x0 + win.wx - 1 - h;
    last + 16 <= len
}

/// The SSE search for templates up to 16 pixels wide, vectorised along each template row: one
/// 16-lane i16 difference per row, squared and pair-summed by `pmaddwd`.
///
/// The window-column form of [`sse_kernel`] uses only 2 of 3 vector slots for the thesis'
/// 17-wide window (search radius 8) and was 40 % of a thesis-preset `brushcam mosaic` run; this
/// form does the 15x15 template at 17x17 offsets in about a quarter of the time (the `engine`
/// bench's thesis figure), with results identical to the generic kernel (tests below).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sse_window_avx2_rows(
    image: &[u8],
    width: usize,
    template: &[u8],
    n: usize,
    win: Window,
    sse: &mut [u32],
) {
    use std::arch::x86_64::*;
    let h = n / 2;
    // Template rows widened to i16, lanes past `n` zero; the image lanes past `n` are masked to
    // zero too, so they add nothing.
    let mut rows = [_mm256_setzero_si256(); 16];
    let mut lanes = [0i16; 16];
    for (j, row) in rows.iter_mut().enumerate().take(n) {
        for (i, l) in lanes.iter_mut().enumerate() {
            *l = if i < n { template[j * n + i] as i16 } else { 0 };
        }
        *row = _mm256_loadu_si256(lanes.as_ptr() as *const __m256i);
    }
    for (i, l) in lanes.iter_mut().enumerate() {
        *l = if i < n { -1 } else { 0 };
    }
    let mask = _mm256_loadu_si256(lanes.as_ptr() as *const __m256i);
    let base = image.as_ptr();
    for dy in 0..win.wy {
        let top = (win.y0 + dy - h) * width + win.x0 - h;
        for dx in 0..win.wx {
            let mut acc = _mm256_setzero_si256();
            let mut p = top + dx;
            for row in rows.iter().take(n) {
                // SAFETY: `row_kernel_fits` bounds the furthest load; every other one is before it.
                let v = _mm256_cvtepu8_epi16(_mm_loadu_si128(base.add(p) as *const __m128i));
                let d = _mm256_sub_epi16(_mm256_and_si256(v, mask), *row);
                acc = _mm256_add_epi32(acc, _mm256_madd_epi16(d, d));
                p += width;
            }
            let s4 = _mm_add_epi32(
                _mm256_castsi256_si128(acc),
                _mm256_extracti128_si256(acc, 1),
            );
            let s2 = _mm_add_epi32(s4, _mm_unpackhi_epi64(s4, s4));
            let s1 = _mm_add_epi32(s2, _mm_shuffle_epi32(s2, 0b01));
            sse[dy * win.wx + dx] = _mm_cvtsi128_si32(s1) as u32;
        }
    }
}

fn sse_window_generic(
    image: &[u8],
    width: usize,
    template: &[u8],
    n: usize,
    win: Window,
    sse: &mut [u32],
) {
    sse_kernel(image, width, template, n, win, sse)
}

#[inline(always)]
fn sse_kernel(image: &[u8], width: usize, template: &[u8], n: usize, win: Window, sse: &mut [u32]) {
    let h = n / 2;
    let wx = win.wx;
    // Widen the row segment once per row so the inner loop is pure i16/i32 arithmetic.
    let mut seg = [0i16; 256];
    for dy in 0..win.wy {
        let acc = &mut sse[dy * wx..(dy + 1) * wx];
        for j in 0..n {
            let y = win.y0 + dy + j - h;
            let start = y * width + win.x0 - h;
            let len = wx + n - 1;
            let src = &image[start..start + len];
            for (d, &s) in seg[..len].iter_mut().zip(src) {
                *d = s as i16;
            }
            let trow = &template[j * n..(j + 1) * n];
            for (i, &g) in trow.iter().enumerate() {
                let g = g as i16;
                let s = &seg[i..i + wx];
                for (a, &v) in acc.iter_mut().zip(s) {
                    let d = (v - g) as i32;
                    *a += (d * d) as u32;
                }
            }
        }
    }
}

/// Largest window width the kernel's row buffer allows for a template of side `n`.
pub const fn max_window(n: usize) -> usize {
    256 + 1 - n
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Against a direct evaluation of Eq. 1 at every offset.
    #[test]
    fn matches_direct_sse() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (w, h) = (64usize, 48usize);
        let img: Vec<u8> = (0..w * h).map(|_| rng.gen()).collect();
        let n = 7;
        let tmpl: Vec<u8> = (0..n * n).map(|_| rng.gen()).collect();
        let win = Window {
            x0: 10,
            y0: 9,
            wx: 21,
            wy: 13,
        };
        let mut sse = Vec::new();
        sse_window(&img, w, &tmpl, n, win, &mut sse);
        let mut generic = vec![0; win.wx * win.wy];
        sse_window_generic(&img, w, &tmpl, n, win, &mut generic);
        assert_eq!(sse, generic);
        for dy in 0..win.wy {
            for dx in 0..win.wx {
                let (cx, cy) = (win.x0 + dx, win.y0 + dy);
                let mut e = 0u32;
                for j in 0..n {
                    for i in 0..n {
                        let d = img[(cy + j - n / 2) * w + cx + i - n / 2] as i32
                            - tmpl[j * n + i] as i32;
                        e += (d * d) as u32;
                    }
                }
                assert_eq!(sse[dy * win.wx + dx], e);
            }
        }
    }

    /// The row-vectorised AVX2 kernel equals the generic one for every template size it takes,
    /// with extreme pixel values (the largest squared differences) and windows at the image edge.
    #[test]
    fn row_kernel_matches_generic() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let (w, h) = (61usize, 47usize);
            let mut row_cases = 0;
            for case in 0..200 {
                let img: Vec<u8> = (0..w * h)
                    .map(|_| {
                        if case % 3 == 0 {
                            255 * rng.gen_range(0..2u8)
                        } else {
                            rng.gen()
                        }
                    })
                    .collect();
                let n = 2 * rng.gen_range(0..8usize) + 1;
                let tmpl: Vec<u8> = (0..n * n).map(|_| rng.gen()).collect();
                let half = n / 2;
                let wx = rng.gen_range(1..w - 2 * half);
                let wy = rng.gen_range(1..h - 2 * half);
                let win = Window {
                    x0: half + rng.gen_range(0..=w - 2 * half - wx),
                    y0: half + rng.gen_range(0..=h - 2 * half - wy),
                    wx,
                    wy,
                };
                let mut generic = vec![0; wx * wy];
                sse_window_generic(&img, w, &tmpl, n, win, &mut generic);
                if row_kernel_fits(img.len(), w, n, win) {
                    row_cases += 1;
                    let mut rows = vec![0; wx * wy];
                    // SAFETY: AVX2 checked above, loads bounded by `row_kernel_fits`.
                    unsafe { sse_window_avx2_rows(&img, w, &tmpl, n, win, &mut rows) };
                    assert_eq!(rows, generic, "case {case}: n {n}, {win:?}");
                }
                let mut public = Vec::new();
                sse_window(&img, w, &tmpl, n, win, &mut public);
                assert_eq!(public, generic, "case {case}: n {n}, {win:?}");
            }
            // Most windows leave room for the 16-byte loads; the row kernel must be exercised.
            assert!(
                row_cases >= 100,
                "only {row_cases} cases reached the row kernel"
            );
        }
    }

    /// Against imageproc's SSE template matching (an independent implementation).
    #[test]
    fn matches_imageproc() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let (w, h) = (50u32, 40u32);
        let img = image::GrayImage::from_fn(w, h, |_, _| image::Luma([rng.gen()]));
        let n = 9u32;
        let tmpl = image::GrayImage::from_fn(n, n, |_, _| image::Luma([rng.gen()]));
        let reference = imageproc::template_matching::match_template(
            &img,
            &tmpl,
            imageproc::template_matching::MatchTemplateMethod::SumOfSquaredErrors,
        );
        // Candidate centres cover every placement fully inside the image.
        let win = Window {
            x0: 4,
            y0: 4,
            wx: (w - n + 1) as usize,
            wy: (h - n + 1) as usize,
        };
        let mut sse = Vec::new();
        sse_window(
            img.as_raw(),
            w as usize,
            tmpl.as_raw(),
            n as usize,
            win,
            &mut sse,
        );
        for dy in 0..win.wy {
            for dx in 0..win.wx {
                let r = reference.get_pixel(dx as u32, dy as u32)[0];
                assert!((r - sse[dy * win.wx + dx] as f32).abs() <= 1e-3 * r.max(1.0));
            }
        }
    }
}
