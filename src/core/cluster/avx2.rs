//! Step 3 on AVX2: the pairwise mode-similarity test four neighbours at a
//! time, with the flags of the portable [`PairTest::similar`].

use super::{ModeSimilarity, PairTest};
use crate::core::meanshift::Mode;
use crate::core::simd::avx2::{aligned_dist2_pd, columns3, dot3_pd, rows4};
use std::arch::x86_64::*;

/// The pairwise test four neighbours at a time: the same IEEE
/// operations in the same order as [`PairTest::similar`], lane by lane,
/// so the same flags.
#[target_feature(enable = "avx2")]
pub(super) fn pairwise(
    sim: &ModeSimilarity,
    modes: &[Mode],
    i: usize,
    nb: &[u32],
    spacing_i: f64,
    flags: &mut [bool],
) {
    let t = PairTest::new(sim, &modes[i], spacing_i);
    let [o0, o1, o2] = t.x.map(|v| _mm256_set1_pd(v));
    let [a0, a1, a2, ah] = t.range.map(|v| _mm256_set1_pd(v));
    let (hn2, hh2, r2) = (
        _mm256_set1_pd(t.hn2),
        _mm256_set1_pd(t.hh2),
        _mm256_set1_pd(t.r2),
    );
    let one = _mm256_set1_pd(1.0);
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    let mut out = flags.chunks_exact_mut(4);
    for (q, f) in quads.zip(&mut out) {
        let m = [q[0], q[1], q[2], q[3]].map(|j| &modes[j as usize]);
        let [x0, x1, x2] = columns3(m.map(|m| &m.x));
        let [bx, by, bz, bh] = rows4(m.map(|m| m.range.as_row()));
        let dn2 = aligned_dist2_pd([a0, a1, a2], [bx, by, bz]);
        let dh = _mm256_sub_pd(ah, bh);
        let rho2 = _mm256_add_pd(
            _mm256_div_pd(dn2, hn2),
            _mm256_div_pd(_mm256_mul_pd(dh, dh), hh2),
        );
        let (px, py, pz) = (
            _mm256_sub_pd(o0, x0),
            _mm256_sub_pd(o1, x1),
            _mm256_sub_pd(o2, x2),
        );
        let d2 = dot3_pd([px, py, pz], [px, py, pz]);
        // `!(rho² >= 1)`: true for NaN, as in `similar`; `d² < r²`.
        let yes = _mm256_and_pd(
            _mm256_cmp_pd::<_CMP_NGE_UQ>(rho2, one),
            _mm256_cmp_pd::<_CMP_LT_OQ>(d2, r2),
        );
        f.copy_from_slice(&LANE_FLAGS[_mm256_movemask_pd(yes) as usize & 15]);
    }
    for (flag, &j) in out.into_remainder().iter_mut().zip(rest) {
        *flag = t.similar(&modes[j as usize]);
    }
}

/// The four flags of a four-bit lane mask (bit `l` is lane `l`).
const LANE_FLAGS: [[bool; 4]; 16] = {
    let mut t = [[false; 4]; 16];
    let mut m = 0;
    while m < 16 {
        let mut l = 0;
        while l < 4 {
            t[m][l] = m & (1 << l) != 0;
            l += 1;
        }
        m += 1;
    }
    t
};
