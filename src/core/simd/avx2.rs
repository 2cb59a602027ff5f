//! The AVX2 forms shared by the step kernels: [`Lanes`] as one AVX register
//! ([`Avx8`]), and the four-lane `f64` helpers of the kernels that work in
//! double precision (four points or ranges per register): loading columns
//! of points and rows of ranges, dot products and distances in the scalar
//! code's order, and the folds that end a vectorised sum or maximum.
//!
//! Every function here needs a CPU with AVX2; each is compiled with it
//! (`#[target_feature]`) and `#[inline]`, so that it is inlined into the
//! AVX2 kernels that call it, in whichever module they are.

use super::{sum_lanes, Lanes};
use crate::core::geom::{Vec3, EXP_ROUND};
use std::arch::x86_64::*;

/// [`Lanes`] as one AVX register; its methods need AVX2.
#[derive(Clone, Copy)]
pub(crate) struct Avx8(__m256);

impl Lanes for Avx8 {
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn splat(v: f32) -> Self {
        Avx8(_mm256_set1_ps(v))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn load(p: *const f32) -> Self {
        Avx8(_mm256_loadu_ps(p))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn store(self, p: *mut f32) {
        _mm256_storeu_ps(p, self.0)
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn add(self, b: Self) -> Self {
        Avx8(_mm256_add_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn sub(self, b: Self) -> Self {
        Avx8(_mm256_sub_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn mul(self, b: Self) -> Self {
        Avx8(_mm256_mul_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn max(self, b: Self) -> Self {
        Avx8(_mm256_max_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn min(self, b: Self) -> Self {
        Avx8(_mm256_min_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn lt(self, b: Self) -> Self {
        Avx8(_mm256_cmp_ps::<_CMP_LT_OQ>(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn and(self, b: Self) -> Self {
        Avx8(_mm256_and_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn xor(self, b: Self) -> Self {
        Avx8(_mm256_xor_ps(self.0, b.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn pow2_of_shifted(self) -> Self {
        let bias = _mm256_set1_epi32(127i32.wrapping_sub(EXP_ROUND.to_bits() as i32));
        Avx8(_mm256_castsi256_ps(_mm256_slli_epi32::<23>(
            _mm256_add_epi32(_mm256_castps_si256(self.0), bias),
        )))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn to_array(self) -> [f32; 8] {
        let mut a = [0.0; 8];
        self.store(a.as_mut_ptr());
        a
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn from_flags(p: *const bool) -> Self {
        let v = _mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i));
        Avx8(_mm256_castsi256_ps(_mm256_sub_epi32(
            _mm256_setzero_si256(),
            v,
        )))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn select(mask: Self, a: Self, b: Self) -> Self {
        Avx8(_mm256_blendv_ps(b.0, a.0, mask.0))
    }
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn sum_f64(self) -> f64 {
        let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(self.0));
        let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(self.0));
        let t = _mm256_add_pd(lo, hi);
        let u = _mm_add_pd(_mm256_castpd256_pd128(t), _mm256_extractf128_pd::<1>(t));
        _mm_cvtsd_f64(_mm_add_sd(u, _mm_unpackhi_pd(u, u)))
    }
    const AVX2: bool = true;
}

/// The four lanes of `v`, lane 0 first.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn lanes_pd(v: __m256d) -> [f64; 4] {
    let mut l = [0.0f64; 4];
    // SAFETY: four `f64` into a `[f64; 4]`.
    unsafe { _mm256_storeu_pd(l.as_mut_ptr(), v) };
    l
}

/// The largest of the four lanes of `v` and 0, taken as `f64::max` takes
/// it (a NaN lane is passed over): the end of a vectorised running maximum.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn max_lanes_pd(v: __m256d) -> f64 {
    lanes_pd(v).iter().fold(0.0f64, |m, &x| m.max(x))
}

/// [`sum_lanes`] of `N` AVX accumulators.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn sum_lanes_pd<const N: usize>(acc: [__m256d; N]) -> [f64; N] {
    sum_lanes(acc.map(|a| lanes_pd(a)))
}

/// `a · b` per lane of four doubles, as `(a0 b0 + a1 b1) + a2 b2`: the
/// order of the scalar `dot`, so the bits are the same. The one form of the
/// dot products and squared distances of the AVX2 step kernels.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn dot3_pd(a: [__m256d; 3], b: [__m256d; 3]) -> __m256d {
    _mm256_add_pd(
        _mm256_add_pd(_mm256_mul_pd(a[0], b[0]), _mm256_mul_pd(a[1], b[1])),
        _mm256_mul_pd(a[2], b[2]),
    )
}

/// Four rows of four `f64` (at `rows[0..4]`) transposed into four columns:
/// lane `l` of column `c` is `rows[l][c]`. Loads only, no arithmetic.
///
/// # Safety
/// The CPU must have AVX2 (the callers are compiled for it).
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn rows4(rows: [&[f64; 4]; 4]) -> [__m256d; 4] {
    // Rows 0 and 2 share a register (low and high half), as do rows 1 and
    // 3; an unpack then puts the four lanes of one column together.
    let [r0, r1, r2, r3] = rows.map(|r| r.as_ptr());
    // SAFETY: every load reads two `f64` at offset 0 or 2 of a `[f64; 4]`.
    let (u0, u1, v0, v1) = unsafe {
        (
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(r0)), _mm_loadu_pd(r2)),
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(r1)), _mm_loadu_pd(r3)),
            _mm256_insertf128_pd::<1>(
                _mm256_castpd128_pd256(_mm_loadu_pd(r0.add(2))),
                _mm_loadu_pd(r2.add(2)),
            ),
            _mm256_insertf128_pd::<1>(
                _mm256_castpd128_pd256(_mm_loadu_pd(r1.add(2))),
                _mm_loadu_pd(r3.add(2)),
            ),
        )
    };
    [
        _mm256_unpacklo_pd(u0, u1),
        _mm256_unpackhi_pd(u0, u1),
        _mm256_unpacklo_pd(v0, v1),
        _mm256_unpackhi_pd(v0, v1),
    ]
}

/// The columns x, y, z of four points (lane `l` is point `l`): x and y
/// through two 128-bit halves and an unpack, z from four scalars.
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) fn columns3(p: [&Vec3; 4]) -> [__m256d; 3] {
    let [p0, p1, p2, p3] = p.map(|p| p.as_ptr());
    // SAFETY: two `f64` at offset 0, or one at offset 2, of a `[f64; 3]`.
    unsafe {
        let u0 =
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p0)), _mm_loadu_pd(p2));
        let u1 =
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(_mm_loadu_pd(p1)), _mm_loadu_pd(p3));
        let z01 = _mm_unpacklo_pd(_mm_load_sd(p0.add(2)), _mm_load_sd(p1.add(2)));
        let z23 = _mm_unpacklo_pd(_mm_load_sd(p2.add(2)), _mm_load_sd(p3.add(2)));
        [
            _mm256_unpacklo_pd(u0, u1),
            _mm256_unpackhi_pd(u0, u1),
            _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(z01), z23),
        ]
    }
}

/// `|a - aligned(b, a)|²` per lane of four doubles:
/// [`aligned`](crate::core::geom::aligned) flips `b` where `a · b < 0` (not for NaN), then [`dot3_pd`] of the difference.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn aligned_dist2_pd(a: [__m256d; 3], b: [__m256d; 3]) -> __m256d {
    let (one, minus_one) = (_mm256_set1_pd(1.0), _mm256_set1_pd(-1.0));
    let below = _mm256_cmp_pd::<_CMP_LT_OQ>(dot3_pd(b, a), _mm256_setzero_pd());
    let sign = _mm256_blendv_pd(one, minus_one, below);
    let d = [0, 1, 2].map(|c| _mm256_sub_pd(a[c], _mm256_mul_pd(b[c], sign)));
    dot3_pd(d, d)
}
