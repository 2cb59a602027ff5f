//! Step 4: trilateral vertex estimation (Eqs. 12–14), and the Laplacian
//! baseline.
//!
//! With `n = n_i*`, `v_i' = v_i + w_i n` (Eq. 12) where
//! `w_i = Σ_{q ∈ Q_i} g_q <n, v_q - v_i> / Σ g_q` (Eq. 13) and
//! `g_q = G(|v_i - v_q|; s_d) · G(<n, v_q - v_i>; s_h) · G(|H_i - H_q|; s_H)`
//! (Eq. 14). Two choices differ from the paper as printed (see
//! docs/method.md): the offset is `<n, q - v>` (Eq. 13 as printed pushes
//! points away from their neighbours; this is the bilateral filter's sign,
//! the one that smooths), and the third factor is a Gaussian of the
//! curvature difference itself, so a large difference gives a small weight
//! and ridges are kept.
//!
//! All points move at once: each reads only the old positions, so the result
//! does not depend on the order points are visited in.
//!
//! Eq. 14's exponent and the offset of one neighbour are `Centre::term`;
//! `filter/sse2.rs` and `filter/avx2.rs` compute them two and four
//! neighbours at a time, and the sums of Eq. 13 over the exponentials run
//! on eight lanes in `filter/lanes.rs`, all with the same bits.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod lanes;
#[cfg(target_arch = "x86_64")]
mod sse2;

use super::cluster::InfluenceRegions;
use super::geom::{self, Vec3};
use super::neighbors::KnnGraph;
use super::range::Range;
use super::simd::{self, Isa, Lanes};
use rayon::prelude::*;

/// Kernel widths of Eq. 14. The spatial and offset widths are per point
/// (multiples of its local spacing); `s_H = ∞` turns the filter into the
/// bilateral one.
#[derive(Clone, Copy, Debug)]
pub struct Trilateral {
    /// `s_d` per unit of local spacing.
    pub spatial: f64,
    /// `s_h` per unit of local spacing.
    pub offset: f64,
    /// The unit of `s_h` is never below this length (the estimated noise
    /// σ; 0 for none): a kernel narrower than the noise would keep each
    /// point near the neighbours that share its noise, and preserve the
    /// noise as if it were a feature.
    pub offset_floor: f64,
    /// `s_H`, absolute; `f64::INFINITY` disables the curvature kernel.
    pub curvature: f64,
}

impl Trilateral {
    /// `w_i` of Eq. 13 for one point: its position and range, its normal,
    /// `N_k(i)` with the flags of `Q_i`, and its local spacing.
    #[allow(clippy::too_many_arguments)]
    pub fn offset_of(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        n: Vec3,
        nb: &[u32],
        in_region: &[bool],
        spacing: f64,
    ) -> f64 {
        let terms = &mut Terms::default();
        self.offset_on(
            Isa::detect(),
            positions,
            ranges,
            i,
            n,
            nb,
            in_region,
            spacing,
            terms,
        )
    }

    /// [`Trilateral::offset_with`] compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn offset_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        n: Vec3,
        nb: &[u32],
        in_region: &[bool],
        spacing: f64,
        terms: &mut Terms,
    ) -> f64 {
        let args = (positions, ranges, i, n, nb, in_region, spacing, terms);
        match isa {
            // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected
            // (or listed as available) on a CPU that has AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe { avx2::offset(self, args) },
            // SAFETY: SSE2 is part of baseline x86-64.
            #[cfg(target_arch = "x86_64")]
            _ => unsafe { self.offset_with::<simd::sse2::Sse8>(args) },
            // SAFETY: `Scalar8` is plain Rust.
            #[cfg(not(target_arch = "x86_64"))]
            _ => unsafe { self.offset_with::<simd::scalar::Scalar8>(args) },
        }
    }

    /// `w_i` of Eq. 13 with the weights on `V`'s eight lanes.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods ([`Lanes`]).
    #[inline(always)]
    unsafe fn offset_with<V: Lanes>(&self, args: OffsetArgs) -> f64 {
        let (positions, ranges, i, n, nb, in_region, spacing, terms) = args;
        let sd = self.spatial * spacing;
        let sh = self.offset * spacing.max(self.offset_floor);
        if sd <= 0.0 || sh <= 0.0 {
            return 0.0;
        }
        let inv = [
            0.5 / (sd * sd),
            0.5 / (sh * sh),
            if self.curvature.is_finite() {
                0.5 / (self.curvature * self.curvature)
            } else {
                0.0
            },
        ];
        let centre = Centre {
            v: positions[i],
            h: ranges[i].h,
            n,
            inv,
        };
        // Eq. 14's exponent and the offset per neighbour in full precision,
        // then the weights in single precision, LANES at a time (the
        // exponential is most of the cost). Members outside `Q_i` get an
        // exponent of -∞ (a weight of exactly 0) and an offset of 0.
        terms.fill::<V>(positions, ranges, centre, nb, in_region);
        // Eq. 13: Σ g_q <n, v_q - v_i> and Σ g_q over `Q_i`.
        let (num, den) = terms.weighted_sums::<V>();
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }

    /// New positions for every point (Eq. 12) and the signed displacements
    /// `w_i` along `normals[i]`.
    #[allow(clippy::too_many_arguments)]
    pub fn apply(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
    ) -> (Vec<Vec3>, Vec<f64>) {
        self.apply_on(
            Isa::detect(),
            positions,
            ranges,
            normals,
            graph,
            regions,
            spacing,
        )
    }

    /// [`Trilateral::apply`] with the kernel loop compiled for `isa`, which
    /// must be one of [`Isa::available`]. The result is the same for every
    /// `isa`.
    #[allow(clippy::too_many_arguments)]
    pub fn apply_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
    ) -> (Vec<Vec3>, Vec<f64>) {
        let upto = positions.len();
        self.apply_to_first(
            isa, positions, ranges, normals, graph, regions, spacing, upto,
        )
    }

    /// [`Trilateral::apply_on`] for the first `upto` points; the later ones
    /// stay where they are (`w = 0`): a region's halo points far from its
    /// interior, whose new positions no kept result reads.
    #[allow(clippy::too_many_arguments)]
    pub fn apply_to_first(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
        upto: usize,
    ) -> (Vec<Vec3>, Vec<f64>) {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        (0..positions.len())
            .into_par_iter()
            .map_init(Terms::default, |terms, i| {
                if i >= upto {
                    return (positions[i], 0.0);
                }
                let n = normals[i];
                let w = self.offset_on(
                    isa,
                    positions,
                    ranges,
                    i,
                    n,
                    graph.of(i),
                    regions.of(i),
                    spacing[i],
                    terms,
                );
                (geom::add(positions[i], geom::scale(n, w)), w)
            })
            .unzip()
    }
}

/// The arguments of [`Trilateral::offset_with`]: positions, ranges, the
/// point, its normal, `N_k(i)`, the flags of `Q_i`, its spacing, scratch.
type OffsetArgs<'a> = (
    &'a [Vec3],
    &'a [Range],
    usize,
    Vec3,
    &'a [u32],
    &'a [bool],
    f64,
    &'a mut Terms,
);

/// Lanes of the weight sums.
const LANES: usize = 8;

/// Per neighbour of one point: Eq. 14's exponent and the offset
/// `<n, q - v>`, computed in double precision and rounded to single, and
/// whether it is in `Q_i`; padded to a whole number of lanes with
/// non-members.
#[derive(Default)]
struct Terms {
    arg: Vec<f32>,
    t: Vec<f32>,
    member: Vec<bool>,
}

/// What the per-neighbour terms are computed from: the point's position,
/// its `H`, its normal and the factors `1 / 2s²` of the three Gaussians of
/// Eq. 14.
#[derive(Clone, Copy)]
struct Centre {
    v: Vec3,
    h: f64,
    n: Vec3,
    inv: [f64; 3],
}

impl Centre {
    /// Exponent and offset of one neighbour, in the order of operations
    /// the vector loops follow lane by lane.
    #[inline(always)]
    fn term(&self, positions: &[Vec3], ranges: &[Range], j: u32) -> (f32, f32) {
        let d = geom::sub(positions[j as usize], self.v);
        let tj = geom::dot(self.n, d);
        let dh = self.h - ranges[j as usize].h;
        // Eq. 14: spatial × offset × curvature Gaussians, as one exp.
        let inv = self.inv;
        let e = -(geom::norm2(d) * inv[0] + tj * tj * inv[1] + dh * dh * inv[2]);
        (e as f32, tj as f32)
    }
}

impl Terms {
    /// The terms of every neighbour `nb` (flags `in_region`) of `c`; the
    /// columns end at a whole number of lanes.
    #[inline(always)]
    unsafe fn fill<V: Lanes>(
        &mut self,
        positions: &[Vec3],
        ranges: &[Range],
        c: Centre,
        nb: &[u32],
        in_region: &[bool],
    ) {
        let len = nb.len().min(in_region.len());
        let nb = &nb[..len];
        let padded = len.div_ceil(LANES) * LANES;
        // Only resized (the buffers are reused from point to point): every
        // slot is written below.
        self.arg.resize(padded, 0.0);
        self.t.resize(padded, 0.0);
        self.member.resize(padded, false);
        self.member[..len].copy_from_slice(&in_region[..len]);
        self.member[len..].fill(false);
        let (arg, t) = (&mut self.arg[..padded], &mut self.t[..padded]);
        // The same length as `positions`: one bounds check covers both.
        let ranges = &ranges[..positions.len()];
        // SAFETY (`avx2::terms`): `V::AVX2` only for the AVX2 lanes, whose
        // methods, being called, already need a CPU with AVX2.
        #[cfg(target_arch = "x86_64")]
        let s = if V::AVX2 {
            avx2::terms(positions, ranges, c, nb, arg, t)
        } else {
            sse2::terms(positions, ranges, c, nb, arg, t)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let s = 0;
        for s in s..len {
            (arg[s], t[s]) = c.term(positions, ranges, nb[s]);
        }
        for s in len..padded {
            (arg[s], t[s]) = (f32::NEG_INFINITY, 0.0);
        }
    }
}

/// The k-NN Laplacian: each point moves to the centroid of `N_k(i) ∪ {i}`.
pub fn laplacian(positions: &[Vec3], graph: &KnnGraph) -> Vec<Vec3> {
    (0..positions.len())
        .into_par_iter()
        .map(|i| {
            let o = positions[i];
            let nb = graph.of(i);
            let mut s = [0.0; 3];
            for &j in nb {
                s = geom::add(s, geom::sub(positions[j as usize], o));
            }
            geom::add(o, geom::scale(s, 1.0 / (nb.len() + 1) as f64))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::cluster::ModeSimilarity;
    use crate::core::meanshift::MeanShift;
    use crate::core::params::{Clustering, Kernel, Params};
    use crate::core::range::{self, BandwidthSum};

    /// A noisy cube surface (flat faces, sharp edges and corners): every
    /// branch of the kernels is met.
    fn noisy_cube(n: usize, sigma: f64) -> Vec<Vec3> {
        let mut uniform = crate::core::test_rng::unit(0x2545_f491_4f6c_dd1d);
        (0..n)
            .map(|i| {
                let (a, b) = (uniform(), uniform());
                let face = i % 6;
                let s = if face < 3 { 0.0 } else { 1.0 };
                let mut p = match face % 3 {
                    0 => [s, a, b],
                    1 => [a, s, b],
                    _ => [a, b, s],
                };
                // A Gaussian from two uniforms (Box–Muller).
                let g = (-2.0 * uniform().max(1e-300).ln()).sqrt()
                    * (2.0 * std::f64::consts::PI * uniform()).cos();
                p[face % 3] += sigma * g;
                p
            })
            .collect()
    }

    /// The AVX2 and baseline kernel loops give the same bits on a real
    /// cloud: modes (mean shift, both kernels), influence regions and the
    /// trilateral filter's positions and offsets.
    #[test]
    fn kernel_paths_agree_bit_for_bit() {
        let pts = noisy_cube(6000, 0.01);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let k = 40;
        let graph = KnnGraph::build(&pts, &ids, k);
        let (ranges, spacing) = range::estimate_with_spacing(&pts, &graph);
        let bw =
            BandwidthSum::accumulate(&ranges, &graph, (0..pts.len()).into_par_iter()).bandwidth(k);
        let isas = simd::isas_under_test();
        eprintln!("instruction sets compared: {isas:?}");
        for kernel in [Kernel::Gaussian, Kernel::Epanechnikov] {
            let ms = MeanShift {
                kernel,
                bandwidth: bw,
                max_steps: Params::default().max_shift_steps,
                epsilon: Params::default().shift_epsilon,
            };
            let runs: Vec<_> = isas
                .iter()
                .map(|&isa| {
                    let modes = ms.modes_on(isa, &pts, &ranges, &graph);
                    let sim = ModeSimilarity {
                        clustering: Clustering::Pairwise,
                        bandwidth: bw,
                        radius: Params::default().mode_radius,
                    };
                    let regions = sim.influence_regions(&modes, &spacing, &graph);
                    let normals: Vec<Vec3> = modes.iter().map(|m| m.range.n).collect();
                    let tri = Trilateral {
                        spatial: 1.0,
                        offset: 1.5,
                        offset_floor: 0.0,
                        curvature: 2.0 * bw.curvature,
                    };
                    let (next, w) =
                        tri.apply_on(isa, &pts, &ranges, &normals, &graph, &regions, &spacing);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    let mode_bits: Vec<_> = modes
                        .iter()
                        .map(|m| {
                            let mut v = bits(&m.x);
                            v.extend(bits(&m.range.n));
                            v.push(m.range.h.to_bits());
                            v.push(m.steps as u64);
                            v
                        })
                        .collect();
                    let next_bits: Vec<_> = next.iter().map(|p| bits(p)).collect();
                    (mode_bits, regions.total(), next_bits, bits(&w))
                })
                .collect();
            for (isa, run) in isas.iter().zip(&runs).skip(1) {
                assert!(run.0 == runs[0].0, "{kernel:?}: modes differ on {isa:?}");
                assert_eq!(run.1, runs[0].1, "{kernel:?}: regions differ on {isa:?}");
                assert!(
                    run.2 == runs[0].2,
                    "{kernel:?}: positions differ on {isa:?}"
                );
                assert!(run.3 == runs[0].3, "{kernel:?}: offsets differ on {isa:?}");
            }
            // The run moved points: the comparison is not of trivia.
            assert!(runs[0].3.iter().any(|&w| f64::from_bits(w) != 0.0));
        }
    }
}
