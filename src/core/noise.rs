//! Beyond the paper: the noise level and point spacing estimated from the
//! data, and the neighbourhood size and pass count chosen from them.
//!
//! When the noise exceeds the point spacing, a small neighbourhood sees a
//! thick slab instead of a surface and cannot denoise it; the neighbourhood
//! has to grow with the noise-to-spacing ratio (see docs/method.md).
//!
//! Estimate: for a fixed, index-defined sample of points, fit a plane (PCA)
//! to `N_k0(i) ∪ {i}`. The variance along the normal, `l1 / (k0 + 1)`,
//! estimates the noise variance `σ²`; the largest in-plane distance to a
//! neighbour, `R`, gives the spacing `s = R √(π / k0)` (k0 points on a disk
//! of radius R). The medians over the sample are robust to edges and
//! outliers. The estimate is trusted once the neighbourhood is wide compared
//! with the noise (`R ≥ 4σ`); until then k0 grows. The largest in-plane
//! distance is taken four neighbours at a time on AVX2 (`noise/avx2.rs`).
//! Where the neighbourhood holds both faces of a thin part, the offsets
//! along the normal are fitted with two faces (`noise/faces.rs`): their
//! shared deviation is `σ_i`, the centre's face alone gives `s_i`.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod faces;

use super::geom::{self, Vec3};
use super::neighbors::{KnnGraph, NeighborIndex};
use super::range;
use super::simd::Isa;
use rayon::prelude::*;
use serde::Serialize;

/// Noise level and spacing of a cloud, in its length unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct NoiseEstimate {
    /// Standard deviation of the noise along the surface normal.
    pub sigma: f64,
    /// Typical distance between neighbouring samples on the surface.
    pub spacing: f64,
    /// Neighbourhood size the estimate was taken at.
    pub k: usize,
    /// Points in the sample.
    pub samples: usize,
    /// Sample points left out as not lying on a surface (see
    /// [`NoiseEstimate::from_terms`]).
    pub off_surface: usize,
    /// Share of the surface samples whose neighbourhood holds the two
    /// faces of a thin part (`noise/faces.rs`).
    #[serde(default)]
    pub thin_share: f64,
    /// Median distance of the two faces over those samples (0: none), as
    /// fitted: the far face, cut by the ball, is fitted nearer than it is
    /// (a plate 4σ thick reads about 2.4σ).
    #[serde(default)]
    pub thickness: f64,
}

/// What one sample point gives the estimate: its noise `σ_i` and spacing
/// `s_i`, and the distance of the two faces where its neighbourhood holds
/// both (0: one face).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SampleTerms {
    pub sigma: f64,
    pub spacing: f64,
    pub separation: f64,
}

/// A sample point whose noise-to-spacing ratio `σ_i / s_i` exceeds this
/// many times the sample's lower quartile is not on a surface.
pub const OFF_SURFACE_RATIO: f64 = 3.0;

impl NoiseEstimate {
    /// The estimate from the sample's terms `(σ_i, s_i)` at size `k`: the
    /// medians over the sample points that lie on a surface. A point in a
    /// volume (a tree crown) has a "noise" of the crown's depth: on a tile
    /// that is mostly canopy the plain median would be the canopy's, not
    /// the ground's. Surface points have ratios `σ_i / s_i` near the
    /// cloud's lowest; the ones above [`OFF_SURFACE_RATIO`] times the lower
    /// quartile are left out (measured on the LiDAR scene with a forest
    /// half: σ 0.075 → 0.046 m for a true 0.05 m; on every fandisk case no
    /// sample is left out). The result does not depend on the terms' order.
    pub fn from_terms(terms: Vec<SampleTerms>, k: usize) -> NoiseEstimate {
        let samples = terms.len();
        let ratio = |t: &SampleTerms| {
            if t.spacing > 0.0 {
                t.sigma / t.spacing
            } else {
                0.0
            }
        };
        let mut ratios: Vec<f64> = terms.iter().map(ratio).collect();
        ratios.sort_unstable_by(f64::total_cmp);
        let limit = ratios
            .get(samples / 4)
            .map_or(f64::INFINITY, |&q| OFF_SURFACE_RATIO * q);
        let surface: Vec<SampleTerms> = terms
            .into_iter()
            .filter(|t| limit <= 0.0 || ratio(t) <= limit)
            .collect();
        let mut sig: Vec<f64> = surface.iter().map(|t| t.sigma).collect();
        let mut sp: Vec<f64> = surface.iter().map(|t| t.spacing).collect();
        let mut seps: Vec<f64> = surface
            .iter()
            .map(|t| t.separation)
            .filter(|&d| d > 0.0)
            .collect();
        NoiseEstimate {
            sigma: median(&mut sig),
            spacing: median(&mut sp),
            k,
            samples,
            off_surface: samples - surface.len(),
            thin_share: seps.len() as f64 / surface.len().max(1) as f64,
            thickness: median(&mut seps),
        }
    }

    /// Whether the cloud is mostly thin parts: at least [`THIN_SHARE`] of
    /// its surface samples see two faces ([`thin_part_k`] holds k).
    pub fn mostly_thin_parts(&self) -> bool {
        self.thin_share >= THIN_SHARE && self.thickness > 0.0
    }

    /// Noise in units of spacing.
    pub fn ratio(&self) -> f64 {
        if self.spacing > 0.0 {
            self.sigma / self.spacing
        } else {
            0.0
        }
    }
}

/// The sample is one point in `stride`, chosen by a hash of its input
/// position; its size is about this many points whatever the cloud's size.
pub const SAMPLE_TARGET: u64 = 4_096;

/// Stride of the sample of a cloud of `n_total` points.
pub fn sample_stride(n_total: u64) -> u64 {
    n_total.div_ceil(SAMPLE_TARGET).max(1)
}

/// Whether the point at local input position `p` is in the noise sample
/// of stride `stride`: by a hash of its coordinates' bits, not its index,
/// so that the sample — and every result — is the same whatever order the
/// points come in (a scan cut into tiles and concatenated tile by tile
/// gives the scan's own result).
pub fn in_sample(p: Vec3, stride: u64) -> bool {
    use super::sample::mix;
    let h = mix(p[0].to_bits() ^ mix(p[1].to_bits() ^ mix(p[2].to_bits())));
    h.is_multiple_of(stride)
}

/// One sample point's contribution.
pub fn sample_terms(
    positions: &[Vec3],
    graph: &KnnGraph,
    row: usize,
    centre: usize,
) -> SampleTerms {
    terms_of(positions, graph.of(row), centre)
}

/// [`sample_terms`] for the point `centre` with neighbours `nb` (local
/// indices into `positions`): the tiled engine's samples, whose
/// neighbourhoods it copies out (the sample, then its neighbours in row
/// order, a prefix at every smaller k) or reads where they were loaded.
pub fn neighbourhood_terms(positions: &[Vec3], centre: usize, nb: &[u32]) -> SampleTerms {
    terms_of(positions, nb, centre)
}

fn terms_of(positions: &[Vec3], nb: &[u32], centre: usize) -> SampleTerms {
    if nb.is_empty() {
        return SampleTerms::default();
    }
    let (r, ev) = range::pca(positions, centre, nb);
    let vi = positions[centre];
    if let Some(terms) = two_face_terms(positions, nb, vi, r.n) {
        return terms;
    }
    let sigma = (ev[0] / (nb.len() + 1) as f64).sqrt();
    let r2max = match Isa::detect() {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected on a
        // CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::largest_in_plane(positions, vi, r.n, nb) },
        _ => largest_in_plane(positions, vi, r.n, nb, 0.0),
    };
    let spacing = r2max.sqrt() * (std::f64::consts::PI / nb.len() as f64).sqrt();
    SampleTerms {
        sigma,
        spacing,
        separation: 0.0,
    }
}

/// The terms of a neighbourhood that holds two faces of a thin part
/// ([`faces::fit`] of the offsets along the plane normal `n`): the faces'
/// shared deviation, the spacing of the neighbours on the centre's face
/// alone, and the faces' distance (`None`: one face). Not tried below
/// [`START_K`] neighbours, the estimate's smallest size: with fewer
/// offsets one noisy face is split too often (the quick look's per-point
/// noise, at 16, keeps the one-plane term).
fn two_face_terms(positions: &[Vec3], nb: &[u32], vi: Vec3, n: Vec3) -> Option<SampleTerms> {
    if nb.len() < START_K {
        return None;
    }
    let offset = |j: u32| geom::dot(geom::sub(positions[j as usize], vi), n);
    let offsets: Vec<f64> = std::iter::once(0.0)
        .chain(nb.iter().map(|&j| offset(j)))
        .collect();
    let f = faces::fit(&offsets)?;
    let own: Vec<u32> = nb
        .iter()
        .zip(&offsets[1..])
        .filter(|&(_, &d)| f.on_centre_face(d))
        .map(|(&j, _)| j)
        .collect();
    if own.is_empty() {
        return None;
    }
    let r2max = largest_in_plane(positions, vi, n, &own, 0.0);
    let spacing = r2max.sqrt() * (std::f64::consts::PI / own.len() as f64).sqrt();
    Some(SampleTerms {
        sigma: f.variance.sqrt(),
        spacing,
        separation: f.separation(),
    })
}

/// The largest squared in-plane distance from `vi` (plane normal `n`) to a
/// neighbour in `nb`, from the maximum `start`.
#[inline(always)]
fn largest_in_plane(positions: &[Vec3], vi: Vec3, n: Vec3, nb: &[u32], start: f64) -> f64 {
    let mut r2max = start;
    for &j in nb {
        let d = geom::sub(positions[j as usize], vi);
        let t = geom::dot(d, n);
        r2max = r2max.max(geom::norm2(d) - t * t);
    }
    r2max
}

/// Median of a list (sorted in place); the mean of the middle two for an
/// even count. Deterministic whatever order the values came in.
pub fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_unstable_by(f64::total_cmp);
    let m = values.len() / 2;
    if values.len() % 2 == 1 {
        values[m]
    } else {
        0.5 * (values[m - 1] + values[m])
    }
}

/// First neighbourhood size of the estimate.
pub const START_K: usize = 32;
/// Largest neighbourhood size the estimate grows to.
pub const MAX_K: usize = 256;

/// Tolerance of the estimate's neighbourhood size.
const RETAKE_MARGIN: f64 = 1.05;

/// The neighbourhood size at which a first estimate `e` is trusted, or a
/// larger one to take it again at.
pub fn next_k(e: &NoiseEstimate) -> Option<usize> {
    if e.spacing <= 0.0 {
        return None;
    }
    // R = s √(k/π) ≥ 4σ  ⇔  k ≥ π (4σ/s)². The estimate grows with k; a
    // shortfall of a few per cent is accepted, which saves the last rounds
    // of creeping up to the fixed point.
    let needed = std::f64::consts::PI * (4.0 * e.ratio()).powi(2);
    (needed > e.k as f64 * RETAKE_MARGIN && e.k < MAX_K)
        .then(|| (needed.ceil() as usize).min(MAX_K))
}

/// The neighbourhood size a retake at `k` asks for: twice `k`, up to
/// [`MAX_K`] (see [`estimate`]).
pub fn retake_k(k: usize) -> usize {
    (2 * k).min(MAX_K).max(k)
}

/// Estimates noise and spacing of a region whose points are all present
/// (the in-memory case): the sample is the points [`in_sample`] at
/// `sample_stride(n_total)`.
pub fn estimate(positions: &[Vec3], index: &NeighborIndex, n_total: u64) -> NoiseEstimate {
    let stride = sample_stride(n_total);
    let sample: Vec<u32> = (0..positions.len() as u32)
        .filter(|&i| in_sample(positions[i as usize], stride))
        .collect();
    let mut k = START_K;
    // N_k(i) is the first k of one fixed order (distance, then id), so the
    // neighbourhood at any k is a prefix of the one at a larger k: a graph
    // queried once at a generous size answers every later, larger k up to
    // it, with the same rows. The first round asks for exactly START_K (a
    // low-noise cloud stops there); a retake asks for twice the k it needs,
    // since the estimate creeps up over a few rounds (fandisk at σ = 0.5 %:
    // k = 32, 48, 65, 78, 86, five queries of the sample before, two now).
    let mut graph = index.graph_of(&sample, k);
    loop {
        let kk = k.min(positions.len().saturating_sub(1));
        if kk > graph.k {
            graph = index.graph_of(&sample, retake_k(k));
        }
        let terms: Vec<SampleTerms> = sample
            .par_iter()
            .enumerate()
            .map(|(row, &i)| terms_of(positions, &graph.of(row)[..kk], i as usize))
            .collect();
        let e = NoiseEstimate::from_terms(terms, kk);
        match next_k(&e) {
            Some(bigger) if bigger < positions.len() => k = bigger,
            _ => return e,
        }
    }
}

/// Smallest automatic k: twice the paper's 12. With the bandwidth scaled to
/// the neighbourhood (see `range::BandwidthSum::bandwidth`), 24 neighbours
/// give better normals than 12 even at low noise (fandisk, σ = 0.2 %: normal
/// error 5.5° against 8.6°).
pub const MIN_AUTO_K: usize = 24;
/// Largest automatic k.
pub const MAX_AUTO_K: usize = 128;

/// Share of the surface samples with two faces in their neighbourhood
/// above which the cloud is taken for mostly thin parts. A single noisy
/// face splits in 0–2 % of the samples (fandisk, the organic relief, the
/// fin on its body), a plate 6σ thick in 10 %, 4σ thick in 39 %.
pub const THIN_SHARE: f64 = 0.2;

/// The radius of a thin part's neighbourhood on one face, in the faces'
/// fitted distance (calibrated on plates 3σ, 4σ and 5σ thick: 1.0 gave
/// k 50, 55, 68 and 0.85 gives 36, 40, 49, with p2m RMS 3.497 → 3.159,
/// 2.669 → 2.463, 1.712 → 1.604).
pub const THIN_REACH: f64 = 0.85;

/// The largest k for a cloud of mostly thin parts ([`THIN_SHARE`]): a
/// neighbourhood whose radius on one face is [`THIN_REACH`] times the
/// faces' fitted distance `t`, `k = π (THIN_REACH · t / s)²`; no limit
/// otherwise. Wider, the ball takes in much of the far face, and every
/// pass pulls the two faces together before the side test (from the
/// second pass) can keep them apart: the plate 4σ thick, at k 115 → 40
/// (3 passes), p2m RMS 3.64 → 2.46 (see docs/method.md). A plate 6σ thick
/// is not mostly thin parts by this test (10 % of its samples split).
pub fn thin_part_k(e: &NoiseEstimate) -> usize {
    if !e.mostly_thin_parts() || e.spacing <= 0.0 {
        return usize::MAX;
    }
    let k = std::f64::consts::PI * (THIN_REACH * e.thickness / e.spacing).powi(2);
    k.round().min(usize::MAX as f64) as usize
}

/// The neighbourhood size the noise asks for, before the bounds and the
/// thin-part limit: a radius of about 3.5σ, `k = π (3.5 σ/s)²` points on
/// the surface.
pub fn noise_k(e: &NoiseEstimate) -> usize {
    (std::f64::consts::PI * (3.5 * e.ratio()).powi(2)).round() as usize
}

/// The automatic neighbourhood size and pass count for a noise-to-spacing
/// ratio, calibrated on the generator's cases (see the README's table).
pub fn choose_k_and_iterations(e: &NoiseEstimate) -> (usize, usize) {
    let ratio = e.ratio();
    // Never below MIN_AUTO_K; capped for cost. Above the cap, noise of
    // more than ~3 spacings is not fully averaged out. Below the floor,
    // the neighbourhood is too small for stable normals.
    let k = noise_k(e).min(thin_part_k(e)).clamp(MIN_AUTO_K, MAX_AUTO_K);
    // More passes as the noise grows: each pass averages over the
    // neighbourhood again, reaching further. 2 passes up to noise of about
    // 1.5 spacings, 3 to 2.5, then 4.
    let iterations = ((1.0 + ratio).round() as usize).clamp(2, 4);
    (k, iterations)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic Gaussian from a counter (Box–Muller over a hash).
    fn gauss(i: u64) -> f64 {
        let h = |x: u64| {
            let mut z = x.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let (u1, u2) = (h(2 * i).max(1e-300), h(2 * i + 1));
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn noisy_plane(side: usize, spacing: f64, sigma: f64) -> Vec<Vec3> {
        let mut pts = Vec::new();
        for a in 0..side {
            for b in 0..side {
                let i = (a * side + b) as u64;
                // Jitter in the plane so the sampling is not a lattice.
                let jx = 0.3 * gauss(3 * i + 1_000_000);
                let jy = 0.3 * gauss(3 * i + 2_000_000);
                pts.push([
                    (a as f64 + jx) * spacing,
                    (b as f64 + jy) * spacing,
                    sigma * gauss(3 * i),
                ]);
            }
        }
        pts
    }

    /// A thin plate: two faces `thickness` apart, each sampled as in
    /// [`noisy_plane`] (spacing 1) with noise and jitter of its own.
    fn thin_plate(side: usize, sigma: f64, thickness: f64) -> Vec<Vec3> {
        let mut pts = Vec::new();
        for (face, z) in [(0u64, -0.5 * thickness), (1, 0.5 * thickness)] {
            for a in 0..side {
                for b in 0..side {
                    let i = face * 10_000_000 + (a * side + b) as u64;
                    let jx = 0.3 * gauss(3 * i + 1_000_000);
                    let jy = 0.3 * gauss(3 * i + 2_000_000);
                    pts.push([a as f64 + jx, b as f64 + jy, z + sigma * gauss(3 * i)]);
                }
            }
        }
        pts
    }

    /// The estimate as first written: a new graph of the sample at every k.
    fn estimate_by_rounds(pts: &[Vec3], index: &NeighborIndex) -> NoiseEstimate {
        let stride = sample_stride(pts.len() as u64);
        let sample: Vec<u32> = (0..pts.len() as u32)
            .filter(|&i| in_sample(pts[i as usize], stride))
            .collect();
        let mut k = START_K;
        loop {
            let graph = index.graph_of(&sample, k);
            let terms: Vec<SampleTerms> = sample
                .iter()
                .enumerate()
                .map(|(row, &i)| sample_terms(pts, &graph, row, i as usize))
                .collect();
            let e = NoiseEstimate::from_terms(terms, graph.k);
            match next_k(&e) {
                Some(bigger) if bigger < pts.len() => k = bigger,
                _ => return e,
            }
        }
    }

    #[test]
    fn largest_in_plane_distance_is_the_same_on_every_isa() {
        let pts = noisy_plane(40, 1.0, 0.5);
        let n = geom::normalized([0.1, -0.2, 1.0]).unwrap();
        for k in [1u32, 4, 7, 33] {
            let nb: Vec<u32> = (1..=k).map(|j| (j * 37) % pts.len() as u32).collect();
            let want = largest_in_plane(&pts, pts[5], n, &nb, 0.0);
            assert!(want > 0.0);
            #[cfg(target_arch = "x86_64")]
            {
                crate::core::simd::require(Isa::Avx2);
                // SAFETY: the CPU has AVX2 (required above).
                let got = unsafe { avx2::largest_in_plane(&pts, pts[5], n, &nb) };
                assert_eq!(got, want, "k = {k}");
            }
        }
    }

    #[test]
    fn prefix_rows_give_the_estimate_of_separate_graphs() {
        // Noise from none (one round) to twice the spacing (several
        // rounds, and retakes beyond the first graph's k).
        for sigma in [0.0, 0.5, 1.0, 2.0] {
            let pts = noisy_plane(120, 1.0, sigma);
            let ids: Vec<u64> = (0..pts.len() as u64).map(|i| (i * 7919) % 14_401).collect();
            let index = NeighborIndex::new(&pts, &ids);
            let want = estimate_by_rounds(&pts, &index);
            assert_eq!(estimate(&pts, &index, pts.len() as u64), want, "σ={sigma}");
        }
    }

    #[test]
    fn estimates_noise_and_spacing_on_a_plane() {
        for (sigma, tolerance) in [(0.0, 0.01), (0.2, 0.2), (1.0, 0.2), (2.0, 0.25)] {
            let pts = noisy_plane(150, 1.0, sigma);
            let ids: Vec<u64> = (0..pts.len() as u64).collect();
            let index = NeighborIndex::new(&pts, &ids);
            let e = estimate(&pts, &index, pts.len() as u64);
            assert!((e.spacing - 1.0).abs() < 0.25, "σ={sigma}: spacing {e:?}");
            if sigma == 0.0 {
                assert!(e.sigma < tolerance, "{e:?}");
            } else {
                assert!(
                    (e.sigma / sigma - 1.0).abs() < tolerance,
                    "σ={sigma}: estimate {e:?}"
                );
            }
        }
    }

    #[test]
    fn a_thin_plate_caps_the_neighbourhood_and_a_plane_does_not() {
        // The plate of the test below, 4σ thick (σ 1.5 spacings): most of
        // its samples see both faces, and k is held to the faces' distance.
        let sigma = 1.5;
        let pts = thin_plate(120, sigma, 4.0 * sigma);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let e = estimate(&pts, &NeighborIndex::new(&pts, &ids), pts.len() as u64);
        assert!(e.thin_share >= THIN_SHARE, "{e:?}");
        assert!(
            e.thickness > 1.5 * sigma && e.thickness < 4.5 * sigma,
            "{e:?}"
        );
        let free = noise_k(&e);
        let (k, _) = choose_k_and_iterations(&e);
        assert_eq!(k, thin_part_k(&e).clamp(MIN_AUTO_K, MAX_AUTO_K), "{e:?}");
        assert!(
            k < free.min(MAX_AUTO_K) * 3 / 4,
            "k {k} against {free}: {e:?}"
        );
        // One noisy face at the same noise: a few splits, no limit.
        let pts = noisy_plane(170, 1.0, sigma);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let e = estimate(&pts, &NeighborIndex::new(&pts, &ids), pts.len() as u64);
        assert!(e.thin_share < 0.05, "{e:?}");
        assert_eq!(thin_part_k(&e), usize::MAX);
    }

    #[test]
    fn estimates_the_noise_of_a_thin_plate_not_its_thickness() {
        // Noise 1.5 spacings, as the thin-plate shape of
        // tools/quality_shapes.sh; the estimate as first written read 4σ
        // thick as about 1.5σ.
        let sigma = 1.5;
        for thickness in [4.0, 6.0] {
            let pts = thin_plate(120, sigma, thickness * sigma);
            let ids: Vec<u64> = (0..pts.len() as u64).collect();
            let index = NeighborIndex::new(&pts, &ids);
            let e = estimate(&pts, &index, pts.len() as u64);
            assert!(
                (e.sigma / sigma - 1.0).abs() < 0.15,
                "{thickness}σ thick: estimate {e:?}"
            );
        }
    }
}
