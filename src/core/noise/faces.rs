//! A noise sample's neighbourhood that holds the two faces of a thin part.
//!
//! Where a part is only a few noise σ thick (a plate, a blade, a fin), the
//! ball that holds `N_k0(i)` reaches the other face once `R ≥ 4σ`, and the
//! offsets along the plane's normal are those of two faces: their variance
//! is σ² plus the square of half the faces' distance, not the noise (a
//! thin plate 4σ thick read 1.56 times the true σ, and k0 grew to its
//! largest, 256, chasing it). The offsets are fitted with two Gaussians of
//! one shared variance (expectation–maximisation, a fixed number of
//! rounds in neighbour order, so the same bits in every tile and thread);
//! when two faces explain them clearly better than one, the shared
//! variance is the noise and the neighbours on the centre's face give the
//! spacing. The fit reads only the offsets of `N_k0(i) ∪ {i}`, which the
//! plane fit already reads, so tiles compute it exactly.

/// Rounds of expectation–maximisation.
const ROUNDS: usize = 30;
/// Smallest gain in log-likelihood ratio, `2 (ln L₂ − ln L₁)`, of two
/// faces over one for the two to be taken. With 20 (or the side test's
/// 3.3 deviations below) the estimate's k0 stops growing where the far
/// face is still a small cap of the ball and splits too rarely: a flat
/// plate 4σ thick then read 1.17σ (the unit test's plate).
pub const MIN_LIKELIHOOD_GAIN: f64 = 10.0;
/// Smallest distance of the two faces' means, in their shared deviation:
/// the far face, cut by the ball, is fitted closer than its 4σ.
pub const MIN_SEPARATION: f64 = 2.5;
/// Smallest share of the points on either face: the far face may be a
/// small cap of the ball.
pub const MIN_SHARE: f64 = 0.03;

/// Two faces found in a neighbourhood's offsets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoFaces {
    /// The faces' shared variance along the normal: the noise variance.
    pub variance: f64,
    /// Share, mean and `1 / (2 variance)` of the first face; the second
    /// has the rest of the share and its own mean.
    share: f64,
    means: [f64; 2],
    inv_2var: f64,
    /// Whether the centre (offset 0) is on the first face.
    centre_on_first: bool,
}

impl TwoFaces {
    /// The distance of the two faces' means.
    pub fn separation(&self) -> f64 {
        (self.means[1] - self.means[0]).abs()
    }

    /// The two faces' weighted densities at offset `d`, up to a common
    /// factor.
    #[inline(always)]
    fn densities(&self, d: f64) -> (f64, f64) {
        let [m1, m2] = self.means;
        (
            self.share * (-(d - m1) * (d - m1) * self.inv_2var).exp(),
            (1.0 - self.share) * (-(d - m2) * (d - m2) * self.inv_2var).exp(),
        )
    }

    /// Whether the point at offset `d` is on the centre's face (ties go to
    /// the first face).
    #[inline(always)]
    pub fn on_centre_face(&self, d: f64) -> bool {
        let (a, b) = self.densities(d);
        (a >= b) == self.centre_on_first
    }
}

/// Whether the faces' shared variance has collapsed (or is NaN) against
/// the one face's `var1`: two points alone make a face of no spread.
fn collapsed(variance: f64, var1: f64) -> bool {
    variance.is_nan() || variance <= 1e-30 * var1
}

/// The two faces of the offsets `d` (of the neighbours along the centre's
/// plane normal, measured from the centre, whose own offset 0 is included
/// by the caller), or `None` when one face explains them as well: unless
/// the fit's likelihood gain is at least [`MIN_LIKELIHOOD_GAIN`], the means
/// [`MIN_SEPARATION`] deviations apart and each face [`MIN_SHARE`] of the
/// points. On a single noisy face 0–2 % of the samples split (fandisk,
/// sphere, plane, terrain, organic relief), and the estimate moves by at
/// most 1.1 % (see docs/method.md).
pub fn fit(d: &[f64]) -> Option<TwoFaces> {
    let n = d.len();
    if n < 8 {
        return None;
    }
    let nf = n as f64;
    let mean = d.iter().sum::<f64>() / nf;
    let var1 = d.iter().map(|&x| (x - mean) * (x - mean)).sum::<f64>() / nf;
    if !(var1 > 0.0 && var1.is_finite()) {
        return None;
    }
    // Start from the split at the mean: each side's mean, and the pooled
    // variance about them.
    let (mut n_lo, mut s_lo, mut s_hi) = (0usize, 0.0f64, 0.0f64);
    for &x in d {
        if x < mean {
            n_lo += 1;
            s_lo += x;
        } else {
            s_hi += x;
        }
    }
    if n_lo < 2 || n - n_lo < 2 {
        return None;
    }
    let mut means = [s_lo / n_lo as f64, s_hi / (n - n_lo) as f64];
    let mut share = n_lo as f64 / nf;
    let mut variance = d
        .iter()
        .map(|&x| {
            let m = if x < mean { means[0] } else { means[1] };
            (x - m) * (x - m)
        })
        .sum::<f64>()
        / nf;
    for _ in 0..ROUNDS {
        if collapsed(variance, var1) {
            return None;
        }
        let f = TwoFaces {
            variance,
            share,
            means,
            inv_2var: 0.5 / variance,
            centre_on_first: true,
        };
        let (mut r_sum, mut r_d, mut q_d) = (0.0f64, 0.0f64, 0.0f64);
        let resp = |x: f64| {
            let (a, b) = f.densities(x);
            let t = a + b;
            // Far from both means both densities underflow: the nearer
            // mean takes the point.
            if t > 0.0 {
                a / t
            } else if (x - means[0]).abs() <= (x - means[1]).abs() {
                1.0
            } else {
                0.0
            }
        };
        for &x in d {
            let r = resp(x);
            r_sum += r;
            r_d += r * x;
            q_d += (1.0 - r) * x;
        }
        share = r_sum / nf;
        if !(1e-3..=1.0 - 1e-3).contains(&share) {
            return None;
        }
        let new_means = [r_d / r_sum, q_d / (nf - r_sum)];
        let mut ss = 0.0f64;
        for &x in d {
            let r = resp(x);
            ss += r * (x - new_means[0]) * (x - new_means[0])
                + (1.0 - r) * (x - new_means[1]) * (x - new_means[1]);
        }
        means = new_means;
        variance = ss / nf;
    }
    if collapsed(variance, var1) {
        return None;
    }
    let faces = TwoFaces {
        variance,
        share,
        means,
        inv_2var: 0.5 / variance,
        centre_on_first: true,
    };
    // ln L₂ − ln L₁, the densities' common factor 1/√(2π v) taken out.
    let log_l2 = d
        .iter()
        .map(|&x| {
            let (a, b) = faces.densities(x);
            (a + b).ln()
        })
        .sum::<f64>()
        - 0.5 * nf * variance.ln();
    let log_l1 = -0.5 * nf * (var1.ln() + 1.0);
    let gain = 2.0 * (log_l2 - log_l1);
    let separation = (means[1] - means[0]).abs() / variance.sqrt();
    let taken = gain >= MIN_LIKELIHOOD_GAIN
        && separation >= MIN_SEPARATION
        && share.min(1.0 - share) >= MIN_SHARE;
    taken.then(|| {
        let (a, b) = faces.densities(0.0);
        TwoFaces {
            centre_on_first: a >= b,
            ..faces
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Evenly spaced quantiles of a unit Gaussian (a noise-free sample of
    /// its shape), by bisection on the error function's series.
    fn gaussian_quantiles(n: usize) -> Vec<f64> {
        let cdf = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
        (0..n)
            .map(|i| {
                let p = (i as f64 + 0.5) / n as f64;
                let (mut lo, mut hi) = (-10.0f64, 10.0f64);
                for _ in 0..100 {
                    let mid = 0.5 * (lo + hi);
                    if cdf(mid) < p {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                0.5 * (lo + hi)
            })
            .collect()
    }

    /// The error function (Abramowitz–Stegun 7.1.26, error < 1.5e-7).
    fn erf(x: f64) -> f64 {
        let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
        let y = 1.0
            - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736)
                * t
                + 0.254_829_592)
                * t
                * (-x * x).exp();
        y.copysign(x)
    }

    #[test]
    fn one_gaussian_face_is_not_split() {
        for n in [33, 65, 129, 257] {
            let d: Vec<f64> = gaussian_quantiles(n)
                .iter()
                .map(|&z| 0.3 * z - 0.1)
                .collect();
            assert_eq!(fit(&d), None, "n = {n}");
        }
    }

    #[test]
    fn two_faces_four_deviations_apart_give_the_noise() {
        for n in [64, 128, 256] {
            let q = gaussian_quantiles(n / 2);
            // The centre's face at 0, the other 4σ below it (σ = 0.5).
            let d: Vec<f64> = q
                .iter()
                .map(|&z| 0.5 * z)
                .chain(q.iter().map(|&z| 0.5 * z - 2.0))
                .collect();
            let f = fit(&d).unwrap_or_else(|| panic!("n = {n}: not split"));
            assert!(
                (f.variance.sqrt() / 0.5 - 1.0).abs() < 0.05,
                "n = {n}: {f:?}"
            );
            assert!(f.on_centre_face(0.0) && f.on_centre_face(0.4));
            assert!(!f.on_centre_face(-2.0) && !f.on_centre_face(-1.6));
        }
    }
}
