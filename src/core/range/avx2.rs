//! Step 1b on AVX2: the sums of Eq. 5, the eigen-decompositions and the
//! largest range differences of `L∞^i`, four at a time. Each does the
//! portable loop's operations of `range.rs` lane by lane, so the bits are
//! the same.

use super::{range_of_eigen, sums_of_totals, Range, Sums};
use crate::core::geom::{self, Sym3, Vec3};
use crate::core::simd::avx2::{aligned_dist2_pd, columns3, max_lanes_pd, rows4, sum_lanes_pd};
use std::arch::x86_64::*;

/// [`sums_lanes`](super::sums_lanes) four neighbours at a time, the same
/// operations lane by lane. A last, partial quad is filled with the centre
/// itself: `d = +0`, every term `+0`, and adding `+0` leaves a sum
/// unchanged (a lane sum that starts at `+0` is never `-0`).
#[target_feature(enable = "avx2")]
pub(super) fn sums(positions: &[Vec3], o: Vec3, neighbors: &[u32]) -> Sums {
    let [ox, oy, oz] = o.map(|v| _mm256_set1_pd(v));
    let mut acc = [_mm256_setzero_pd(); 10];
    let mut quad = |p: [&Vec3; 4]| {
        let [x, y, z] = columns3(p);
        let (dx, dy, dz) = (
            _mm256_sub_pd(x, ox),
            _mm256_sub_pd(y, oy),
            _mm256_sub_pd(z, oz),
        );
        let (xx, yy, zz) = (
            _mm256_mul_pd(dx, dx),
            _mm256_mul_pd(dy, dy),
            _mm256_mul_pd(dz, dz),
        );
        let terms = [
            dx,
            dy,
            dz,
            xx,
            _mm256_mul_pd(dx, dy),
            _mm256_mul_pd(dx, dz),
            yy,
            _mm256_mul_pd(dy, dz),
            zz,
            _mm256_sqrt_pd(_mm256_add_pd(_mm256_add_pd(xx, yy), zz)),
        ];
        for (a, t) in acc.iter_mut().zip(terms) {
            *a = _mm256_add_pd(*a, t);
        }
    };
    let quads = neighbors.chunks_exact(4);
    let rest = quads.remainder();
    for q in quads {
        quad([q[0], q[1], q[2], q[3]].map(|j| &positions[j as usize]));
    }
    if !rest.is_empty() {
        quad(std::array::from_fn(|l| {
            rest.get(l).map_or(&o, |&j| &positions[j as usize])
        }));
    }
    sums_of_totals(sum_lanes_pd(acc))
}

/// [`range_of_covariance`](super::range_of_covariance) of the whole quads
/// of `c` into `out`, four matrices at once ([`geom::avx2::sym3_eigen4`]);
/// returns how many it did (the rest, fewer than four, are the caller's).
///
/// # Safety
///
/// The CPU must have AVX2.
#[inline(always)]
pub(super) unsafe fn ranges_of_covariances(c: &[Sym3], out: &mut [Range]) -> usize {
    let mut done = 0;
    for (out, c) in out.chunks_exact_mut(4).zip(c.chunks_exact(4)) {
        // SAFETY: the CPU has AVX2 (the caller's promise).
        let e = unsafe { geom::avx2::sym3_eigen4([&c[0], &c[1], &c[2], &c[3]]) };
        for (out, e) in out.iter_mut().zip(e) {
            *out = range_of_eigen(e).0;
        }
        done += 4;
    }
    done
}

/// [`largest_differences`](super::largest_differences) four neighbours at
/// a time. The same IEEE
/// operations in the same order per neighbour (the sign flip is a
/// multiplication by ±1, exact), and a maximum does not depend on the order
/// it is taken in: the same bits. `_mm256_max_pd(x, m)` returns `m` when `x`
/// is NaN, as `m.max(x)` does (`m` never is).
#[target_feature(enable = "avx2")]
pub(super) fn largest_differences(ranges: &[Range], i: usize, nb: &[u32]) -> (f64, f64) {
    let ri = &ranges[i];
    let [a0, a1, a2, ah] = ri.as_row().map(|v| _mm256_set1_pd(v));
    let zero = _mm256_setzero_pd();
    let abs_mask = _mm256_set1_pd(f64::from_bits(!(1u64 << 63)));
    let (mut vn, mut vh) = (zero, zero);
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    for q in quads {
        let [bx, by, bz, bh] = rows4([q[0], q[1], q[2], q[3]].map(|j| ranges[j as usize].as_row()));
        let n2 = aligned_dist2_pd([a0, a1, a2], [bx, by, bz]);
        vn = _mm256_max_pd(n2, vn);
        vh = _mm256_max_pd(_mm256_and_pd(_mm256_sub_pd(ah, bh), abs_mask), vh);
    }
    let start = (max_lanes_pd(vn), max_lanes_pd(vh));
    super::largest_differences(ranges, ri, rest, start)
}
