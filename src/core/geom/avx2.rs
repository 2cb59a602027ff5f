//! [`sym3_eigen`] of four matrices at once, on AVX2.
//!
//! Step 1 decomposes one covariance per point; the closed form is a chain of
//! divisions and square roots (about eight per matrix), which the scalar
//! code issues one at a time. Four lanes issue four per instruction.

use super::{sym3_eigen, Eigen3, Sym3};
use crate::core::simd::avx2::lanes_pd;
use std::arch::x86_64::*;

/// [`sym3_eigen`] of each of `a`: lane by lane the same IEEE operations in
/// the same order as the scalar code (no fused multiply-add), so the same
/// bits. The lanes compute the common path only — Newton's root, a smallest
/// eigenvalue well apart from the middle one, cross products that do not
/// vanish; a lane whose matrix takes another path (non-finite or zero, the
/// trigonometric root, Jacobi) is given to [`sym3_eigen`] itself.
///
/// # Safety
///
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn sym3_eigen4(a: [&Sym3; 4]) -> [Option<Eigen3>; 4] {
    let (ok, e) = common_path(a);
    std::array::from_fn(|l| {
        if ok & (1 << l) != 0 {
            Some(e[l])
        } else {
            sym3_eigen(a[l])
        }
    })
}

/// The lanes of [`sym3_eigen`]'s common path, and the mask of the lanes
/// that took it (bit `l` for lane `l`); the other lanes' values are
/// meaningless.
#[target_feature(enable = "avx2")]
#[inline]
fn common_path(a: [&Sym3; 4]) -> (i32, [Eigen3; 4]) {
    let splat = |v: f64| _mm256_set1_pd(v);
    let add = |x, y| _mm256_add_pd(x, y);
    let sub = |x, y| _mm256_sub_pd(x, y);
    let mul = |x, y| _mm256_mul_pd(x, y);
    let div = |x, y| _mm256_div_pd(x, y);
    let [a00, a01, a02, a11, a12, a22]: [__m256d; 6] =
        std::array::from_fn(|j| _mm256_set_pd(a[3][j], a[2][j], a[1][j], a[0][j]));
    let abs = |v: __m256d| _mm256_and_pd(v, splat(f64::from_bits(!(1u64 << 63))));
    let all = [a00, a01, a02, a11, a12, a22];

    // Finite entries (|v| < ∞ is false for NaN too), not all zero.
    let mut ok = all.iter().fold(splat(f64::from_bits(u64::MAX)), |m, &v| {
        _mm256_and_pd(m, _mm256_cmp_pd::<_CMP_LT_OQ>(abs(v), splat(f64::INFINITY)))
    });
    // The largest |entry|: `max` is exact, so its order does not matter.
    let max_abs = all
        .iter()
        .fold(splat(0.0), |m, &v| _mm256_max_pd(m, abs(v)));
    ok = _mm256_and_pd(ok, _mm256_cmp_pd::<_CMP_NEQ_OQ>(max_abs, splat(0.0)));

    let s = div(splat(1.0), max_abs);
    let [b00, b01, b02, b11, b12, b22] = all.map(|v| mul(v, s));
    let p1 = add(add(mul(b01, b01), mul(b02, b02)), mul(b12, b12));
    let q = div(add(add(b00, b11), b22), splat(3.0));
    let (e0, e1, e2) = (sub(b00, q), sub(b11, q), sub(b22, q));
    let p2 = add(
        add(add(mul(e0, e0), mul(e1, e1)), mul(e2, e2)),
        mul(splat(2.0), p1),
    );
    let p = _mm256_sqrt_pd(div(p2, splat(6.0)));
    // Not a multiple of the identity.
    ok = _mm256_and_pd(ok, _mm256_cmp_pd::<_CMP_NLT_UQ>(p, splat(1e-12)));
    let inv_p = div(splat(1.0), p);
    let (c00, c11, c22) = (mul(e0, inv_p), mul(e1, inv_p), mul(e2, inv_p));
    let (c01, c02, c12) = (mul(b01, inv_p), mul(b02, inv_p), mul(b12, inv_p));
    let det_c = add(
        sub(
            mul(c00, sub(mul(c11, c22), mul(c12, c12))),
            mul(c01, sub(mul(c01, c22), mul(c12, c02))),
        ),
        mul(c02, sub(mul(c01, c12), mul(c11, c02))),
    );
    // `clamp(-1, 1)`: the same for the finite values of the common path.
    let r = _mm256_min_pd(
        _mm256_max_pd(div(det_c, splat(2.0)), splat(-1.0)),
        splat(1.0),
    );

    // `smallest_cubic_root`: Newton's iteration, each lane frozen once its
    // step is small (converged) or its iterate passes -1.1 (failed).
    let limit = splat(-1.1);
    let mut b = add(
        splat(-2.0),
        div(add(splat(2.0), mul(splat(2.0), r)), splat(9.0)),
    );
    let mut active = ok;
    let mut converged = _mm256_setzero_pd();
    for _ in 0..12 {
        if _mm256_movemask_pd(active) == 0 {
            break;
        }
        active = _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(b, limit), active);
        let bb = mul(b, b);
        let f = sub(mul(sub(bb, splat(3.0)), b), mul(splat(2.0), r));
        let step = div(f, mul(splat(3.0), sub(bb, splat(1.0))));
        b = _mm256_blendv_pd(b, sub(b, step), active);
        let settled = _mm256_and_pd(active, _mm256_cmp_pd::<_CMP_LT_OQ>(abs(step), splat(1e-9)));
        converged = _mm256_or_pd(converged, settled);
        active = _mm256_andnot_pd(settled, active);
    }
    ok = _mm256_and_pd(
        _mm256_and_pd(ok, converged),
        _mm256_cmp_pd::<_CMP_LE_OQ>(b, limit),
    );
    let b1 = b;
    // `max(x, 0)` as `f64::max` takes it: maxpd returns its second operand
    // for a NaN first.
    let d = _mm256_sqrt_pd(_mm256_max_pd(
        sub(splat(12.0), mul(mul(splat(3.0), b1), b1)),
        splat(0.0),
    ));
    let beta3 = mul(splat(0.5), sub(d, b1));
    let l3 = add(q, mul(p, beta3));
    let l1 = add(q, mul(p, b1));
    let l2 = sub(sub(mul(splat(3.0), q), l1), l3);
    // The two smallest eigenvalues apart.
    let gap = mul(splat(1e-6), _mm256_max_pd(sub(l3, l1), splat(1e-300)));
    ok = _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(sub(l2, l1), gap), ok);

    let rows = [
        [sub(b00, l1), b01, b02],
        [b01, sub(b11, l1), b12],
        [b02, b12, sub(b22, l1)],
    ];
    let cross = |x: [__m256d; 3], y: [__m256d; 3]| {
        [
            sub(mul(x[1], y[2]), mul(x[2], y[1])),
            sub(mul(x[2], y[0]), mul(x[0], y[2])),
            sub(mul(x[0], y[1]), mul(x[1], y[0])),
        ]
    };
    let norm2 = |x: [__m256d; 3]| add(add(mul(x[0], x[0]), mul(x[1], x[1])), mul(x[2], x[2]));
    let candidates = [
        cross(rows[0], rows[1]),
        cross(rows[0], rows[2]),
        cross(rows[1], rows[2]),
    ];
    // The longest cross product, the first of equals.
    let (mut best, mut best_n2) = (candidates[0], norm2(candidates[0]));
    for c in &candidates[1..] {
        let n2 = norm2(*c);
        let longer = _mm256_cmp_pd::<_CMP_GT_OQ>(n2, best_n2);
        best = std::array::from_fn(|j| _mm256_blendv_pd(best[j], c[j], longer));
        best_n2 = _mm256_blendv_pd(best_n2, n2, longer);
    }
    ok = _mm256_andnot_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(best_n2, splat(1e-20)), ok);
    let inv_len = div(splat(1.0), _mm256_sqrt_pd(best_n2));
    let v = best.map(|c| mul(c, inv_len));
    let values = [
        mul(_mm256_max_pd(l1, splat(0.0)), max_abs),
        mul(_mm256_max_pd(l2, splat(0.0)), max_abs),
        mul(l3, max_abs),
    ];

    let (v, values) = (v.map(|x| lanes_pd(x)), values.map(|x| lanes_pd(x)));
    let e = std::array::from_fn(|l| Eigen3 {
        values: [values[0][l], values[1][l], values[2][l]],
        smallest_vector: [v[0][l], v[1][l], v[2][l]],
    });
    (_mm256_movemask_pd(ok), e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::simd::{require, Isa};

    /// Covariances of every kind `sym3_eigen` meets: noisy planes at many
    /// scales (the common path), lines and isotropic blobs (Jacobi), near-
    /// repeated middle eigenvalues (the trigonometric root), zero,
    /// non-finite and tiny matrices.
    fn matrices() -> Vec<Sym3> {
        let mut rnd = crate::core::test_rng::unit(31);
        let mut out = Vec::new();
        for i in 0..4000 {
            let scale = 10f64.powi(i % 13 - 8);
            let kind = i % 7;
            let mut c = [0.0; 6];
            for _ in 0..12 {
                let (u, v, w) = (rnd() - 0.5, rnd() - 0.5, rnd() - 0.5);
                let p = match kind {
                    0..=2 => [u, v, 0.02 * w * kind as f64],
                    3 => [u, 0.0, 0.0],
                    4 => [u, v, w],
                    5 => [u, 0.5 * v + 1e-7 * w, 0.5 * v],
                    _ => [u, u * 0.3 + 1e-3 * v, 0.7 * v - 0.2 * w],
                };
                let p = [p[0] * scale, p[1] * scale, p[2] * scale];
                let terms = [
                    p[0] * p[0],
                    p[0] * p[1],
                    p[0] * p[2],
                    p[1] * p[1],
                    p[1] * p[2],
                    p[2] * p[2],
                ];
                for (c, t) in c.iter_mut().zip(terms) {
                    *c += t;
                }
            }
            out.push(c);
        }
        // Symmetric under swapping y and z: two of the cross products are
        // each other's mirror image, of equal length in many of them (the
        // first of equals is taken).
        for _ in 0..1000 {
            let (b, d) = (0.3 * rnd(), 0.5 * rnd());
            out.push([1.0 + rnd(), b, b, 1.0 + rnd(), d, 0.0]);
            let c = out.last_mut().unwrap();
            c[5] = c[3];
        }
        out.extend([
            [0.0; 6],
            [1.0, 0.0, 0.0, 1.0, 0.0, 1.0],
            [f64::NAN, 0.0, 0.0, 1.0, 0.0, 1.0],
            [1.0, f64::INFINITY, 0.0, 1.0, 0.0, 1.0],
            [1e-300, 0.0, 0.0, 1e-300, 0.0, 0.0],
            [2.0, 0.0, 0.0, 1.0, 0.0, 1.0],
        ]);
        out
    }

    #[test]
    fn four_lanes_give_the_bits_of_the_scalar_decomposition() {
        require(Isa::Avx2);
        let m = matrices();
        let bits = |e: Option<Eigen3>| {
            e.map(|e| {
                (
                    e.values.map(f64::to_bits),
                    e.smallest_vector.map(f64::to_bits),
                )
            })
        };
        let (mut common, mut total) = (0, 0);
        // Every matrix in every lane.
        for shift in 0..4 {
            for q in m[shift..].chunks_exact(4) {
                let quad = [&q[0], &q[1], &q[2], &q[3]];
                // SAFETY: the CPU has AVX2 (required above).
                let got = unsafe { sym3_eigen4(quad) };
                // SAFETY: as above.
                let (ok, _) = unsafe { common_path(quad) };
                common += ok.count_ones() as usize;
                total += 4;
                for l in 0..4 {
                    assert_eq!(bits(got[l]), bits(sym3_eigen(quad[l])), "{:?}", quad[l]);
                }
            }
        }
        // Most matrices take the lanes' path, not all.
        assert!(common > total / 2 && common < total, "{common} of {total}");
    }
}
