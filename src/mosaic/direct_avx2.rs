//! The two sample loops of a Gauss-Newton step of [`super::direct`] eight points at a time, in
//! an AVX2 + FMA build chosen at run time (the scalar loops stay the reference and the fallback).
//!
//! Why: the scalar loops (one bilinear sample, then one residual and Hessian update a point)
//! were a fifth of a whole `brushcam mosaic` run and most of its engine stage, the stage that
//! limits the pipelined run. Here the points come as columns ([`PointColumns`]); the warp, the
//! inside test and the bilinear sample are the scalar code's operations in the same order (no
//! fused multiply-add), so every sample and every inside decision is the scalar one bit for bit;
//! only the sums are added in another order (eight lanes, flushed to `f64` every 256 points as
//! the scalar code flushes), which moves the results by float noise (the tests bound it).

use std::arch::x86_64::*;

use super::direct::{PointColumns, COLUMN_LANES as LANES};
use super::pyramid::Level;

/// Vector iterations between flushes of the `f32` accumulators to `f64` (256 points, as the
/// scalar loop flushes).
const FLUSH: usize = 32;

/// Whether the CPU runs this module's code.
pub fn available() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

/// Sums of the sample pass: points inside, and the sums of the keyframe values `t` and the
/// frame samples `v` the photometric fit needs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Moments {
    pub n: usize,
    pub st: f64,
    pub si: f64,
    pub stt: f64,
    pub sti: f64,
}

/// Sums of the residual pass: the Hessian's upper triangle (00, 01, 02, 11, 12, 22), the
/// gradient, the squared residuals (all, and of the agreeing points) and the agreeing count.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sums {
    pub h: [f64; 6],
    pub b: [f64; 3],
    pub sum_r2: f64,
    pub agree_r2: f64,
    pub agreeing: u32,
}

/// The warp of a step in the scalar code's form: `x = c*px - s*py + tx`, `y = s*px + c*py + ty`
/// (`tx`, `ty` with the level's centre added).
#[derive(Debug, Clone, Copy)]
pub struct Warp {
    pub c: f32,
    pub s: f32,
    pub tx: f32,
    pub ty: f32,
}

/// A pyramid level the sample pass reads.
pub trait Gather {
    /// Samples the level at every warped point of `cols` into `values` (NaN where the point
    /// lands outside), returning the moments over the points inside.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`available`]); the level must hold `width * height`
    /// values, both sides at least 2 and `width * height` below `i32::MAX`; `values` must be
    /// as long as the columns.
    unsafe fn sample_pass(&self, cols: &PointColumns, warp: Warp, values: &mut [f32]) -> Moments;
}

impl Gather for Level<u8> {
    unsafe fn sample_pass(&self, cols: &PointColumns, warp: Warp, values: &mut [f32]) -> Moments {
        sample_u8(self, cols, warp, values)
    }
}

impl Gather for Level<f32> {
    unsafe fn sample_pass(&self, cols: &PointColumns, warp: Warp, values: &mut [f32]) -> Moments {
        sample_f32(self, cols, warp, values)
    }
}

/// The four neighbours of 8-bit samples at `idx`: one 32-bit gather at `idx` gives `a`, `b`
/// (bytes 0, 1), one at `idx + w - 2` gives `c`, `d` (bytes 2, 3); so that no gather reads
/// past the last pixel (the last inside index is `(h-2)*w + w-2`).
#[inline(always)]
unsafe fn corners_u8(data: &[u8], w: usize, idx: __m256i) -> [__m256; 4] {
    let p = data.as_ptr() as *const i32;
    let top = _mm256_i32gather_epi32::<1>(p, idx);
    let below = _mm256_add_epi32(idx, _mm256_set1_epi32(w as i32 - 2));
    let bottom = _mm256_i32gather_epi32::<1>(p, below);
    let byte = _mm256_set1_epi32(0xff);
    let a = _mm256_and_si256(top, byte);
    let b = _mm256_and_si256(_mm256_srli_epi32::<8>(top), byte);
    let c = _mm256_and_si256(_mm256_srli_epi32::<16>(bottom), byte);
    let d = _mm256_srli_epi32::<24>(bottom);
    [
        _mm256_cvtepi32_ps(a),
        _mm256_cvtepi32_ps(b),
        _mm256_cvtepi32_ps(c),
        _mm256_cvtepi32_ps(d),
    ]
}

/// The four neighbours of `f32` samples at `idx`, four gathers.
#[inline(always)]
unsafe fn corners_f32(data: &[f32], w: usize, idx: __m256i) -> [__m256; 4] {
    let p = data.as_ptr();
    let one = _mm256_set1_epi32(1);
    let down = _mm256_add_epi32(idx, _mm256_set1_epi32(w as i32));
    [
        _mm256_i32gather_ps::<4>(p, idx),
        _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(idx, one)),
        _mm256_i32gather_ps::<4>(p, down),
        _mm256_i32gather_ps::<4>(p, _mm256_add_epi32(down, one)),
    ]
}

/// Adds the eight lanes of `v` (as `f64`) to four `f64` lanes.
#[inline(always)]
unsafe fn widen_add(acc: __m256d, v: __m256) -> __m256d {
    let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(v));
    let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v));
    _mm256_add_pd(acc, _mm256_add_pd(lo, hi))
}

/// The sum of four `f64` lanes, in a fixed order.
#[inline(always)]
unsafe fn hsum_pd(v: __m256d) -> f64 {
    let mut l = [0f64; 4];
    _mm256_storeu_pd(l.as_mut_ptr(), v);
    (l[0] + l[1]) + (l[2] + l[3])
}

/// The sample pass over a level, `$corners` fetching the bilinear neighbours.
macro_rules! sample_pass {
    ($name:ident, $ty:ty, $corners:ident) => {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $name(
            level: &Level<$ty>,
            cols: &PointColumns,
            warp: Warp,
            values: &mut [f32],
        ) -> Moments {
            let (w, h) = (level.width, level.height);
            debug_assert!(w >= 2 && h >= 2 && level.data.len() >= w * h);
            debug_assert!(values.len() == cols.x.len() && cols.x.len().is_multiple_of(LANES));
            let (c, s) = (_mm256_set1_ps(warp.c), _mm256_set1_ps(warp.s));
            let (tx, ty) = (_mm256_set1_ps(warp.tx), _mm256_set1_ps(warp.ty));
            let zero = _mm256_setzero_ps();
            let (wmax, hmax) = (
                _mm256_set1_ps((w - 1) as f32),
                _mm256_set1_ps((h - 1) as f32),
            );
            let wi = _mm256_set1_epi32(w as i32);
            let nan = _mm256_set1_ps(f32::NAN);
            let (mut st, mut si, mut stt, mut sti) = (
                _mm256_setzero_pd(),
                _mm256_setzero_pd(),
                _mm256_setzero_pd(),
                _mm256_setzero_pd(),
            );
            let mut n = 0usize;
            for k in (0..cols.x.len()).step_by(LANES) {
                let px = _mm256_loadu_ps(cols.x.as_ptr().add(k));
                let py = _mm256_loadu_ps(cols.y.as_ptr().add(k));
                let t = _mm256_loadu_ps(cols.value.as_ptr().add(k));
                // The scalar warp's operations in its order (Rust never fuses them).
                let x = _mm256_add_ps(
                    _mm256_sub_ps(_mm256_mul_ps(c, px), _mm256_mul_ps(s, py)),
                    tx,
                );
                let y = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(s, px), _mm256_mul_ps(c, py)),
                    ty,
                );
                // Ordered comparisons: a padding point (NaN) is outside.
                let inside = _mm256_and_ps(
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_GE_OQ>(x, zero),
                        _mm256_cmp_ps::<_CMP_GE_OQ>(y, zero),
                    ),
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_LT_OQ>(x, wmax),
                        _mm256_cmp_ps::<_CMP_LT_OQ>(y, hmax),
                    ),
                );
                let mask = _mm256_movemask_ps(inside);
                if mask == 0 {
                    _mm256_storeu_ps(values.as_mut_ptr().add(k), nan);
                    continue;
                }
                n += mask.count_ones() as usize;
                // Outside lanes sample pixel 0, so that no gather leaves the level.
                let (xs, ys) = (_mm256_and_ps(x, inside), _mm256_and_ps(y, inside));
                let (xi, yi) = (_mm256_cvttps_epi32(xs), _mm256_cvttps_epi32(ys));
                let fx = _mm256_sub_ps(xs, _mm256_cvtepi32_ps(xi));
                let fy = _mm256_sub_ps(ys, _mm256_cvtepi32_ps(yi));
                let idx = _mm256_add_epi32(_mm256_mullo_epi32(yi, wi), xi);
                let [a, b, cc, d] = $corners(&level.data, w, idx);
                let top = _mm256_add_ps(a, _mm256_mul_ps(fx, _mm256_sub_ps(b, a)));
                let bottom = _mm256_add_ps(cc, _mm256_mul_ps(fx, _mm256_sub_ps(d, cc)));
                let v = _mm256_add_ps(top, _mm256_mul_ps(fy, _mm256_sub_ps(bottom, top)));
                _mm256_storeu_ps(values.as_mut_ptr().add(k), _mm256_blendv_ps(nan, v, inside));
                let (t, v) = (_mm256_and_ps(t, inside), _mm256_and_ps(v, inside));
                // In f64 as the scalar code sums them (t*t and t*v of f32 values are exact).
                for (t, v) in [
                    (_mm256_castps256_ps128(t), _mm256_castps256_ps128(v)),
                    (_mm256_extractf128_ps::<1>(t), _mm256_extractf128_ps::<1>(v)),
                ] {
                    let (t, v) = (_mm256_cvtps_pd(t), _mm256_cvtps_pd(v));
                    st = _mm256_add_pd(st, t);
                    si = _mm256_add_pd(si, v);
                    stt = _mm256_fmadd_pd(t, t, stt);
                    sti = _mm256_fmadd_pd(t, v, sti);
                }
            }
            Moments {
                n,
                st: hsum_pd(st),
                si: hsum_pd(si),
                stt: hsum_pd(stt),
                sti: hsum_pd(sti),
            }
        }
    };
}

sample_pass!(sample_u8, u8, corners_u8);
sample_pass!(sample_f32, f32, corners_f32);

/// The residual pass: residuals of the samples `values` (NaN: outside) after the photometric
/// fit `frame = gain * key + offset`, Huber weights, and the Gauss-Newton sums.
///
/// # Safety
/// The CPU must have AVX2 and FMA ([`available`]); `values` must be as long as the columns.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn residual_pass(
    cols: &PointColumns,
    values: &[f32],
    gain: f32,
    offset: f32,
    huber: f32,
) -> Sums {
    debug_assert!(values.len() == cols.x.len() && cols.x.len().is_multiple_of(LANES));
    let (off, inv_gain) = (_mm256_set1_ps(offset), _mm256_set1_ps(1.0 / gain));
    let (hub, agree) = (_mm256_set1_ps(huber), _mm256_set1_ps(3.0 * huber));
    let one = _mm256_set1_ps(1.0);
    let sign = _mm256_set1_ps(-0.0);
    let z = _mm256_setzero_ps;
    let zd = _mm256_setzero_pd;
    let mut hf = [z(); 6];
    let mut bf = [z(); 3];
    let (mut r2f, mut a2f) = (z(), z());
    let mut hd = [zd(); 6];
    let mut bd = [zd(); 3];
    let (mut r2d, mut a2d) = (zd(), zd());
    let mut agreeing = 0u32;
    let blocks = cols.x.len() / LANES;
    for blk in 0..blocks {
        let k = blk * LANES;
        let v = _mm256_loadu_ps(values.as_ptr().add(k));
        let inside = _mm256_cmp_ps::<_CMP_ORD_Q>(v, v);
        let t = _mm256_loadu_ps(cols.value.as_ptr().add(k));
        // (v - offset) * inv_gain - t, as the scalar code; 0 outside.
        let r = _mm256_and_ps(
            _mm256_sub_ps(_mm256_mul_ps(_mm256_sub_ps(v, off), inv_gain), t),
            inside,
        );
        let rr = _mm256_mul_ps(r, r);
        let ar = _mm256_andnot_ps(sign, r);
        r2f = _mm256_add_ps(r2f, rr);
        let agrees = _mm256_and_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(ar, agree), inside);
        agreeing += (_mm256_movemask_ps(agrees) as u32).count_ones();
        a2f = _mm256_add_ps(a2f, _mm256_and_ps(rr, agrees));
        // Huber: 1 within the threshold, huber/|r| beyond (the division's infinities at r = 0
        // are never selected); 0 outside.
        let w = _mm256_and_ps(
            _mm256_blendv_ps(
                _mm256_div_ps(hub, ar),
                one,
                _mm256_cmp_ps::<_CMP_LE_OQ>(ar, hub),
            ),
            inside,
        );
        let j0 = _mm256_loadu_ps(cols.j0.as_ptr().add(k));
        let j1 = _mm256_loadu_ps(cols.j1.as_ptr().add(k));
        let j2 = _mm256_loadu_ps(cols.j2.as_ptr().add(k));
        let (wj0, wj1, wj2) = (
            _mm256_mul_ps(w, j0),
            _mm256_mul_ps(w, j1),
            _mm256_mul_ps(w, j2),
        );
        hf[0] = _mm256_fmadd_ps(wj0, j0, hf[0]);
        hf[1] = _mm256_fmadd_ps(wj0, j1, hf[1]);
        hf[2] = _mm256_fmadd_ps(wj0, j2, hf[2]);
        hf[3] = _mm256_fmadd_ps(wj1, j1, hf[3]);
        hf[4] = _mm256_fmadd_ps(wj1, j2, hf[4]);
        hf[5] = _mm256_fmadd_ps(wj2, j2, hf[5]);
        bf[0] = _mm256_fmadd_ps(wj0, r, bf[0]);
        bf[1] = _mm256_fmadd_ps(wj1, r, bf[1]);
        bf[2] = _mm256_fmadd_ps(wj2, r, bf[2]);
        if blk % FLUSH == FLUSH - 1 || blk + 1 == blocks {
            for (d, f) in hd.iter_mut().zip(hf.iter_mut()) {
                *d = widen_add(*d, *f);
                *f = z();
            }
            for (d, f) in bd.iter_mut().zip(bf.iter_mut()) {
                *d = widen_add(*d, *f);
                *f = z();
            }
            r2d = widen_add(r2d, r2f);
            a2d = widen_add(a2d, a2f);
            r2f = z();
            a2f = z();
        }
    }
    let mut sums = Sums {
        sum_r2: hsum_pd(r2d),
        agree_r2: hsum_pd(a2d),
        agreeing,
        ..Sums::default()
    };
    for (s, d) in sums.h.iter_mut().zip(hd) {
        *s = hsum_pd(d);
    }
    for (s, d) in sums.b.iter_mut().zip(bd) {
        *s = hsum_pd(d);
    }
    sums
}
