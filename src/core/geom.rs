//! Small fixed-size math: 3-vectors, the exponentials of the kernel
//! weights, and the symmetric 3×3 eigenproblem behind the PCA of step 1.
//! Portable code only; the SIMD lane helpers are in `simd/`, and the AVX2
//! form of the eigen-decomposition (four matrices at once) in `geom/avx2.rs`.

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;

/// A point or vector in 3D.
pub type Vec3 = [f64; 3];

#[inline]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm2(a: Vec3) -> f64 {
    dot(a, a)
}
#[inline]
pub fn norm(a: Vec3) -> f64 {
    norm2(a).sqrt()
}
#[inline]
pub fn dist2(a: Vec3, b: Vec3) -> f64 {
    norm2(sub(a, b))
}
/// `a` scaled to unit length, or `None` for a (near-)zero vector.
#[inline]
pub fn normalized(a: Vec3) -> Option<Vec3> {
    let l = norm(a);
    (l > 1e-300 && l.is_finite()).then(|| scale(a, 1.0 / l))
}
/// `n` flipped, if needed, so that it agrees with `reference`
/// (`n · reference >= 0`): PCA normals have no sign, so every comparison of
/// two normals goes through this first.
#[inline]
pub fn aligned(n: Vec3, reference: Vec3) -> Vec3 {
    if dot(n, reference) < 0.0 {
        scale(n, -1.0)
    } else {
        n
    }
}

/// `exp(x)` for the kernel weights, `x <= 0`, to a relative error below
/// 1e-11: range reduction `x = k ln 2 + r` and a degree-10 Taylor
/// polynomial of `e^r` on `|r| <= ln 2 / 2`. The kernels evaluate hundreds of
/// exponentials per point per pass and libm's `exp` is a call that does not
/// vectorise; this is plain IEEE arithmetic, so it gives the same bits on
/// every machine. Below `-708` (where `e^x` is subnormal) and for NaN it
/// returns 0.
#[inline]
#[allow(clippy::excessive_precision)] // ln 2 split exactly, as in fdlibm
pub fn exp_weight(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238_2e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52
                                                // Branch-free (selects, not jumps) so that loops over it vectorise.
    let valid = x >= -708.0; // false for NaN too: a weight of nothing
    let x = x.clamp(-708.0, 0.0);
    // Round x / ln 2 to the nearest integer k by adding 1.5 · 2^52: k then
    // sits in the low bits of `shifted`, so no float-to-int conversion
    // (which does not vectorise) is needed to build 2^k.
    let shifted = x * std::f64::consts::LOG2_E + ROUND;
    let k = shifted - ROUND;
    let k_int = shifted.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Horner form of sum r^j / j!, j = 0..=10.
    let mut p = 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // k >= -1022 here, so 2^k is a normal number.
    let v = p * f64::from_bits(((k_int + 1023) as u64) << 52);
    if valid {
        v
    } else {
        0.0
    }
}

/// Constants of [`exp_weight_f32`] and of its form on lanes,
/// [`exp_weight_lanes`](super::simd::exp_weight_lanes).
pub(crate) const EXP_MIN: f32 = -87.0;
#[allow(clippy::excessive_precision)]
pub(crate) const EXP_LN2_HI: f32 = 0.693_359_375; // exact in 9 bits, as in cephes
#[allow(clippy::excessive_precision)]
pub(crate) const EXP_LN2_LO: f32 = -2.121_944_4e-4;
pub(crate) const EXP_ROUND: f32 = 12_582_912.0; // 1.5 · 2^23

/// `exp(x)` in single precision for the kernel weights, `x <= 0`, to a
/// relative error below 4e-7 (a few f32 ulps): the same range reduction as
/// [`exp_weight`] and a degree-7 Taylor polynomial (by Estrin's scheme).
/// The weights only steer
/// means of normals and offsets, so single precision is ample, and it
/// doubles the SIMD lanes on baseline x86-64 (4 f32 against 2 f64 in SSE2).
/// The float-to-int step is `cvttps2dq`, which SSE2 vectorises. Plain IEEE
/// arithmetic (Rust never contracts to FMA), so every machine gives the
/// same bits. Below `-87` (where `e^x` leaves the normal f32 range), for
/// `-∞` and for NaN it returns 0.
#[inline(always)]
#[allow(clippy::excessive_precision)]
pub fn exp_weight_f32(x: f32) -> f32 {
    let valid = x >= EXP_MIN; // false for NaN and -∞: a weight of nothing
    let x = if valid { x } else { EXP_MIN };
    let x = if x > 0.0 { 0.0 } else { x };
    let shifted = x * std::f32::consts::LOG2_E + EXP_ROUND;
    let k = shifted - EXP_ROUND;
    let k_int = shifted.to_bits().wrapping_sub(EXP_ROUND.to_bits()) as i32;
    let r = (x - k * EXP_LN2_HI) - k * EXP_LN2_LO;
    // The degree-7 Taylor polynomial of `e^r` by Estrin's scheme: pairs
    // of terms, then pairs of pairs, three multiply-add levels deep where
    // Horner's rule is seven. The mean shift's steps wait on this chain
    // (one thread, 500 k points at k = 12: 0.248 -> 0.222 s a mean shift).
    let (r2, r4) = (r * r, r * r * (r * r));
    let s0 = (r * (1.0 / 6.0) + 0.5) * r2 + (r + 1.0);
    let s1 = (r * (1.0 / 5_040.0) + 1.0 / 720.0) * r2 + (r * (1.0 / 120.0) + 1.0 / 24.0);
    let p = s1 * r4 + s0;
    // k >= -126 here, so 2^k is a normal number.
    let v = p * f32::from_bits(((k_int + 127) as u32) << 23);
    if valid {
        v
    } else {
        0.0
    }
}

/// A symmetric 3×3 matrix stored as its upper triangle
/// `[a00, a01, a02, a11, a12, a22]`.
pub type Sym3 = [f64; 6];

/// Eigenvalues in ascending order and the unit eigenvector of the smallest.
#[derive(Clone, Copy, Debug)]
pub struct Eigen3 {
    pub values: [f64; 3],
    pub smallest_vector: Vec3,
}

/// Eigen-decomposition of a symmetric positive semi-definite 3×3 matrix.
///
/// The eigenvalues are the roots of the characteristic cubic, the smallest
/// found by Newton's method ([`smallest_cubic_root`]) where it is well
/// separated from the middle one and by the trigonometric solution
/// elsewhere; the eigenvector from cross products of the rows of `A - l1 I`.
/// Where the smallest eigenvalue is (nearly) repeated the cross products
/// vanish and the Jacobi method takes over. Returns `None` for a matrix with
/// non-finite entries.
pub fn sym3_eigen(a: &Sym3) -> Option<Eigen3> {
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    let [a00, a01, a02, a11, a12, a22] = *a;
    let max_abs = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if max_abs == 0.0 {
        return Some(Eigen3 {
            values: [0.0; 3],
            smallest_vector: [0.0, 0.0, 1.0],
        });
    }
    // Work on the scaled matrix so that the cubic is well conditioned.
    let s = 1.0 / max_abs;
    let (b00, b01, b02, b11, b12, b22) = (a00 * s, a01 * s, a02 * s, a11 * s, a12 * s, a22 * s);
    let p1 = b01 * b01 + b02 * b02 + b12 * b12;
    let q = (b00 + b11 + b22) / 3.0;
    let p2 = (b00 - q).powi(2) + (b11 - q).powi(2) + (b22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-12 {
        // A multiple of the identity: every direction is an eigenvector.
        return Some(jacobi_eigen(a));
    }
    let inv_p = 1.0 / p;
    let (c00, c11, c22) = ((b00 - q) * inv_p, (b11 - q) * inv_p, (b22 - q) * inv_p);
    let (c01, c02, c12) = (b01 * inv_p, b02 * inv_p, b12 * inv_p);
    let det_c = c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02)
        + c02 * (c01 * c12 - c11 * c02);
    let r = (det_c / 2.0).clamp(-1.0, 1.0);
    // The eigenvalues of C = (B - q I) / p are the roots `β` of
    // `β³ - 3β - 2r = 0`, all in [-2, 2]; `λ = q + p β`.
    let (beta1, beta3) = match smallest_cubic_root(r) {
        Some(b1) => {
            // The other two roots add up to -β1 (C has trace 0) and
            // multiply to β1² - 3 (the coefficient of β): their difference
            // is √(12 - 3 β1²).
            let d = (12.0 - 3.0 * b1 * b1).max(0.0).sqrt();
            (b1, 0.5 * (d - b1))
        }
        None => {
            let phi = r.acos() / 3.0;
            (
                2.0 * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos(),
                2.0 * phi.cos(),
            )
        }
    };
    let l3 = q + p * beta3;
    let l1 = q + p * beta1;
    let l2 = 3.0 * q - l1 - l3;

    // Gap between the two smallest eigenvalues, relative to the spread.
    if (l2 - l1) < 1e-6 * (l3 - l1).max(1e-300) {
        return Some(jacobi_eigen(a));
    }
    let r0 = [b00 - l1, b01, b02];
    let r1 = [b01, b11 - l1, b12];
    let r2 = [b02, b12, b22 - l1];
    let candidates = [cross(r0, r1), cross(r0, r2), cross(r1, r2)];
    let (mut best, mut best_n2) = (candidates[0], norm2(candidates[0]));
    for c in &candidates[1..] {
        let n2 = norm2(*c);
        if n2 > best_n2 {
            best = *c;
            best_n2 = n2;
        }
    }
    if best_n2 < 1e-20 {
        return Some(jacobi_eigen(a));
    }
    let v = scale(best, 1.0 / best_n2.sqrt());
    Some(Eigen3 {
        values: [l1.max(0.0) * max_abs, l2.max(0.0) * max_abs, l3 * max_abs],
        smallest_vector: v,
    })
}

/// The smallest root of `β³ - 3β - 2r` (`r ∈ [-1, 1]`), by Newton's method,
/// where it is below -1.1 (well apart from the middle root); `None` where
/// it is not, or the iteration did not settle.
///
/// The trigonometric solution `2 cos(acos(r) / 3 + 2π/3)` costs two calls of
/// `cos` and one of `acos`, most of the eigen-decomposition and a fifth of
/// step 1. On a surface the smallest eigenvalue is well apart (the plane's
/// `r = -1` gives the roots -2, 1, 1), and there Newton is a few
/// multiplications: `f(β) = β³ - 3β - 2r` is increasing and concave left of
/// -1, so the iterates from a point left of the root rise to it without
/// overshooting, quadratically. The first iterate from -2 (`f(-2) = -2 - 2r`,
/// `f'(-2) = 9`) is taken in closed form. Left of -1.1, `f'' / 2f'` is
/// below 10, so once a step is below 1e-9 the error left is below 1e-17:
/// under the rounding of `β`. The trigonometric solution is no more exact
/// (it rounds in `acos` and `cos`), so either gives the eigenvalues to the
/// last digit or two.
#[inline]
pub fn smallest_cubic_root(r: f64) -> Option<f64> {
    let mut b = -2.0 + (2.0 + 2.0 * r) / 9.0;
    for _ in 0..12 {
        if b > -1.1 {
            return None;
        }
        let f = (b * b - 3.0) * b - 2.0 * r;
        let step = f / (3.0 * (b * b - 1.0));
        b -= step;
        if step.abs() < 1e-9 {
            return (b <= -1.1).then_some(b);
        }
    }
    None
}

/// Cyclic Jacobi eigen-decomposition: slower than the closed form but exact
/// for repeated eigenvalues. Ties between equal eigenvalues are resolved by
/// the fixed sweep order, so the result is deterministic.
pub fn jacobi_eigen(a: &Sym3) -> Eigen3 {
    let mut m = [[a[0], a[1], a[2]], [a[1], a[3], a[4]], [a[2], a[4], a[5]]];
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = m[0][1].abs() + m[0][2].abs() + m[1][2].abs();
        let diag = m[0][0].abs() + m[1][1].abs() + m[2][2].abs();
        if off <= 1e-15 * diag || off == 0.0 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if m[p][q] == 0.0 {
                continue;
            }
            let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (mkp, mkq) = (m[k][p], m[k][q]);
                m[k][p] = c * mkp - s * mkq;
                m[k][q] = s * mkp + c * mkq;
            }
            for k in 0..3 {
                let (mpk, mqk) = (m[p][k], m[q][k]);
                m[p][k] = c * mpk - s * mqk;
                m[q][k] = s * mpk + c * mqk;
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| m[i][i].total_cmp(&m[j][j]));
    let col = order[0];
    Eigen3 {
        values: [
            m[order[0]][order[0]].max(0.0),
            m[order[1]][order[1]].max(0.0),
            m[order[2]][order[2]],
        ],
        smallest_vector: [v[0][col], v[1][col], v[2][col]],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat_vec(a: &Sym3, x: Vec3) -> Vec3 {
        [
            a[0] * x[0] + a[1] * x[1] + a[2] * x[2],
            a[1] * x[0] + a[3] * x[1] + a[4] * x[2],
            a[2] * x[0] + a[4] * x[1] + a[5] * x[2],
        ]
    }

    fn check(a: Sym3) {
        let e = sym3_eigen(&a).unwrap();
        let j = jacobi_eigen(&a);
        let scale_ = a.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        for k in 0..3 {
            assert!(
                (e.values[k] - j.values[k]).abs() <= 1e-9 * scale_,
                "{a:?}: {:?} vs {:?}",
                e.values,
                j.values
            );
        }
        let v = e.smallest_vector;
        assert!((norm(v) - 1.0).abs() < 1e-9);
        let av = mat_vec(&a, v);
        let resid = norm(sub(av, scale(v, e.values[0])));
        assert!(resid <= 1e-7 * scale_, "{a:?}: residual {resid}");
    }

    #[test]
    fn diagonal_and_rotated_matrices() {
        check([3.0, 0.0, 0.0, 2.0, 0.0, 1.0]);
        check([1.0, 0.0, 0.0, 1.0, 0.0, 1e-9]);
        check([2.0, 1.0, 0.0, 2.0, 0.0, 5.0]);
        check([1.0, 0.5, 0.25, 1.0, 0.5, 1.0]);
        check([1e6, 3.0, -2.0, 1e6, 1.0, 4e-3]);
        // Repeated smallest eigenvalue: falls back to Jacobi.
        check([1.0, 0.0, 0.0, 1.0, 0.0, 5.0]);
        check([2.0, 0.0, 0.0, 2.0, 0.0, 2.0]);
    }

    #[test]
    fn random_matrices_agree_with_jacobi() {
        let mut unit = crate::core::test_rng::unit(12345);
        let mut next = || unit() - 0.5;
        for _ in 0..2000 {
            // Random PSD matrix B^T B.
            let b: [[f64; 3]; 3] = [
                [next(), next(), next()],
                [next(), next(), next()],
                [next(), next(), next()],
            ];
            let mut a = [0.0; 6];
            let idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
            for (slot, (i, j)) in idx.iter().enumerate() {
                a[slot] = (0..3).map(|r| b[r][*i] * b[r][*j]).sum();
            }
            check(a);
        }
    }

    /// Newton's smallest root of the characteristic cubic is the
    /// trigonometric solution's to rounding, and takes over on every
    /// surface-like spectrum.
    #[test]
    fn newton_root_is_the_trigonometric_one() {
        let mut worst = 0.0f64;
        let mut newton = 0;
        for i in 0..=200_000 {
            let r = -1.0 + 2.0 * i as f64 / 200_000.0;
            let trig = 2.0 * ((r.acos() / 3.0) + 2.0 * std::f64::consts::FRAC_PI_3).cos();
            if let Some(b) = smallest_cubic_root(r) {
                newton += 1;
                worst = worst.max((b - trig).abs());
                let f = (b * b - 3.0) * b - 2.0 * r;
                assert!(f.abs() < 1e-14, "r = {r}: f = {f}");
            } else {
                assert!(
                    trig > -1.1 - 1e-6,
                    "r = {r}: {trig} left to the trigonometric path"
                );
            }
        }
        assert!(worst < 1e-14, "largest difference {worst}");
        // The smallest root is below -1.1 for r < (3·1.1 - 1.1³) / 2 =
        // 0.9845: 99.2 % of the range.
        assert!(newton > 200_000 * 99 / 100, "{newton}");
        assert_eq!(smallest_cubic_root(-1.0), Some(-2.0));
    }

    #[test]
    fn exp_weight_matches_std_exp() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -(i as f64) * 708.0 / 200_000.0;
            let rel = (exp_weight(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 1e-11, "worst relative error {worst}");
        assert_eq!(exp_weight(0.0), 1.0);
        assert_eq!(exp_weight(-1000.0), 0.0);
        assert_eq!(exp_weight(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp_weight(f64::NAN), 0.0);
    }

    #[test]
    fn exp_weight_f32_matches_std_exp() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -(i as f32) * 87.0 / 200_000.0;
            let e = (x as f64).exp();
            let rel = (exp_weight_f32(x) as f64 - e).abs() / e;
            worst = worst.max(rel);
        }
        assert!(worst < 4e-7, "worst relative error {worst}");
        assert_eq!(exp_weight_f32(0.0), 1.0);
        assert_eq!(exp_weight_f32(1.0), 1.0);
        assert_eq!(exp_weight_f32(-100.0), 0.0);
        assert_eq!(exp_weight_f32(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_weight_f32(f32::NAN), 0.0);
    }

    #[test]
    fn zero_and_non_finite() {
        assert_eq!(sym3_eigen(&[0.0; 6]).unwrap().values, [0.0; 3]);
        assert!(sym3_eigen(&[f64::NAN, 0.0, 0.0, 1.0, 0.0, 1.0]).is_none());
    }
}
