//! Step 4's per-neighbour terms on SSE2 (baseline x86-64: no detection
//! needed), two neighbours at a time in double precision.

use super::Centre;
use crate::core::geom::Vec3;
use crate::core::range::Range;
use std::arch::x86_64::*;

/// [`Centre::term`] for the neighbours `nb` two at a time, one per lane of
/// an SSE2 register of doubles: the same IEEE operations, lane by lane (the
/// negation a sign flip, the rounding to single `cvtpd2ps`'s, to nearest as
/// `as f32`), so the same bits. Returns how many it did (a whole number of
/// pairs).
#[inline(always)]
pub(super) fn terms(
    positions: &[Vec3],
    ranges: &[Range],
    c: Centre,
    nb: &[u32],
    arg: &mut [f32],
    t: &mut [f32],
) -> usize {
    let mut s = 0;
    // SAFETY: SSE2 is part of baseline x86-64; the loads read the `Vec3`s
    // and `h`s of bounds-checked elements, each store writes two floats at
    // `s + 2 <= nb.len() <= arg.len(), t.len()` (asserted).
    unsafe {
        assert!(arg.len() >= nb.len() && t.len() >= nb.len());
        let v = |x: f64| _mm_set1_pd(x);
        let (vx, vy, vz, vh) = (v(c.v[0]), v(c.v[1]), v(c.v[2]), v(c.h));
        let (n0, n1, n2) = (v(c.n[0]), v(c.n[1]), v(c.n[2]));
        let (i0, i1, i2) = (v(c.inv[0]), v(c.inv[1]), v(c.inv[2]));
        let sign = v(-0.0);
        for q in nb.chunks_exact(2) {
            let (ja, jb) = (q[0] as usize, q[1] as usize);
            let (pa, pb) = (positions[ja].as_ptr(), positions[jb].as_ptr());
            let (a, b) = (_mm_loadu_pd(pa), _mm_loadu_pd(pb));
            let dx = _mm_sub_pd(_mm_unpacklo_pd(a, b), vx);
            let dy = _mm_sub_pd(_mm_unpackhi_pd(a, b), vy);
            let dz = _mm_sub_pd(_mm_loadh_pd(_mm_load_sd(pa.add(2)), pb.add(2)), vz);
            let h = _mm_loadh_pd(_mm_load_sd(&ranges[ja].h), &ranges[jb].h);
            let tj = _mm_add_pd(
                _mm_add_pd(_mm_mul_pd(n0, dx), _mm_mul_pd(n1, dy)),
                _mm_mul_pd(n2, dz),
            );
            let d2 = _mm_add_pd(
                _mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)),
                _mm_mul_pd(dz, dz),
            );
            let dh = _mm_sub_pd(vh, h);
            let e = _mm_add_pd(
                _mm_add_pd(_mm_mul_pd(d2, i0), _mm_mul_pd(_mm_mul_pd(tj, tj), i1)),
                _mm_mul_pd(_mm_mul_pd(dh, dh), i2),
            );
            let e = _mm_xor_pd(e, sign);
            let st = |col: &mut [f32], x: __m128d| {
                _mm_store_sd(
                    col.as_mut_ptr().add(s) as *mut f64,
                    _mm_castps_pd(_mm_cvtpd_ps(x)),
                )
            };
            st(arg, e);
            st(t, tj);
            s += 2;
        }
    }
    s
}
