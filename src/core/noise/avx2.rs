//! The noise estimate's largest in-plane distance on AVX2, four neighbours
//! at a time, with the bits of the portable loop.

use crate::core::geom::Vec3;
use crate::core::simd::avx2::{columns3, dot3_pd, max_lanes_pd};
use std::arch::x86_64::*;

/// [`largest_in_plane`](super::largest_in_plane) four neighbours at a time: the same operations per
/// neighbour, and a maximum does not depend on the order it is taken in,
/// so the same bits. `_mm256_max_pd(x, m)` returns `m` when `x` is NaN, as
/// `m.max(x)` does (`m` never is).
#[target_feature(enable = "avx2")]
pub(super) fn largest_in_plane(positions: &[Vec3], vi: Vec3, n: Vec3, nb: &[u32]) -> f64 {
    let [ox, oy, oz] = vi.map(|v| _mm256_set1_pd(v));
    let [n0, n1, n2] = n.map(|v| _mm256_set1_pd(v));
    let mut m = _mm256_setzero_pd();
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    for q in quads {
        let [x, y, z] = columns3([q[0], q[1], q[2], q[3]].map(|j| &positions[j as usize]));
        let (dx, dy, dz) = (
            _mm256_sub_pd(x, ox),
            _mm256_sub_pd(y, oy),
            _mm256_sub_pd(z, oz),
        );
        let t = dot3_pd([dx, dy, dz], [n0, n1, n2]);
        let d2 = dot3_pd([dx, dy, dz], [dx, dy, dz]);
        m = _mm256_max_pd(_mm256_sub_pd(d2, _mm256_mul_pd(t, t)), m);
    }
    super::largest_in_plane(positions, vi, n, rest, max_lanes_pd(m))
}
