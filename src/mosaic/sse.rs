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
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { sse_window_avx2(image, width, template, n, win, sse) };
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
