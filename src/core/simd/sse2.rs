//! [`Lanes`] on baseline x86-64: eight single-precision lanes as two SSE
//! registers. SSE2 is part of every x86-64, so these need no detection.

use super::Lanes;
use crate::core::geom::EXP_ROUND;
use std::arch::x86_64::*;

/// [`Lanes`] as two SSE registers: baseline x86-64.
#[derive(Clone, Copy)]
pub(crate) struct Sse8(__m128, __m128);

impl Lanes for Sse8 {
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Sse8(_mm_set1_ps(v), _mm_set1_ps(v))
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        Sse8(_mm_loadu_ps(p), _mm_loadu_ps(p.add(4)))
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        _mm_storeu_ps(p, self.0);
        _mm_storeu_ps(p.add(4), self.1);
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        Sse8(_mm_add_ps(self.0, b.0), _mm_add_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        Sse8(_mm_sub_ps(self.0, b.0), _mm_sub_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        Sse8(_mm_mul_ps(self.0, b.0), _mm_mul_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        Sse8(_mm_max_ps(self.0, b.0), _mm_max_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        Sse8(_mm_min_ps(self.0, b.0), _mm_min_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn lt(self, b: Self) -> Self {
        Sse8(_mm_cmplt_ps(self.0, b.0), _mm_cmplt_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn and(self, b: Self) -> Self {
        Sse8(_mm_and_ps(self.0, b.0), _mm_and_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn xor(self, b: Self) -> Self {
        Sse8(_mm_xor_ps(self.0, b.0), _mm_xor_ps(self.1, b.1))
    }
    #[inline(always)]
    unsafe fn pow2_of_shifted(self) -> Self {
        let bias = _mm_set1_epi32(127i32.wrapping_sub(EXP_ROUND.to_bits() as i32));
        let f = |v: __m128| {
            _mm_castsi128_ps(_mm_slli_epi32::<23>(_mm_add_epi32(
                _mm_castps_si128(v),
                bias,
            )))
        };
        Sse8(f(self.0), f(self.1))
    }
    #[inline(always)]
    unsafe fn to_array(self) -> [f32; 8] {
        let mut a = [0.0; 8];
        self.store(a.as_mut_ptr());
        a
    }
    #[inline(always)]
    unsafe fn from_flags(p: *const bool) -> Self {
        let z = _mm_setzero_si128();
        let b = _mm_unpacklo_epi8(_mm_loadl_epi64(p as *const __m128i), z);
        let m = |v: __m128i| _mm_castsi128_ps(_mm_sub_epi32(z, v));
        Sse8(m(_mm_unpacklo_epi16(b, z)), m(_mm_unpackhi_epi16(b, z)))
    }
    #[inline(always)]
    unsafe fn select(mask: Self, a: Self, b: Self) -> Self {
        let f = |m, a, b| _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b));
        Sse8(f(mask.0, a.0, b.0), f(mask.1, a.1, b.1))
    }
    #[inline(always)]
    unsafe fn sum_f64(self) -> f64 {
        let (a, b) = (
            _mm_cvtps_pd(self.0),
            _mm_cvtps_pd(_mm_movehl_ps(self.0, self.0)),
        );
        let (c, d) = (
            _mm_cvtps_pd(self.1),
            _mm_cvtps_pd(_mm_movehl_ps(self.1, self.1)),
        );
        let u = _mm_add_pd(_mm_add_pd(a, c), _mm_add_pd(b, d));
        _mm_cvtsd_f64(_mm_add_sd(u, _mm_unpackhi_pd(u, u)))
    }
}
