//! Step 1b: the range component `p_i^r = (n_i, H_i)` and its bandwidths.
//!
//! PCA of `N_k(i) ∪ {i}`: covariance `C_i` (Eq. 5), normal `n_i` = the
//! eigenvector of the smallest eigenvalue (Eq. 6), surface variation
//! `H_i = l1 / (l1 + l2 + l3)` (Eq. 7). The range bandwidths `h^r`
//! (Step 1 of the paper's Sect. 3.3): the mean over the cloud of `L∞^i`.
//!
//! The sums of Eq. 5 and the largest differences behind `L∞^i` are written
//! here one neighbour at a time; `range/avx2.rs` does them four neighbours
//! at a time, with the same bits.

#[cfg(target_arch = "x86_64")]
mod avx2;

use super::geom::{self, Sym3, Vec3};
use super::neighbors::KnnGraph;
use super::simd::{self, Isa};
use rayon::prelude::*;

/// The range part of a generalised point: an unsigned unit normal and the
/// surface variation.
///
/// `repr(C)`: four `f64` in the order `n[0], n[1], n[2], h`, which the
/// vectorised loops load as one row of four lanes (see
/// `simd::avx2::rows4`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct Range {
    /// Unit normal, sign arbitrary.
    pub n: Vec3,
    /// Surface variation in `[0, 1/3]`; 0 for a degenerate neighbourhood.
    pub h: f64,
}

/// Range bandwidths `h^r = (h_n, h_H)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bandwidth {
    /// For normals: differences `|n_a - n_b|` are divided by this.
    pub normal: f64,
    /// For surface variation.
    pub curvature: f64,
}

impl Bandwidth {
    /// `rho(a, b)²`: the squared range distance of Eq. 8,
    /// `|p^r - q^r|² / h^r²`, with one bandwidth per component:
    /// `|n_a - n_b|² / h_n² + (H_a - H_b)² / h_H²`. A normal and a
    /// curvature differ in scale, so a single `h^r` could not weigh both
    /// (the paper too gives two, `h^r = (h_1^r, h_2^r)`). `b`'s normal is
    /// sign-aligned to `a`'s first: PCA normals have no sign. (See
    /// docs/method.md.)
    #[inline]
    pub fn rho2(&self, a: &Range, b: &Range) -> f64 {
        let nb = geom::aligned(b.n, a.n);
        let dn2 = geom::dist2(a.n, nb);
        let dh = a.h - b.h;
        dn2 / (self.normal * self.normal) + dh * dh / (self.curvature * self.curvature)
    }
}

impl Range {
    /// The four values as one row, in memory order.
    #[inline(always)]
    pub(crate) fn as_row(&self) -> &[f64; 4] {
        // SAFETY: `repr(C)` with four `f64` fields and no padding: the
        // same layout as `[f64; 4]`, and the same alignment (8).
        unsafe { &*(self as *const Range as *const [f64; 4]) }
    }
}

/// PCA over a set of points given by a centre and its neighbours: returns
/// the range and the covariance's eigenvalues (ascending).
pub fn pca(positions: &[Vec3], centre: usize, neighbors: &[u32]) -> (Range, [f64; 3]) {
    let (r, ev, _) = pca_and_spacing(Isa::detect(), positions, centre, neighbors);
    (r, ev)
}

/// The sums over a neighbourhood, with `d = q - v_i`: `Σ d`, the upper
/// triangle of `Σ d d^T` and `Σ |d|`.
///
/// The neighbour in slot `s` is added to lane `s % 4` of each sum, and the
/// four lanes are added as `(l0 + l1) + (l2 + l3)` at the end: a fixed order
/// given by the slots alone (so the same bits in every tile and thread),
/// which four-lane vector code follows exactly. `|d|² = (x² + y²) + z²`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Sums {
    s1: [f64; 3],
    s2: [f64; 6],
    dist: f64,
}

#[inline(always)]
fn sums(isa: Isa, positions: &[Vec3], o: Vec3, neighbors: &[u32]) -> Sums {
    match isa {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected (or
        // listed as available) on a CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::sums(positions, o, neighbors) },
        _ => sums_lanes(positions, o, neighbors),
    }
}

/// The ten sums of [`Sums`], each added up from its lanes
/// ([`simd::sum_lanes`]).
#[inline(always)]
fn sums_of_totals(t: [f64; 10]) -> Sums {
    Sums {
        s1: [t[0], t[1], t[2]],
        s2: [t[3], t[4], t[5], t[6], t[7], t[8]],
        dist: t[9],
    }
}

/// [`Sums`] one neighbour at a time, into its lane.
#[inline(always)]
fn sums_lanes(positions: &[Vec3], o: Vec3, neighbors: &[u32]) -> Sums {
    let mut l = [[0.0f64; 4]; 10];
    for (s, &j) in neighbors.iter().enumerate() {
        let d = geom::sub(positions[j as usize], o);
        let (xx, yy, zz) = (d[0] * d[0], d[1] * d[1], d[2] * d[2]);
        let terms = [
            d[0],
            d[1],
            d[2],
            xx,
            d[0] * d[1],
            d[0] * d[2],
            yy,
            d[1] * d[2],
            zz,
            ((xx + yy) + zz).sqrt(),
        ];
        for (acc, t) in l.iter_mut().zip(terms) {
            acc[s % 4] += t;
        }
    }
    sums_of_totals(simd::sum_lanes(l))
}

/// [`pca`] and the mean distance from the centre to its neighbours, from
/// one read of the neighbours' positions (they are the cache misses).
#[inline(always)]
fn pca_and_spacing(
    isa: Isa,
    positions: &[Vec3],
    centre: usize,
    neighbors: &[u32],
) -> (Range, [f64; 3], f64) {
    let (c, spacing) = covariance_and_spacing(isa, positions, centre, neighbors);
    let (r, ev) = range_of_covariance(&c);
    (r, ev, spacing)
}

/// The covariance `C_i` of Eq. 5 and the mean distance from the centre to
/// its neighbours.
#[inline(always)]
fn covariance_and_spacing(
    isa: Isa,
    positions: &[Vec3],
    centre: usize,
    neighbors: &[u32],
) -> (Sym3, f64) {
    let count = (neighbors.len() + 1) as f64;
    // Centre on v_i before summing: the covariance of points that are far
    // from the origin loses digits otherwise. With d = q - v_i (0 for v_i
    // itself), Eq. 5's C_i = Σ (d - d̄)(d - d̄)^T = Σ d d^T - count d̄ d̄^T:
    // one pass. The neighbourhood's mean offset is at most its radius, so
    // the subtraction costs no more than a digit.
    let o = positions[centre];
    let Sums { s1, s2, dist } = sums(isa, positions, o, neighbors);
    let spacing = if neighbors.is_empty() {
        0.0
    } else {
        dist / neighbors.len() as f64
    };
    let m = geom::scale(s1, 1.0 / count);
    let c: Sym3 = [
        s2[0] - count * m[0] * m[0],
        s2[1] - count * m[0] * m[1],
        s2[2] - count * m[0] * m[2],
        s2[3] - count * m[1] * m[1],
        s2[4] - count * m[1] * m[2],
        s2[5] - count * m[2] * m[2],
    ];
    (c, spacing)
}

/// [`range_of_covariance`] of each of `c` into `out`, four at a time on
/// AVX2 (the same bits: see `geom/avx2.rs`). One thread, a 500 k-point
/// sphere at k = 12: the range step took 0.110–0.129 s with one matrix at a
/// time, 0.059–0.066 s four at a time.
#[inline(always)]
fn ranges_of_covariances(isa: Isa, c: &[Sym3], out: &mut [Range]) {
    let done = match isa {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected (or
        // listed as available) on a CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::ranges_of_covariances(c, out) },
        _ => 0,
    };
    for (out, c) in out[done..].iter_mut().zip(&c[done..]) {
        *out = range_of_covariance(c).0;
    }
}

/// The range `(n_i, H_i)` (Eqs. 6, 7) and the eigenvalues of a covariance.
#[inline(always)]
fn range_of_covariance(c: &Sym3) -> (Range, [f64; 3]) {
    range_of_eigen(geom::sym3_eigen(c))
}

/// [`range_of_covariance`] from the covariance's eigen-decomposition.
#[inline(always)]
fn range_of_eigen(e: Option<geom::Eigen3>) -> (Range, [f64; 3]) {
    match e {
        Some(e) => {
            let [l1, l2, l3] = e.values;
            let total = l1 + l2 + l3;
            // Eq. 7; a degenerate (all-identical) neighbourhood has H = 0.
            let h = if total > 0.0 { l1 / total } else { 0.0 };
            (
                Range {
                    n: e.smallest_vector, // Eq. 6
                    h,
                },
                e.values,
            )
        }
        None => (
            Range {
                n: [0.0, 0.0, 1.0],
                h: 0.0,
            },
            [0.0; 3],
        ),
    }
}

/// Step 1 for every point of the region: `p_i^r` from the current positions.
pub fn estimate(positions: &[Vec3], graph: &KnnGraph) -> Vec<Range> {
    (0..positions.len())
        .into_par_iter()
        .map(|i| pca(positions, i, graph.of(i)).0)
        .collect()
}

/// [`estimate`] and [`mean_neighbor_distance`] together, with the same
/// results, reading each neighbourhood once.
pub fn estimate_with_spacing(positions: &[Vec3], graph: &KnnGraph) -> (Vec<Range>, Vec<f64>) {
    estimate_with_spacing_on(Isa::detect(), positions, graph)
}

/// [`estimate_with_spacing`] with the sums compiled for `isa`, which must
/// be one of [`Isa::available`]. The results are the same for every `isa`.
pub fn estimate_with_spacing_on(
    isa: Isa,
    positions: &[Vec3],
    graph: &KnnGraph,
) -> (Vec<Range>, Vec<f64>) {
    estimate_with_spacing_of_first(isa, positions, graph, positions.len())
}

/// [`estimate_with_spacing_on`] for the first `upto` points; the later
/// ones get a default range and spacing 0 (a region's halo points far from
/// its interior, whose ranges no kept result reads).
pub fn estimate_with_spacing_of_first(
    isa: Isa,
    positions: &[Vec3],
    graph: &KnnGraph,
    upto: usize,
) -> (Vec<Range>, Vec<f64>) {
    assert!(Isa::available().contains(&isa), "{isa:?} not available");
    let n = positions.len();
    let upto = upto.min(n);
    let mut ranges = vec![Range::default(); n];
    let mut spacing = vec![0.0; n];
    ranges[..upto]
        .par_chunks_mut(EIGEN_RUN)
        .zip(spacing[..upto].par_chunks_mut(EIGEN_RUN))
        .enumerate()
        .for_each(|(chunk, (ranges, spacing))| {
            // The covariances of a run of points first, then their
            // eigen-decompositions: those are chains of divisions and
            // square roots, and one after another, with no gathers of
            // neighbours between them, the CPU overlaps them.
            let first = chunk * EIGEN_RUN;
            let mut c = [[0.0; 6]; EIGEN_RUN];
            for (j, (c, s)) in c.iter_mut().zip(spacing.iter_mut()).enumerate() {
                let i = first + j;
                (*c, *s) = covariance_and_spacing(isa, positions, i, graph.of(i));
            }
            ranges_of_covariances(isa, &c[..ranges.len()], ranges);
        });
    (ranges, spacing)
}

/// Points per run of [`estimate_with_spacing_on`].
const EIGEN_RUN: usize = 64;

/// Mean distance from each point to its neighbours at the current
/// positions: the local point spacing that scales every spatial default.
pub fn mean_neighbor_distance(positions: &[Vec3], graph: &KnnGraph) -> Vec<f64> {
    let isa = Isa::detect();
    (0..positions.len())
        .into_par_iter()
        .map(|i| {
            let nb = graph.of(i);
            if nb.is_empty() {
                return 0.0;
            }
            // The sum of `pca_and_spacing`'s, in its order: the same bits.
            sums(isa, positions, positions[i], nb).dist / nb.len() as f64
        })
        .collect()
}

/// Fixed-point scale for the exact accumulation of bandwidth statistics: a
/// sum of integers does not depend on the order it is taken in, so the
/// bandwidth is the same whichever way the cloud is split into tiles.
const FIXED_POINT: f64 = (1u64 << 40) as f64;

/// `(x · FIXED_POINT).round() as u128`, without the two library calls
/// (`round`, and the float-to-u128 conversion) where the product is below
/// 2^52: there, truncating to u64 and the fraction left are exact, and
/// rounding half away from zero is adding 1 from a fraction of one half.
/// (The two calls were half the cost of the bandwidth terms.)
#[inline(always)]
fn fixed_point(x: f64) -> u128 {
    let v = x * FIXED_POINT;
    if (0.0..4_503_599_627_370_496.0).contains(&v) {
        let t = v as u64;
        (t + u64::from(v - t as f64 >= 0.5)) as u128
    } else {
        v.round() as u128
    }
}

/// The neighbourhood size the paper's automatic bandwidth rule is
/// calibrated at.
pub const PAPER_K: usize = 12;

/// The per-point terms of the automatic bandwidth (Step 1 of the paper):
/// `L∞^i`, the largest difference of the range vector to a spatial
/// neighbour, per component, summed exactly over the points selected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BandwidthSum {
    normal: u128,
    curvature: u128,
    count: u64,
}

impl BandwidthSum {
    /// Adds the terms of the points `selected` (local indices).
    pub fn accumulate(
        ranges: &[Range],
        graph: &KnnGraph,
        selected: impl ParallelIterator<Item = usize>,
    ) -> BandwidthSum {
        Self::accumulate_on(Isa::detect(), ranges, graph, selected)
    }

    /// [`BandwidthSum::accumulate`] with the per-neighbour loop compiled for
    /// `isa`, which must be one of [`Isa::available`]. The sum is the same
    /// for every `isa`.
    pub fn accumulate_on(
        isa: Isa,
        ranges: &[Range],
        graph: &KnnGraph,
        selected: impl ParallelIterator<Item = usize>,
    ) -> BandwidthSum {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        selected
            .map(|i| {
                let (dn2, dh) = largest_differences_on(isa, ranges, i, graph.of(i));
                // The largest |n_i - n_j| is the root of the largest square
                // (sqrt is monotonic and correctly rounded: the same bits,
                // one root per point instead of one per neighbour).
                let dn = dn2.sqrt();
                BandwidthSum {
                    normal: fixed_point(dn),
                    curvature: fixed_point(dh),
                    count: 1,
                }
            })
            .reduce(BandwidthSum::default, BandwidthSum::merge)
    }

    fn normal_scale(&self, k: usize) -> f64 {
        (PAPER_K as f64 / k.max(1) as f64).sqrt().min(1.0)
    }

    /// Number of points whose terms are in the sum.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The sum of two partial sums (associative and commutative).
    pub fn merge(self, other: BandwidthSum) -> BandwidthSum {
        BandwidthSum {
            normal: self.normal + other.normal,
            curvature: self.curvature + other.curvature,
            count: self.count + other.count,
        }
    }

    /// `h^r` = the mean of `L∞^i` for a neighbourhood of `k` points, floored
    /// so that a perfectly flat or perfectly uniform cloud does not divide
    /// by zero.
    ///
    /// The largest normal difference over a neighbourhood grows with the
    /// neighbourhood's radius, that is with `√k`; the paper calibrated the
    /// rule at k = 12 (Sect. 3.3 and Fig. 9 use k = 10–30). For larger k the
    /// normal bandwidth is scaled by `√(12 / k)` so that it keeps the width
    /// the paper's neighbourhood would give. On the fandisk cases (README)
    /// the unscaled rule at k = 64 gives a bandwidth about twice too wide:
    /// the mean shift stops telling the two sides of an edge apart.
    pub fn bandwidth(&self, k: usize) -> Bandwidth {
        let mean = |s: u128| {
            if self.count == 0 {
                0.0
            } else {
                s as f64 / FIXED_POINT / self.count as f64
            }
        };
        Bandwidth {
            normal: (self.normal_scale(k) * mean(self.normal)).max(1e-3),
            curvature: mean(self.curvature).max(1e-4),
        }
    }
}

/// `L∞^i` before the root: the largest `|n_i - n_j|²` (normals
/// sign-aligned) and the largest `|H_i - H_j|` over the neighbours `nb`.
#[inline(always)]
fn largest_differences_on(isa: Isa, ranges: &[Range], i: usize, nb: &[u32]) -> (f64, f64) {
    match isa {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected (or
        // listed as available) on a CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::largest_differences(ranges, i, nb) },
        _ => largest_differences(ranges, &ranges[i], nb, (0.0, 0.0)),
    }
}

/// [`largest_differences_on`] one neighbour at a time, from the maxima
/// `start`.
#[inline(always)]
fn largest_differences(ranges: &[Range], ri: &Range, nb: &[u32], start: (f64, f64)) -> (f64, f64) {
    let (mut dn2, mut dh) = start;
    for &j in nb {
        let rj = &ranges[j as usize];
        dn2 = dn2.max(geom::norm2(geom::sub(ri.n, geom::aligned(rj.n, ri.n))));
        dh = dh.max((ri.h - rj.h).abs());
    }
    (dn2, dh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pca_of_an_exact_plane() {
        // A tilted plane through (1e6, 1e6, 0): far from the origin on purpose.
        let n_true = geom::normalized([1.0, 2.0, 2.0]).unwrap();
        let u = geom::normalized(geom::cross(n_true, [1.0, 0.0, 0.0])).unwrap();
        let v = geom::cross(n_true, u);
        let o = [1e6, 1e6, 0.0];
        let mut pts = vec![o];
        for a in -2..=2 {
            for b in -2..=2 {
                if a != 0 || b != 0 {
                    pts.push(geom::add(
                        o,
                        geom::add(
                            geom::scale(u, a as f64 * 0.1),
                            geom::scale(v, b as f64 * 0.1),
                        ),
                    ));
                }
            }
        }
        let nb: Vec<u32> = (1..pts.len() as u32).collect();
        let (r, ev) = pca(&pts, 0, &nb);
        assert!(geom::dot(r.n, n_true).abs() > 1.0 - 1e-12, "{:?}", r.n);
        assert!(r.h < 1e-12, "H = {}", r.h);
        assert!(ev[0] < 1e-12 * ev[2]);
    }

    #[test]
    fn pca_on_a_sphere_gives_radial_normals_and_growing_variation() {
        // Points on a unit sphere around the north pole: the normal is the
        // radius; H grows with the patch's angular size.
        let patch = |half_angle: f64| {
            let mut pts = vec![[0.0, 0.0, 1.0]];
            for ring in 1..=3 {
                let t = half_angle * ring as f64 / 3.0;
                for s in 0..8 {
                    let p = s as f64 * std::f64::consts::PI / 4.0;
                    pts.push([t.sin() * p.cos(), t.sin() * p.sin(), t.cos()]);
                }
            }
            let nb: Vec<u32> = (1..pts.len() as u32).collect();
            pca(&pts, 0, &nb).0
        };
        let small = patch(0.05);
        let large = patch(0.3);
        assert!(small.n[2].abs() > 1.0 - 1e-9);
        assert!(large.n[2].abs() > 1.0 - 1e-9);
        assert!(
            small.h > 0.0 && small.h < large.h,
            "{} {}",
            small.h,
            large.h
        );
        // For a spherical cap of half-angle t, H ≈ t²/16 for small t.
        assert!(
            (large.h / (0.3f64 * 0.3 / 16.0) - 1.0).abs() < 0.5,
            "{}",
            large.h
        );
    }

    #[test]
    fn fused_estimate_equals_the_separate_ones() {
        let pts: Vec<Vec3> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                [t.sin() * 3.0, t.cos() * 2.0, (t * 0.1).sin()]
            })
            .collect();
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let g = KnnGraph::build(&pts, &ids, 12);
        let (r, s) = estimate_with_spacing(&pts, &g);
        assert_eq!(r, estimate(&pts, &g));
        assert_eq!(s, mean_neighbor_distance(&pts, &g));
        // Far from the origin, as a tile's points can be; neighbourhoods of
        // every length modulo 4: the same bits on every Isa.
        let far: Vec<Vec3> = pts
            .iter()
            .map(|p| geom::add(*p, [4.0e5, -3.0e5, 1.0e3]))
            .collect();
        for k in [1, 6, 12, 13, 15] {
            let g = KnnGraph::build(&far, &ids, k);
            let want = estimate_with_spacing_on(Isa::Baseline, &far, &g);
            for isa in simd::isas_under_test() {
                assert_eq!(
                    estimate_with_spacing_on(isa, &far, &g),
                    want,
                    "{isa:?} k = {k}"
                );
            }
        }
    }

    #[test]
    fn degenerate_neighbourhoods() {
        let pts = vec![[1.0, 2.0, 3.0]; 5];
        let (r, _) = pca(&pts, 0, &[1, 2, 3, 4]);
        assert_eq!(r.h, 0.0);
        assert!((geom::norm(r.n) - 1.0).abs() < 1e-12);
        // Collinear points: any normal perpendicular to the line is valid.
        let line: Vec<Vec3> = (0..6).map(|i| [i as f64, 0.0, 0.0]).collect();
        let (r, _) = pca(&line, 0, &[1, 2, 3, 4, 5]);
        assert!(r.n[0].abs() < 1e-9 && (geom::norm(r.n) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bandwidth_terms_are_the_same_on_every_isa() {
        let mut rnd = crate::core::test_rng::unit(5);
        let n = 3000usize;
        let ranges: Vec<Range> = (0..n)
            .map(|i| Range {
                n: geom::normalized([rnd() - 0.5, rnd() - 0.5, rnd() - 0.5]).unwrap(),
                h: if i % 101 == 0 { f64::NAN } else { rnd() / 3.0 },
            })
            .collect();
        for k in [1usize, 4, 13, 68] {
            let graph = KnnGraph {
                k,
                neighbors: (0..n * k).map(|_| (rnd() * n as f64) as u32).collect(),
                radius2: vec![0.0; n],
            };
            // The reference: the scalar loop on every point.
            let want =
                BandwidthSum::accumulate_on(Isa::Baseline, &ranges, &graph, (0..n).into_par_iter());
            assert_eq!(want.count(), n as u64);
            for isa in simd::isas_under_test() {
                let got = BandwidthSum::accumulate_on(isa, &ranges, &graph, (0..n).into_par_iter());
                assert_eq!(got, want, "{isa:?}, k = {k}");
            }
        }
    }

    #[test]
    fn fixed_point_rounds_as_round_does() {
        let ulp_steps =
            |x: f64| (-3i64..=3).map(move |d| f64::from_bits((x.to_bits() as i64 + d) as u64));
        let mut xs: Vec<f64> = vec![
            0.0,
            -0.0,
            -1e-30,
            f64::NAN,
            f64::INFINITY,
            1e300,
            2.0,
            1.0 / 3.0,
        ];
        // Halves and their neighbours, small and near the 2^52 limit.
        for n in [
            0u64,
            1,
            2,
            7,
            1 << 20,
            (1 << 51) - 1,
            1 << 51,
            (1 << 52) - 1,
            1 << 52,
        ] {
            xs.extend(ulp_steps((n as f64 + 0.5) / FIXED_POINT));
            xs.extend(ulp_steps(n as f64 / FIXED_POINT));
        }
        let mut rnd = crate::core::test_rng::unit(3);
        xs.extend((0..10_000).map(|_| 2.0 * rnd()));
        for x in xs {
            assert_eq!(fixed_point(x), (x * FIXED_POINT).round() as u128, "{x:e}");
        }
    }

    #[test]
    fn rho_is_sign_invariant() {
        let bw = Bandwidth {
            normal: 0.5,
            curvature: 0.1,
        };
        let a = Range {
            n: [0.0, 0.0, 1.0],
            h: 0.02,
        };
        let b = Range {
            n: [0.0, 0.6, 0.8],
            h: 0.05,
        };
        let b_flipped = Range {
            n: [0.0, -0.6, -0.8],
            h: 0.05,
        };
        assert_eq!(bw.rho2(&a, &b), bw.rho2(&a, &b_flipped));
    }
}
