//! Step 2: the mean shift in the joint spatial–range domain (Eqs. 2, 3, 10, 11).
//!
//! The mean-shift point `M = (x, n, H)` of `p_i` starts at `p_i`. Its
//! candidates are the fixed spatial window `N_k(i) ∪ {i}`; each step weights
//! every candidate `q` by `g(rho(M^r, q^r))` — the kernel is evaluated at the
//! *current* mean-shift point, which is what makes it a mean shift — and
//! moves all seven components of `M` to the weighted mean of the candidates
//! (Eqs. 2, 3). The weights depend on the range part alone; the spatial part
//! follows along.
//!
//! The weight of one candidate is `candidate_weight`; the loop that
//! weighs all candidates of a step at once is written once on eight lanes
//! (`meanshift/lanes.rs`) and compiled for each instruction set; the
//! spatial sums of the mode are `spatial_sums` here and four candidates
//! at a time in `meanshift/avx2.rs`; `meanshift/sse2.rs` gathers the
//! candidates' range parts into columns.

#[cfg(target_arch = "x86_64")]
mod avx2;
mod lanes;
#[cfg(target_arch = "x86_64")]
mod sse2;

use super::geom::{self, Vec3};
use super::neighbors::KnnGraph;
use super::params::Kernel;
use super::range::{Bandwidth, Range};
use super::sides::SideMask;
use super::simd::{self, Isa, Lanes};
use rayon::prelude::*;

/// A local mode `M_conv(p_i) = (x_i*, n_i*, H_i*)` (Eq. 10).
///
/// One cache line, laid out for the loads of step 3's vectorised test
/// (`cluster`): the position in the first half, the range as one row of
/// four `f64` in the second. Step 3 reads each mode about k times in random
/// order; before this layout the modes were copied into such lines once
/// per pass (64 bytes a point, written and read once more).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct Mode {
    /// Spatial part `x_i*`.
    pub x: Vec3,
    /// Mean-shift steps taken.
    pub steps: u32,
    /// Range part: the filtered normal `n_i*` (Eq. 11) and `H_i*`.
    pub range: Range,
}

/// Settings of the mean-shift procedure.
#[derive(Clone, Copy, Debug)]
pub struct MeanShift {
    pub kernel: Kernel,
    pub bandwidth: Bandwidth,
    pub max_steps: usize,
    /// Convergence threshold on the range shift, in bandwidth units.
    pub epsilon: f64,
}

impl MeanShift {
    /// The local mode of point `i`.
    pub fn mode_of(&self, positions: &[Vec3], ranges: &[Range], i: usize, nb: &[u32]) -> Mode {
        let c = &mut Candidates::default();
        let table = range_table(ranges);
        self.mode_on(Isa::detect(), positions, ranges, &table, i, nb, c)
    }

    /// [`MeanShift::mode_with`] compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn mode_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        table: &[[f32; 4]],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        match isa {
            // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected
            // (or listed as available) on a CPU that has AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe {
                avx2::mode(self, positions, ranges, table, i, nb, c)
            },
            // SAFETY: SSE2 is part of baseline x86-64.
            #[cfg(target_arch = "x86_64")]
            _ => unsafe { self.mode_with::<simd::sse2::Sse8>(positions, ranges, table, i, nb, c) },
            // SAFETY: `Scalar8` is plain Rust.
            #[cfg(not(target_arch = "x86_64"))]
            _ => unsafe {
                self.mode_with::<simd::scalar::Scalar8>(positions, ranges, table, i, nb, c)
            },
        }
    }

    /// The mode of point `i` with the weight loop on `V`'s eight lanes.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods ([`Lanes`]).
    #[inline(always)]
    unsafe fn mode_with<V: Lanes>(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        table: &[[f32; 4]],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        c.gather(table, ranges, i, nb);
        match self.kernel {
            Kernel::Gaussian => self.shift::<V, Gaussian>(positions, i, nb, c),
            Kernel::Epanechnikov => self.shift::<V, Epanechnikov>(positions, i, nb, c),
        }
    }

    /// The mean-shift iteration for one point with kernel profile `G`.
    #[inline(always)]
    unsafe fn shift<V: Lanes, G: Profile>(
        &self,
        positions: &[Vec3],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        let (inv_n2, inv_h2) = (
            1.0 / (self.bandwidth.normal * self.bandwidth.normal),
            1.0 / (self.bandwidth.curvature * self.bandwidth.curvature),
        );
        // Single-precision factors for the weights, finite so that a zero
        // difference never meets an infinite factor.
        let (inv_n2_32, inv_h2_32) = ((inv_n2 as f32).min(f32::MAX), (inv_h2 as f32).min(f32::MAX));
        let mut m = c.first;
        let mut steps = 0;
        let mut empty_window = false;
        let eps2 = self.epsilon * self.epsilon;
        while steps < self.max_steps {
            // Eq. 2: weights at the current mean-shift point M, for every
            // candidate at once, and their weighted sums.
            let (sw, sn, sh) = c.weigh::<V, G>(m, inv_n2_32, inv_h2_32);
            if sw <= 0.0 {
                empty_window = true;
                break; // No candidate in the window: M stays where it is.
            }
            // Eq. 3: M := M + M_v, i.e. M := the weighted mean; the normal
            // is re-normalised and keeps M's sign.
            let next = Range {
                n: renormalised_towards(sn, m.n),
                h: sh / sw,
            };
            let dh = next.h - m.h;
            let shift2 = geom::dist2(next.n, m.n) * inv_n2 + dh * dh * inv_h2;
            c.last = m;
            m = next;
            steps += 1;
            if shift2 < eps2 {
                break;
            }
        }
        // The spatial part of M moves with the same weights as the range
        // part: it is the candidates' mean under the weights of the last
        // step (taken at the M before the last update), which `c.w` still
        // holds unless the loop ended on an empty window.
        let o = positions[i];
        let x = if steps == 0 {
            o
        } else {
            if empty_window {
                c.weigh::<V, G>(c.last, inv_n2_32, inv_h2_32);
            }
            let w = c.weights();
            #[cfg(target_arch = "x86_64")]
            let (sw, sx) = if V::AVX2 {
                // SAFETY: `V::AVX2` only for the AVX2 lanes, whose methods,
                // being called, already need a CPU with AVX2.
                avx2::spatial_sums(positions, o, nb, w)
            } else {
                spatial_sums(positions, o, nb, w)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let (sw, sx) = spatial_sums(positions, o, nb, w);
            let sw = c.w0 as f64 + sw;
            if sw > 0.0 {
                geom::add(o, geom::scale(sx, 1.0 / sw))
            } else {
                o
            }
        };
        Mode {
            x,
            range: m,
            steps: steps as u32,
        }
    }

    /// The local modes of every point of the region.
    pub fn modes(&self, positions: &[Vec3], ranges: &[Range], graph: &KnnGraph) -> Vec<Mode> {
        self.modes_on(Isa::detect(), positions, ranges, graph)
    }

    /// [`MeanShift::modes`] on a region with thin parts: the candidates of a
    /// point whose neighbourhood holds both faces are the neighbours on its
    /// own face ([`SideMask`]).
    pub fn modes_apart(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
        sides: &SideMask,
    ) -> Vec<Mode> {
        self.modes_of_first(
            Isa::detect(),
            positions,
            ranges,
            graph,
            Some(sides),
            positions.len(),
        )
    }

    /// [`MeanShift::modes`] with the kernel loops compiled for `isa`, which
    /// must be one of [`Isa::available`]. The result is the same for every
    /// `isa`.
    pub fn modes_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
    ) -> Vec<Mode> {
        self.modes_of_first(isa, positions, ranges, graph, None, positions.len())
    }

    /// The modes of the first `upto` points (with the candidates on their
    /// own face where `sides` splits them); every later point keeps its
    /// starting point, with no step: a region's halo points far from its
    /// interior, whose modes no kept result reads.
    pub fn modes_of_first(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
        sides: Option<&SideMask>,
        upto: usize,
    ) -> Vec<Mode> {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        let table = range_table(ranges);
        (0..positions.len())
            .into_par_iter()
            .map_init(
                || (Candidates::default(), Vec::new()),
                |(buf, own), i| {
                    if i >= upto {
                        return Mode {
                            x: positions[i],
                            steps: 0,
                            range: ranges[i],
                        };
                    }
                    let nb = match sides {
                        Some(sides) if sides.splits(i) => {
                            sides.own_side(i, graph.of(i), own);
                            &own[..]
                        }
                        _ => graph.of(i),
                    };
                    self.mode_on(isa, positions, ranges, &table, i, nb, buf)
                },
            )
            .collect()
    }
}

/// `sum` scaled to unit length with the sign that agrees with `reference`
/// (`reference` when `sum` has no length): `aligned(normalized(sum))` with
/// the sign taken from `sum · reference` itself. The sign and the root are
/// then computed side by side, and a step of the mean shift, which waits on
/// this, no longer waits on a dot product after the root.
#[inline(always)]
fn renormalised_towards(sum: Vec3, reference: Vec3) -> Vec3 {
    let l = geom::norm(sum);
    if !(l > 1e-300 && l.is_finite()) {
        return reference;
    }
    let s = if geom::dot(sum, reference) < 0.0 {
        -1.0 / l
    } else {
        1.0 / l
    };
    geom::scale(sum, s)
}

/// A kernel profile `g(rho²)`, in single precision and on eight lanes (the
/// same operations). Types, not closures: a closure is a function of its
/// own, compiled without AVX2, and the AVX lane operations it calls would
/// not be inlined into it.
///
/// The weight is taken from the parts of `rho²` (Eq. 8 with the
/// per-component bandwidths of [`Bandwidth::rho2`]): for unit normals
/// `|M_n - (±n_q)|² = 2 m` with `m = max(1 - |M_n · n_q|, 0)`, so `rho² = 2 m / h_n² + dH² / h_H²`; each
/// profile folds its constant factors into the two factors it is given
/// (exact: they are powers of two), which saves two operations per lane
/// and step in the loop that is most of the mean shift.
trait Profile {
    /// The factors of `m` and `dH²` in the weight's argument, from
    /// `1 / h_n²` and `1 / h_H²`.
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32);
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32;
    /// # Safety
    ///
    /// As for `V`'s methods.
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V;
}

/// `g(t) = exp(-t / 2)`: the argument is `-m / h_n² - dH² / (2 h_H²)`,
/// bit for bit `-rho² / 2` (halving is exact).
struct Gaussian;

impl Profile for Gaussian {
    #[inline(always)]
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32) {
        (-inv_n2, -0.5 * inv_h2)
    }
    #[inline(always)]
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32 {
        geom::exp_weight_f32(m * f.0 + dh2 * f.1)
    }
    #[inline(always)]
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V {
        simd::exp_weight_lanes_nonpositive(m.mul(f.0).add(dh2.mul(f.1)))
    }
}

/// `g(t) = 1` inside the window `t < 1`, else 0.
struct Epanechnikov;

impl Profile for Epanechnikov {
    #[inline(always)]
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32) {
        (inv_n2, inv_h2)
    }
    #[inline(always)]
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32 {
        if (m + m) * f.0 + dh2 * f.1 < 1.0 {
            1.0
        } else {
            0.0
        }
    }
    #[inline(always)]
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V {
        let rho2 = m.add(m).mul(f.0).add(dh2.mul(f.1));
        rho2.lt(V::splat(1.0)).and(V::splat(1.0))
    }
}

/// The range parts in single precision, `[n_x, n_y, n_z, H]` per point,
/// made once per pass: each point is a candidate of about k others, and
/// gathering 16 bytes already converted is cheaper than converting 32 each
/// time (mean shift 3.5 % of the instructions of a fandisk run in the
/// conversion alone).
fn range_table(ranges: &[Range]) -> Vec<[f32; 4]> {
    ranges
        .par_iter()
        .map(|r| [r.n[0] as f32, r.n[1] as f32, r.n[2] as f32, r.h as f32])
        .collect()
}

/// `(Σ w, Σ w (p_j - o))` over the candidates `nb` with weights `w` (in
/// the order of `nb`): the spatial part of the mode, in double precision.
///
/// The candidate in slot `s` goes to lane `s % 4` of each sum and the lanes
/// are added as `(l0 + l1) + (l2 + l3)`: a fixed order given by the slots
/// alone, which `meanshift/avx2.rs` follows four slots at a time (one
/// sequential sum per component took 17 instructions per candidate, a
/// fifth of the mean shift at k = 68).
#[inline(always)]
fn spatial_sums(positions: &[Vec3], o: Vec3, nb: &[u32], w: &[f32]) -> (f64, Vec3) {
    let mut l = [[0.0f64; 4]; 4];
    for (s, (&j, &w)) in nb.iter().zip(w).enumerate() {
        let w = w as f64;
        let d = geom::sub(positions[j as usize], o);
        let lane = s % 4;
        l[0][lane] += w;
        l[1][lane] += w * d[0];
        l[2][lane] += w * d[1];
        l[3][lane] += w * d[2];
    }
    let [sw, x, y, z] = simd::sum_lanes(l);
    (sw, [x, y, z])
}

/// Lanes of the weight sums: one AVX register of f32, two SSE registers.
const LANES: usize = 8;

/// Columns of [`Candidates::cols`].
const COLUMNS: usize = 5;

/// The candidates `N_k(i) ∪ {i}` of one mean shift, their range parts in
/// single-precision columns padded to a whole number of lanes, so that the
/// weights and weighted sums of all candidates are computed in one
/// vectorised loop. Padding slots have `h = f32::MAX`: their range distance
/// is infinite and their weight 0 under either kernel, and they add
/// exactly +0 to every lane's sum (a lane's sum is never -0), so the
/// padding does not change any result.
#[derive(Default)]
struct Candidates {
    /// Five columns of `padded` floats one after the other: `n_x`, `n_y`,
    /// `n_z`, `H`, and the weight of each candidate at the current step.
    /// One buffer, so one length to resize and check per point (five were
    /// 5 % of the mean shift's instructions at k = 12).
    cols: Vec<f32>,
    /// The length of each column: the candidates padded to whole lanes.
    padded: usize,
    /// `p_i^r` in full precision: where M starts. The point itself is kept
    /// out of the columns and its terms are added in double precision, so
    /// that a point alone in its window stays exactly where it is.
    first: Range,
    /// Its weight at the current step.
    w0: f32,
    /// `M` before the last update.
    last: Range,
}

impl Candidates {
    // Inlined into the kernel: compiled with its instruction set (VEX
    // three-operand forms on the AVX2 path, no register copies).
    #[inline(always)]
    fn gather(&mut self, table: &[[f32; 4]], ranges: &[Range], i: usize, nb: &[u32]) {
        let len = nb.len();
        let padded = len.div_ceil(LANES) * LANES;
        // Only resized (the buffer is reused from point to point): every
        // slot of the four range columns is written below, and the weights
        // before they are read.
        self.cols.resize(COLUMNS * padded, 0.0);
        self.padded = padded;
        let (nx, rest) = self.cols.split_at_mut(padded);
        let (ny, rest) = rest.split_at_mut(padded);
        let (nz, rest) = rest.split_at_mut(padded);
        let h = &mut rest[..padded];
        // The rows of whole quads transposed into the columns (SSE2 is part
        // of baseline x86-64), the rest one by one.
        // SAFETY: every column is `padded >= nb.len()` long.
        #[cfg(target_arch = "x86_64")]
        let s = unsafe { sse2::gather_quads(table, nb, [&mut *nx, &mut *ny, &mut *nz, &mut *h]) };
        #[cfg(not(target_arch = "x86_64"))]
        let s = 0;
        for (s, &q) in nb.iter().enumerate().skip(s) {
            [nx[s], ny[s], nz[s], h[s]] = table[q as usize];
        }
        for s in len..padded {
            (nx[s], ny[s], nz[s], h[s]) = (0.0, 0.0, 0.0, f32::MAX);
        }
        self.first = ranges[i];
    }

    /// The weights of the candidates at the last [`Candidates::weigh`], in
    /// the order of `nb`, padding included.
    #[inline(always)]
    fn weights(&self) -> &[f32] {
        &self.cols[4 * self.padded..COLUMNS * self.padded]
    }
}

/// The weight `g(rho(M^r, q^r)²)` of Eq. 2 of one candidate with range
/// `q = [n_x, n_y, n_z, H]` at the mean-shift point `m` (the same layout),
/// both in single precision, and the weight with the sign of `M_n · n_q`
/// (so that `ws n_q` is `w` times the normal aligned to `M_n`).
///
/// For unit normals, `|M_n - (±n_q)|² = 2 - 2 |M_n · n_q|` (see
/// [`Profile`]). The lanes of `meanshift/lanes.rs` do these operations, in
/// this order, for eight candidates at once.
#[inline(always)]
fn candidate_weight<G: Profile>(m: [f32; 4], q: [f32; 4], factors: (f32, f32)) -> (f32, f32) {
    let d = m[0] * q[0] + m[1] * q[1] + m[2] * q[2];
    let dh = m[3] - q[3];
    let m1 = 1.0 - d.abs();
    let m1 = if m1 > 0.0 { m1 } else { 0.0 };
    let w = G::weight(m1, dh * dh, factors);
    (w, f32::from_bits(w.to_bits() ^ (d.to_bits() & (1 << 31))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range(n: Vec3, h: f64) -> Range {
        Range {
            n: geom::normalized(n).unwrap(),
            h,
        }
    }

    #[test]
    fn converges_to_the_dominant_mode_not_the_mean() {
        // A point whose normal is a blend, among 8 neighbours near +Z and 3
        // near +X: the mode is near +Z, far from the weighted mean of all.
        let mut ranges = vec![range([0.5, 0.0, 1.0], 0.05)];
        for i in 0..8 {
            ranges.push(range([0.02 * (i as f64 - 4.0), 0.01, 1.0], 0.01));
        }
        for i in 0..3 {
            ranges.push(range([1.0, 0.02 * i as f64, 0.0], 0.01));
        }
        let positions: Vec<Vec3> = (0..ranges.len()).map(|i| [i as f64, 0.0, 0.0]).collect();
        let nb: Vec<u32> = (1..ranges.len() as u32).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 50,
            epsilon: 1e-6,
        };
        let m = ms.mode_of(&positions, &ranges, 0, &nb);
        assert!(
            m.range.n[2].abs() > 0.99,
            "mode normal {:?} after {}",
            m.range.n,
            m.steps
        );
        assert!(m.steps > 1 && m.steps < 50);
        // The spatial part is pulled towards the +Z points (indices 1..=8).
        assert!(m.x[0] > 3.0 && m.x[0] < 6.0, "{:?}", m.x);
        // Epanechnikov: a flat window; with this bandwidth the +Z points are
        // inside it and the +X points outside, so the mode ignores +X.
        let e = MeanShift {
            kernel: Kernel::Epanechnikov,
            bandwidth: Bandwidth {
                normal: 0.6,
                curvature: 0.2,
            },
            ..ms
        };
        let m = e.mode_of(&positions, &ranges, 0, &nb);
        assert!(m.range.n[2].abs() > 0.99, "{:?}", m.range.n);
        assert!(m.x[0] <= 8.0);
        // With a window too narrow to reach any neighbour, the point stays.
        let narrow = MeanShift {
            kernel: Kernel::Epanechnikov,
            ..ms
        };
        let m = narrow.mode_of(&positions, &ranges, 0, &nb);
        assert!(geom::dist2(m.range.n, ranges[0].n) < 1e-24 && m.range.h == ranges[0].h);
        assert_eq!(m.x, positions[0]);
    }

    #[test]
    fn a_point_at_its_mode_stays() {
        let ranges = vec![range([0.0, 0.0, 1.0], 0.0); 5];
        let positions: Vec<Vec3> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 20,
            epsilon: 1e-3,
        };
        let m = ms.mode_of(&positions, &ranges, 0, &[1, 2, 3, 4]);
        assert_eq!(m.steps, 1);
        assert_eq!(m.range.n, [0.0, 0.0, 1.0]);
        assert!((m.x[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn sign_of_neighbour_normals_does_not_matter() {
        let mut ranges = vec![range([0.1, 0.0, 1.0], 0.01)];
        for i in 0..6 {
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            ranges.push(range([s * 0.01 * i as f64, 0.0, s], 0.01));
        }
        let flipped: Vec<Range> = ranges
            .iter()
            .map(|r| Range {
                n: geom::scale(r.n, -1.0),
                h: r.h,
            })
            .collect();
        let positions: Vec<Vec3> = (0..7).map(|i| [i as f64, 0.0, 0.0]).collect();
        let nb: Vec<u32> = (1..7).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 20,
            epsilon: 1e-9,
        };
        let a = ms.mode_of(&positions, &ranges, 0, &nb);
        let mut b_in = ranges.clone();
        b_in[1..].copy_from_slice(&flipped[1..]);
        let b = ms.mode_of(&positions, &b_in, 0, &nb);
        assert_eq!(a.range.n, b.range.n);
        assert_eq!(a.x, b.x);
    }

    /// The weight loop on every [`Lanes`] gives, slot by slot, the bits of
    /// [`candidate_weight`], and sums that are those weights added per lane
    /// in single precision, the lanes folded as [`Lanes::sum_f64`] says,
    /// and the point's own terms added in double precision.
    #[test]
    fn the_weight_lanes_are_the_scalar_weight() {
        let mut rnd = crate::core::test_rng::unit(23);
        // 37 candidates: four whole lanes of eight and a partial one.
        let ranges: Vec<Range> = (0..38)
            .map(|i| {
                let s = if i % 3 == 0 { -1.0 } else { 1.0 };
                range([rnd() - 0.5, rnd() - 0.5, s * (rnd() + 0.2)], 0.1 * rnd())
            })
            .collect();
        let table = range_table(&ranges);
        let nb: Vec<u32> = (1..ranges.len() as u32).collect();
        let m = range([0.1, -0.2, 1.0], 0.05);
        let inv = (1.0 / (0.3f32 * 0.3), 1.0 / (0.04f32 * 0.04));

        type Run = (Vec<u32>, [u64; 5]);
        unsafe fn run<V: Lanes, G: Profile>(c: &mut Candidates, m: Range, inv: (f32, f32)) -> Run {
            let (sw, sn, sh) = c.weigh::<V, G>(m, inv.0, inv.1);
            (
                c.weights().iter().map(|w| w.to_bits()).collect(),
                [sw, sn[0], sn[1], sn[2], sh].map(f64::to_bits),
            )
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn run_avx2<G: Profile>(c: &mut Candidates, m: Range, inv: (f32, f32)) -> Run {
            run::<simd::avx2::Avx8, G>(c, m, inv)
        }
        fn check<G: Profile>(
            c: &mut Candidates,
            m: Range,
            inv: (f32, f32),
            nb: &[u32],
            table: &[[f32; 4]],
        ) {
            // The reference: candidate_weight slot by slot (padding slots
            // as `gather` leaves them), summed into lane `s % 8`.
            let f = G::factors(inv.0, inv.1);
            let m32 = [m.n[0] as f32, m.n[1] as f32, m.n[2] as f32, m.h as f32];
            let mut lanes = [[0.0f32; LANES]; 5];
            let mut weights = Vec::new();
            for s in 0..nb.len().div_ceil(LANES) * LANES {
                let q = nb
                    .get(s)
                    .map_or([0.0, 0.0, 0.0, f32::MAX], |&j| table[j as usize]);
                let (w, ws) = candidate_weight::<G>(m32, q, f);
                weights.push(w.to_bits());
                let terms = [w, ws * q[0], ws * q[1], ws * q[2], w * q[3]];
                for (lane, t) in lanes.iter_mut().zip(terms) {
                    lane[s % LANES] += t;
                }
            }
            let fold = |l: [f32; LANES]| {
                let l = l.map(|v| v as f64);
                ((l[0] + l[4]) + (l[2] + l[6])) + ((l[1] + l[5]) + (l[3] + l[7]))
            };
            let p = c.first;
            let (w0, ws0) = candidate_weight::<G>(m32, table[0], f);
            let (w0, ws0) = (w0 as f64, ws0 as f64);
            let a = lanes.map(fold);
            let sums = [
                w0 + a[0],
                ws0 * p.n[0] + a[1],
                ws0 * p.n[1] + a[2],
                ws0 * p.n[2] + a[3],
                w0 * p.h + a[4],
            ];
            let want: Run = (weights, sums.map(f64::to_bits));
            assert!(want.0.iter().any(|&w| w != 0), "some weight");
            // SAFETY: `Scalar8` is plain Rust; SSE2 is baseline x86-64.
            assert_eq!(
                unsafe { run::<simd::scalar::Scalar8, G>(c, m, inv) },
                want,
                "Scalar8"
            );
            #[cfg(target_arch = "x86_64")]
            {
                assert_eq!(
                    unsafe { run::<simd::sse2::Sse8, G>(c, m, inv) },
                    want,
                    "Sse8"
                );
                simd::require(Isa::Avx2);
                // SAFETY: the CPU has AVX2 (required above).
                assert_eq!(unsafe { run_avx2::<G>(c, m, inv) }, want, "Avx8");
            }
        }
        let mut c = Candidates::default();
        c.gather(&table, &ranges, 0, &nb);
        check::<Gaussian>(&mut c, m, inv, &nb, &table);
        check::<Epanechnikov>(&mut c, m, inv, &nb, &table);
    }
}
