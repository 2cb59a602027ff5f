//! Step 2 on AVX2: the mode of one point with every loop compiled for AVX2
//! (the weight loop on [`Avx8`]), and the spatial sums of the mode four
//! candidates at a time, with the bits of the portable
//! [`spatial_sums`](super::spatial_sums).

use super::{Candidates, MeanShift, Mode};
use crate::core::geom::Vec3;
use crate::core::range::Range;
use crate::core::simd::avx2::{columns3, sum_lanes_pd, Avx8};
use std::arch::x86_64::*;

/// [`MeanShift::mode_with`] on AVX registers, everything inlined into it
/// compiled with AVX2.
///
/// # Safety
///
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn mode(
    ms: &MeanShift,
    positions: &[Vec3],
    ranges: &[Range],
    table: &[[f32; 4]],
    i: usize,
    nb: &[u32],
    c: &mut Candidates,
) -> Mode {
    ms.mode_with::<Avx8>(positions, ranges, table, i, nb, c)
}

/// [`spatial_sums`](super::spatial_sums) four candidates at a time, the
/// same operations lane by lane. A last, partial quad is filled with the centre itself and weight
/// 0: every term `+0` (`0 · 0`), which leaves a sum unchanged (a lane sum
/// that starts at `+0` is never `-0`).
///
/// # Safety
///
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
#[inline]
pub(super) unsafe fn spatial_sums(
    positions: &[Vec3],
    o: Vec3,
    nb: &[u32],
    w: &[f32],
) -> (f64, Vec3) {
    let len = nb.len().min(w.len());
    let (nb, w) = (&nb[..len], &w[..len]);
    let [ox, oy, oz] = o.map(|v| _mm256_set1_pd(v));
    let mut acc = [_mm256_setzero_pd(); 4];
    let mut quad = |p: [&Vec3; 4], w: __m256d| {
        let [x, y, z] = columns3(p);
        let d = [
            _mm256_sub_pd(x, ox),
            _mm256_sub_pd(y, oy),
            _mm256_sub_pd(z, oz),
        ];
        acc[0] = _mm256_add_pd(acc[0], w);
        for c in 0..3 {
            acc[c + 1] = _mm256_add_pd(acc[c + 1], _mm256_mul_pd(w, d[c]));
        }
    };
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    for (q, wq) in quads.zip(w.chunks_exact(4)) {
        // SAFETY: four floats of a chunk of four.
        let wq = _mm256_cvtps_pd(_mm_loadu_ps(wq.as_ptr()));
        quad([q[0], q[1], q[2], q[3]].map(|j| &positions[j as usize]), wq);
    }
    if !rest.is_empty() {
        let base = len - rest.len();
        let wq: [f32; 4] = std::array::from_fn(|l| if l < rest.len() { w[base + l] } else { 0.0 });
        // SAFETY: four floats of a `[f32; 4]`.
        let wq = _mm256_cvtps_pd(_mm_loadu_ps(wq.as_ptr()));
        quad(
            std::array::from_fn(|l| rest.get(l).map_or(&o, |&j| &positions[j as usize])),
            wq,
        );
    }
    let [sw, x, y, z] = sum_lanes_pd(acc);
    (sw, [x, y, z])
}
