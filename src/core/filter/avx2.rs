//! Step 4 on AVX2: `w_i` with every loop compiled for AVX2 (the weights
//! on [`Avx8`]), and the per-neighbour terms four neighbours at a time in
//! double precision, with the bits of [`Centre::term`].

use super::{Centre, OffsetArgs, Trilateral};
use crate::core::geom::Vec3;
use crate::core::range::Range;
use crate::core::simd::avx2::{dot3_pd, Avx8};
use std::arch::x86_64::*;

/// [`Trilateral::offset_with`] compiled with AVX2: the exponentials of
/// eight neighbours in one register.
///
/// # Safety
///
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn offset(filter: &Trilateral, args: OffsetArgs) -> f64 {
    filter.offset_with::<Avx8>(args)
}

/// [`sse2::terms`](super::sse2::terms) four neighbours at a time, one per
/// lane of an AVX register of doubles: the same operations per lane, so the
/// same bits.
///
/// # Safety
///
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn terms(
    positions: &[Vec3],
    ranges: &[Range],
    c: Centre,
    nb: &[u32],
    arg: &mut [f32],
    t: &mut [f32],
) -> usize {
    let mut s = 0;
    // SAFETY (of the loads and stores): as in `sse2::terms`, four floats
    // per store.
    assert!(arg.len() >= nb.len() && t.len() >= nb.len());
    let v = |x: f64| _mm256_set1_pd(x);
    let (vx, vy, vz, vh) = (v(c.v[0]), v(c.v[1]), v(c.v[2]), v(c.h));
    let (n0, n1, n2) = (v(c.n[0]), v(c.n[1]), v(c.n[2]));
    let (i0, i1, i2) = (v(c.inv[0]), v(c.inv[1]), v(c.inv[2]));
    let sign = v(-0.0);
    for q in nb.chunks_exact(4) {
        let j = [q[0] as usize, q[1] as usize, q[2] as usize, q[3] as usize];
        let p = j.map(|j| positions[j].as_ptr());
        let xy = p.map(|p| _mm_loadu_pd(p));
        let z2 = |a: usize, b: usize| _mm_loadh_pd(_mm_load_sd(p[a].add(2)), p[b].add(2));
        let h2 = |a: usize, b: usize| _mm_loadh_pd(_mm_load_sd(&ranges[j[a]].h), &ranges[j[b]].h);
        let x = _mm256_set_m128d(_mm_unpacklo_pd(xy[2], xy[3]), _mm_unpacklo_pd(xy[0], xy[1]));
        let y = _mm256_set_m128d(_mm_unpackhi_pd(xy[2], xy[3]), _mm_unpackhi_pd(xy[0], xy[1]));
        let dx = _mm256_sub_pd(x, vx);
        let dy = _mm256_sub_pd(y, vy);
        let dz = _mm256_sub_pd(_mm256_set_m128d(z2(2, 3), z2(0, 1)), vz);
        let h = _mm256_set_m128d(h2(2, 3), h2(0, 1));
        let tj = dot3_pd([n0, n1, n2], [dx, dy, dz]);
        let d2 = dot3_pd([dx, dy, dz], [dx, dy, dz]);
        let dh = _mm256_sub_pd(vh, h);
        let e = _mm256_add_pd(
            _mm256_add_pd(
                _mm256_mul_pd(d2, i0),
                _mm256_mul_pd(_mm256_mul_pd(tj, tj), i1),
            ),
            _mm256_mul_pd(_mm256_mul_pd(dh, dh), i2),
        );
        let e = _mm256_xor_pd(e, sign);
        _mm_storeu_ps(arg.as_mut_ptr().add(s), _mm256_cvtpd_ps(e));
        _mm_storeu_ps(t.as_mut_ptr().add(s), _mm256_cvtpd_ps(tj));
        s += 4;
    }
    s
}
