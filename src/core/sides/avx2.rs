//! The side test's offsets on AVX2, four neighbours at a time, and their
//! range in the same pass over the positions. Each lane does the portable
//! loop's operations of `sides.rs` (`<n, q - v>` added as `geom::dot`
//! adds it, no fused multiply-add; the bounds by the same comparisons), so
//! the bits are the same.

use super::{offset, range_of};
use crate::core::geom::Vec3;
use crate::core::simd::avx2::columns3;
use std::arch::x86_64::*;

/// [`offsets_and_range`](super::offsets_and_range) four neighbours at a
/// time; a last, partial quad one at a time.
#[target_feature(enable = "avx2")]
pub(super) fn offsets_and_range(
    positions: &[Vec3],
    v: Vec3,
    normal: Vec3,
    nb: &[u32],
    offsets: &mut Vec<f64>,
) -> (f64, f64) {
    offsets.clear();
    offsets.resize(nb.len(), 0.0);
    let [vx, vy, vz] = v.map(|c| _mm256_set1_pd(c));
    let [nx, ny, nz] = normal.map(|c| _mm256_set1_pd(c));
    let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    for (q, out) in quads.zip(offsets.chunks_exact_mut(4)) {
        let [x, y, z] = columns3([q[0], q[1], q[2], q[3]].map(|j| &positions[j as usize]));
        let d = _mm256_add_pd(
            _mm256_add_pd(
                _mm256_mul_pd(nx, _mm256_sub_pd(x, vx)),
                _mm256_mul_pd(ny, _mm256_sub_pd(y, vy)),
            ),
            _mm256_mul_pd(nz, _mm256_sub_pd(z, vz)),
        );
        // `min(d, lo)` is `d < lo ? d : lo` (and `max` likewise): the
        // scalar loop's comparisons, a NaN offset changing neither bound.
        lo = _mm256_min_pd(d, lo);
        hi = _mm256_max_pd(d, hi);
        // SAFETY: `out` holds four `f64`.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), d) };
    }
    let tail = offsets.len() - rest.len();
    for (o, &j) in offsets[tail..].iter_mut().zip(rest) {
        *o = offset(normal, v, positions[j as usize]);
    }
    let (mut lanes_lo, mut lanes_hi) = ([0.0f64; 4], [0.0f64; 4]);
    // SAFETY: each array holds four `f64`.
    unsafe {
        _mm256_storeu_pd(lanes_lo.as_mut_ptr(), lo);
        _mm256_storeu_pd(lanes_hi.as_mut_ptr(), hi);
    }
    // The bounds of the lanes and of the tail: a minimum and a maximum, in
    // any order the same values.
    let (tail_lo, tail_hi) = range_of(&offsets[tail..]);
    let (lanes_lo, _) = range_of(&lanes_lo);
    let (_, lanes_hi) = range_of(&lanes_hi);
    (tail_lo.min(lanes_lo), tail_hi.max(lanes_hi))
}
