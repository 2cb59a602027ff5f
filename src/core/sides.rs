//! Thin parts: the two sides of a sheet in one neighbourhood, told apart.
//!
//! Where a part is thinner than a neighbourhood (a plate, a blade, a fin a
//! few noise σ thick), `N_k(i)` holds points of both faces. Unoriented PCA
//! normals of the two faces are the same line, so neither the range kernel
//! nor the clustering separates them, and the filter pulls both faces to
//! the middle (a thin plate at σ = 0.5 %, thickness 4σ, came out *farther*
//! from the surface than the noisy input). The side test looks at the
//! offsets `d_j = <n_i, v_j − v_i>` of the neighbours along the point's
//! normal: one face gives one noisy cluster of offsets, two faces give two
//! clusters with an empty band between them. When the offsets split so,
//! the neighbours on the other face are left out of the point's plane fit
//! (step 1), of its mean-shift candidates (step 2) and of its influence
//! region (steps 3 and 4), from the second pass on: on the noisy input the
//! two faces' offsets overlap into one cluster and the test rarely splits
//! (a thin plate 4σ thick at σ = 0.5 %: 173 of 100 000 points), while it
//! costs a read of every neighbourhood.
//!
//! The test of point `i` reads only the positions of `N_k(i) ∪ {i}` and a
//! normal of `i`'s own: it is local to one graph hop, as every other input
//! of those steps, so the tiled engine computes it exactly where it
//! computes the steps (no orientation, no traversal of the graph), and it
//! is the same in any thread count.
//!
//! The split is Otsu's: the offsets in [`BINS`] bins, the cut between two
//! bins that maximises the variance between the two classes, each class at
//! least a tenth of the points. It is taken only when the classes' means
//! are [`SEPARATION`] pooled standard deviations apart *and* at most
//! [`BAND`] of the points lie in the middle third between the means: a
//! single noisy face (one Gaussian) gives about 2.7 deviations and a fifth
//! of its points in that band, a curved face (offsets spread evenly) 3.5
//! and a third, two faces 4σ apart about 4 and a twelfth. Simulated, with
//! k + 1 = 65 offsets: a single face is split for 0.4 % of its points, an
//! evenly spread one for 7 %, two faces 4σ apart for 67 % (75 % when one
//! face has a quarter of the points), 6σ apart for all.

#[cfg(target_arch = "x86_64")]
mod avx2;

use super::geom::{self, Vec3};
use super::neighbors::KnnGraph;
use super::range::Range;
use super::simd::Isa;
use rayon::prelude::*;

/// Below this many neighbours the test is not made: with 25 offsets a
/// single noisy face splits for 4–8 % of its points (simulated), too many
/// to pay; the default k is 24 only where the noise is well below the
/// spacing, and then a sheet a few σ thick is thinner than the sampling
/// can show anyway.
pub const MIN_NEIGHBOURS: usize = 32;
/// Bins of the offsets' histogram.
pub const BINS: usize = 16;
/// Distance of the two classes' means, in pooled standard deviations.
pub const SEPARATION: f64 = 3.3;
/// Largest fraction of the points in the middle third between the means.
pub const BAND: f64 = 0.10;

/// Where a neighbourhood splits: offsets in bins below `bin` are one
/// class, the rest the other.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cut {
    lo: f64,
    scale: f64,
    bin: usize,
    centre_below: bool,
}

impl Cut {
    #[inline(always)]
    fn bin_of(lo: f64, scale: f64, d: f64) -> usize {
        // `scale` maps the range onto [0, BINS]; the largest offset lands
        // on BINS itself and belongs to the last bin.
        (((d - lo) * scale) as usize).min(BINS - 1)
    }

    /// Whether a neighbour at offset `d` is on the centre's side.
    #[inline(always)]
    pub fn keeps(&self, d: f64) -> bool {
        (Cut::bin_of(self.lo, self.scale, d) < self.bin) == self.centre_below
    }
}

/// The offset of `q` from `v` along `n`.
#[inline(always)]
fn offset(n: Vec3, v: Vec3, q: Vec3) -> f64 {
    geom::dot(n, geom::sub(q, v))
}

/// The offsets of `nb` from `v` along `normal` into `offsets`, in the
/// order of `nb`, and their range with the centre's offset 0. The read of
/// the neighbours' positions is the test's largest cost (the cache misses;
/// 1 M points at k = 128: `perf` gave it more than the rest of the test),
/// so AVX2 does it four neighbours at a time (`sides/avx2.rs`).
#[inline(always)]
fn offsets_and_range(
    isa: Isa,
    positions: &[Vec3],
    v: Vec3,
    normal: Vec3,
    nb: &[u32],
    offsets: &mut Vec<f64>,
) -> (f64, f64) {
    match isa {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected (or
        // listed as available) on a CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe {
            avx2::offsets_and_range(positions, v, normal, nb, offsets)
        },
        _ => {
            offsets.clear();
            offsets.extend(nb.iter().map(|&j| offset(normal, v, positions[j as usize])));
            range_of(offsets)
        }
    }
}

/// The range of 0 and `offsets`. Comparisons, not `f64::min`/`max`: the
/// same bounds (a NaN offset changes neither, and whether a bound is -0 or
/// +0 changes no bin and no scale), in one instruction each.
#[inline(always)]
fn range_of(offsets: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for &d in offsets {
        if d < lo {
            lo = d;
        }
        if d > hi {
            hi = d;
        }
    }
    (lo, hi)
}

/// The side test of point `centre` with neighbours `nb` along `normal`:
/// `Some` when the neighbourhood holds two faces. `offsets` is left with
/// the neighbours' offsets, in the order of `nb` (one read of their
/// positions: those are the cache misses).
pub fn cut(
    positions: &[Vec3],
    centre: usize,
    nb: &[u32],
    normal: Vec3,
    offsets: &mut Vec<f64>,
) -> Option<Cut> {
    cut_on(Isa::detect(), positions, centre, nb, normal, offsets)
}

/// [`cut`] with the offsets read by the kernel of `isa`, which must be one
/// of [`Isa::available`]. The result is the same for every `isa`.
fn cut_on(
    isa: Isa,
    positions: &[Vec3],
    centre: usize,
    nb: &[u32],
    normal: Vec3,
    offsets: &mut Vec<f64>,
) -> Option<Cut> {
    if nb.len() < MIN_NEIGHBOURS {
        return None;
    }
    let (lo, hi) = offsets_and_range(isa, positions, positions[centre], normal, nb, offsets);
    if hi <= lo || !(hi - lo).is_finite() {
        return None;
    }
    let scale = BINS as f64 / (hi - lo);
    let Histogram { count, sum, sum2 } = Histogram::of(lo, scale, offsets);
    let n = nb.len() + 1;
    let smallest = (n / 10).max(4);
    // Otsu: the cut with the largest n_l n_r (m_r - m_l)², in bin order
    // (the first of equals); the classes' sums of squares about their
    // means are taken at that cut only.
    let (total, total2) = (sum.iter().sum::<f64>(), sum2.iter().sum::<f64>());
    let (mut nl, mut sl, mut s2l) = (0usize, 0.0f64, 0.0f64);
    // (between, bin, n_l, sum of squares left, m_l, m_r)
    let mut best: Option<(f64, usize, usize, f64, f64, f64)> = None;
    for b in 1..BINS {
        nl += count[b - 1];
        sl += sum[b - 1];
        s2l += sum2[b - 1];
        let nr = n - nl;
        if nl < smallest || nr < smallest {
            continue;
        }
        let ml = sl / nl as f64;
        let mr = (total - sl) / nr as f64;
        let between = (nl * nr) as f64 * (mr - ml) * (mr - ml);
        if best.is_none_or(|(bb, ..)| between > bb) {
            best = Some((between, b, nl, s2l, ml, mr));
        }
    }
    let (_, bin, nl, s2l, ml, mr) = best?;
    let nr = n - nl;
    let var_l = (s2l - nl as f64 * ml * ml).max(0.0) / nl as f64;
    let var_r = ((total2 - s2l) - nr as f64 * mr * mr).max(0.0) / nr as f64;
    let pooled = (var_l * nl as f64 + var_r * nr as f64) / (n - 2) as f64;
    let sep = mr - ml;
    if sep * sep < SEPARATION * SEPARATION * pooled {
        return None;
    }
    let (band_lo, band_hi) = (ml + sep / 3.0, mr - sep / 3.0);
    let in_band = |d: f64| d > band_lo && d < band_hi;
    let band = usize::from(in_band(0.0)) + offsets.iter().filter(|&&d| in_band(d)).count();
    if band as f64 > BAND * n as f64 {
        return None;
    }
    Some(Cut {
        lo,
        scale,
        bin,
        centre_below: Cut::bin_of(lo, scale, 0.0) < bin,
    })
}

/// The offsets' histogram: per bin, how many, their sum and their sum of
/// squares, each sum in the order of the offsets.
struct Histogram {
    count: [usize; BINS],
    sum: [f64; BINS],
    sum2: [f64; BINS],
}

impl Histogram {
    /// The histogram of the centre's offset 0 and `offsets` over `BINS`
    /// bins from `lo`, `scale` bins a unit.
    ///
    /// (Tried: every offset added to all 16 bins, +0 to the others, so
    /// that the bins are lanes of fixed arrays, the same bits without the
    /// read of a bin waiting for its last write; the compiler kept the
    /// lanes in memory and the test took 4.7 times as long.)
    #[inline(always)]
    fn of(lo: f64, scale: f64, offsets: &[f64]) -> Histogram {
        let mut h = Histogram {
            count: [0; BINS],
            sum: [0.0; BINS],
            sum2: [0.0; BINS],
        };
        for d in std::iter::once(0.0).chain(offsets.iter().copied()) {
            let b = Cut::bin_of(lo, scale, d);
            h.count[b] += 1;
            h.sum[b] += d;
            h.sum2[b] += d * d;
        }
        h
    }
}

/// Scratch space of the side test, one per thread.
#[derive(Default)]
pub struct Scratch {
    offsets: Vec<f64>,
    kept: Vec<u32>,
}

/// The neighbours of `centre` on its own side, when the side test splits
/// its neighbourhood along `normal`; `None` when it does not.
pub fn own_side<'s>(
    positions: &[Vec3],
    centre: usize,
    nb: &[u32],
    normal: Vec3,
    scratch: &'s mut Scratch,
) -> Option<&'s [u32]> {
    let c = cut(positions, centre, nb, normal, &mut scratch.offsets)?;
    scratch.kept.clear();
    scratch.kept.extend(
        nb.iter()
            .zip(&scratch.offsets)
            .filter(|(_, &d)| c.keeps(d))
            .map(|(&j, _)| j),
    );
    Some(&scratch.kept)
}

/// Step 1 on a thin part: the range of every point whose neighbourhood
/// splits along its normal, refitted to its own side (the plane of two
/// faces has the right normal but the faces' distance in its surface
/// variation). Returns which points were refitted, for the side test of
/// steps 2–4 at the same positions ([`SideMask::find_refitted`]).
///
/// Only the first `upto` points are tested (a region's points beyond are
/// ones whose ranges no kept result reads; see `Region::set_hop_ends`).
pub fn refit_ranges(
    positions: &[Vec3],
    graph: &KnnGraph,
    ranges: &mut [Range],
    upto: usize,
) -> Refitted {
    if graph.k < MIN_NEIGHBOURS {
        return Refitted { split: Vec::new() };
    }
    let split = ranges
        .par_iter_mut()
        .enumerate()
        .map_init(Scratch::default, |scratch, (i, r)| {
            if i >= upto {
                return false;
            }
            match own_side(positions, i, graph.of(i), r.n, scratch) {
                Some(kept) => {
                    *r = super::range::pca(positions, i, kept).0;
                    true
                }
                None => false,
            }
        })
        .collect();
    Refitted { split }
}

/// The points whose neighbourhoods [`refit_ranges`] split. Every other
/// point kept the range whose normal the test read, so at the same
/// positions the test of steps 2–4, along the range normal, is the same
/// test and splits none of them: only the refitted points, whose normal
/// changed, need it again (in memory that halves the side test's cost).
pub struct Refitted {
    /// Per point; empty where the test is not made (k below
    /// [`MIN_NEIGHBOURS`]).
    split: Vec<bool>,
}

impl Refitted {
    /// The refit's decisions made elsewhere at these positions, one a
    /// point (out of core: by the regions owning the points, each in its
    /// complete neighbourhood).
    pub fn from_split(split: Vec<bool>) -> Refitted {
        Refitted { split }
    }

    /// Whether point `i`'s range was refitted to its own side.
    #[inline]
    pub fn split(&self, i: usize) -> bool {
        self.split.get(i).is_some_and(|&s| s)
    }
}

/// Which slots of `N_k(i)` are on `i`'s side, for every point whose
/// neighbourhood splits along its range normal.
///
/// Rows are kept for the points that split only (a few in a thousand):
/// a row for every point was k bytes a point, 122 MiB of a 1 M-point run's
/// peak at k = 128.
pub struct SideMask {
    k: usize,
    /// Per point, its row of `keep`; [`NO_ROW`] where it does not split.
    row: Vec<u32>,
    /// The rows of the points that split, in point order.
    keep: Vec<bool>,
}

/// The row of a point whose neighbourhood does not split.
const NO_ROW: u32 = u32::MAX;

impl SideMask {
    /// The mask of a region at its current positions and ranges; `None`
    /// when no neighbourhood splits (no thin part: the common case, at the
    /// cost of one read of the offsets).
    /// Only the first `upto` points are tested (the later ones do not
    /// split): a region's points whose steps 2-4 no kept result reads.
    pub fn find(
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
        upto: usize,
    ) -> Option<SideMask> {
        SideMask::find_where(positions, ranges, graph, |i| i < upto)
    }

    /// [`SideMask::find`] where [`refit_ranges`] gave `ranges` (`refitted`)
    /// at these same positions: the same mask, testing only the refitted
    /// points (the others cannot split, see [`Refitted`]) among the first
    /// `upto`.
    pub fn find_refitted(
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
        refitted: &Refitted,
        upto: usize,
    ) -> Option<SideMask> {
        let split = &refitted.split;
        if !split.par_iter().any(|&s| s) {
            return None;
        }
        debug_assert_eq!(split.len(), positions.len());
        SideMask::find_where(positions, ranges, graph, |i| i < upto && split[i])
    }

    /// The mask, the test made for the points `tested` selects (the
    /// others do not split).
    fn find_where(
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
        tested: impl Fn(usize) -> bool + Sync,
    ) -> Option<SideMask> {
        if graph.k < MIN_NEIGHBOURS {
            return None;
        }
        let cuts: Vec<(usize, Cut)> = (0..positions.len())
            .into_par_iter()
            .map_init(Vec::new, |offsets, i| {
                tested(i)
                    .then(|| cut(positions, i, graph.of(i), ranges[i].n, offsets))
                    .flatten()
                    .map(|c| (i, c))
            })
            .flatten()
            .collect();
        if cuts.is_empty() {
            return None;
        }
        let k = graph.k;
        let mut row = vec![NO_ROW; positions.len()];
        for (r, &(i, _)) in cuts.iter().enumerate() {
            row[i] = r as u32;
        }
        let mut keep = vec![true; cuts.len() * k];
        keep.par_chunks_mut(k)
            .zip(&cuts)
            .for_each(|(flags, &(i, c))| {
                let (v, n) = (positions[i], ranges[i].n);
                for (flag, &j) in flags.iter_mut().zip(graph.of(i)) {
                    *flag = c.keeps(offset(n, v, positions[j as usize]));
                }
            });
        Some(SideMask { k, row, keep })
    }

    /// Whether `i`'s neighbourhood splits.
    #[inline]
    pub fn splits(&self, i: usize) -> bool {
        self.row[i] != NO_ROW
    }

    /// Flags of the slots of `N_k(i)` on `i`'s side; `i` must split.
    #[inline]
    pub fn of(&self, i: usize) -> &[bool] {
        let r = self.row[i] as usize;
        &self.keep[r * self.k..(r + 1) * self.k]
    }

    /// The neighbours of `i` on its side into `out`.
    pub fn own_side(&self, i: usize, nb: &[u32], out: &mut Vec<u32>) {
        out.clear();
        out.extend(
            nb.iter()
                .zip(self.of(i))
                .filter(|(_, &k)| k)
                .map(|(&j, _)| j),
        );
    }

    /// Number of points whose neighbourhood splits.
    pub fn count(&self) -> usize {
        self.keep.len() / self.k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::test_rng;

    /// A noisy sheet at z = 0, and (with `gap`) a second one at z = gap.
    fn sheets(n: usize, noise: f64, gap: Option<f64>, seed: u64) -> Vec<Vec3> {
        let mut u = test_rng::unit(seed);
        let mut normal = move || {
            // Box–Muller.
            let (a, b) = (u().max(1e-300), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        (0..n)
            .map(|i| {
                let z = match gap {
                    Some(g) if i % 2 == 1 => g,
                    _ => 0.0,
                };
                let (x, y) = ((i % 97) as f64 / 97.0, ((i * 31) % 101) as f64 / 101.0);
                [
                    x + 0.001 * normal(),
                    y + 0.001 * normal(),
                    z + noise * normal(),
                ]
            })
            .collect()
    }

    fn split_fraction(pts: &[Vec3], k: usize) -> f64 {
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let g = KnnGraph::build(pts, &ids, k);
        let mut offsets = Vec::new();
        let split = (0..pts.len())
            .filter(|&i| cut(pts, i, g.of(i), [0.0, 0.0, 1.0], &mut offsets).is_some())
            .count();
        split as f64 / pts.len() as f64
    }

    #[test]
    fn one_face_rarely_splits_two_faces_do() {
        // Spacing about 0.01; noise 0.004; the second face 6σ above.
        let one = split_fraction(&sheets(8000, 0.004, None, 3), 64);
        let two = split_fraction(&sheets(8000, 0.004, Some(0.024), 3), 64);
        assert!(one < 0.02, "one face split for {one}");
        assert!(two > 0.9, "two faces split for {two}");
    }

    #[test]
    fn the_centre_keeps_its_own_face() {
        let pts = sheets(8000, 0.004, Some(0.024), 5);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let g = KnnGraph::build(&pts, &ids, 64);
        let mut scratch = Scratch::default();
        let (mut checked, mut kept_total, mut wrong_total) = (0, 0, 0);
        // The face a point was drawn on (`sheets`: odd indices above).
        let face = |i: usize| i % 2 == 1;
        for i in 0..pts.len() {
            if let Some(kept) = own_side(&pts, i, g.of(i), [0.0, 0.0, 1.0], &mut scratch) {
                checked += 1;
                let wrong = kept
                    .iter()
                    .filter(|&&j| face(j as usize) != face(i))
                    .count();
                // A point whose noise takes it past the middle (3σ: one in
                // 700) is sorted with the other face, as it should be.
                kept_total += kept.len();
                wrong_total += wrong;
            }
        }
        assert!(
            wrong_total * 100 <= kept_total,
            "{wrong_total} of {kept_total} kept on the other face"
        );
        assert!(checked > 7000);
    }

    /// The test as first written: the bins indexed, `f64::min`/`max`,
    /// the classes' variances at every better cut. [`cut`] must give the
    /// same decisions and the same cuts.
    fn cut_as_written(positions: &[Vec3], centre: usize, nb: &[u32], normal: Vec3) -> Option<Cut> {
        if nb.len() < MIN_NEIGHBOURS {
            return None;
        }
        let v = positions[centre];
        let offsets: Vec<f64> = nb
            .iter()
            .map(|&j| offset(normal, v, positions[j as usize]))
            .collect();
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for &d in &offsets {
            lo = lo.min(d);
            hi = hi.max(d);
        }
        if hi <= lo || !(hi - lo).is_finite() {
            return None;
        }
        let scale = BINS as f64 / (hi - lo);
        let (mut count, mut sum, mut sum2) = ([0usize; BINS], [0.0f64; BINS], [0.0f64; BINS]);
        for d in std::iter::once(0.0).chain(offsets.iter().copied()) {
            let b = Cut::bin_of(lo, scale, d);
            count[b] += 1;
            sum[b] += d;
            sum2[b] += d * d;
        }
        let n = nb.len() + 1;
        let smallest = (n / 10).max(4);
        let (total, total2) = (sum.iter().sum::<f64>(), sum2.iter().sum::<f64>());
        let (mut nl, mut sl, mut s2l) = (0usize, 0.0f64, 0.0f64);
        let mut best: Option<(f64, usize, f64, f64, f64, f64)> = None;
        for b in 1..BINS {
            nl += count[b - 1];
            sl += sum[b - 1];
            s2l += sum2[b - 1];
            let nr = n - nl;
            if nl < smallest || nr < smallest {
                continue;
            }
            let ml = sl / nl as f64;
            let mr = (total - sl) / nr as f64;
            let between = (nl * nr) as f64 * (mr - ml) * (mr - ml);
            if best.is_none_or(|(bb, ..)| between > bb) {
                let ssl = (s2l - nl as f64 * ml * ml).max(0.0);
                let ssr = ((total2 - s2l) - nr as f64 * mr * mr).max(0.0);
                best = Some((between, b, ml, mr, ssl / nl as f64, ssr / nr as f64));
            }
        }
        let (_, bin, ml, mr, var_l, var_r) = best?;
        let nl = count[..bin].iter().sum::<usize>();
        let pooled = (var_l * nl as f64 + var_r * (n - nl) as f64) / (n - 2) as f64;
        let sep = mr - ml;
        if sep * sep < SEPARATION * SEPARATION * pooled {
            return None;
        }
        let (band_lo, band_hi) = (ml + sep / 3.0, mr - sep / 3.0);
        let in_band = |d: f64| d > band_lo && d < band_hi;
        let band = usize::from(in_band(0.0)) + offsets.iter().filter(|&&d| in_band(d)).count();
        if band as f64 > BAND * n as f64 {
            return None;
        }
        Some(Cut {
            lo,
            scale,
            bin,
            centre_below: Cut::bin_of(lo, scale, 0.0) < bin,
        })
    }

    #[test]
    fn the_cut_is_the_one_first_written() {
        // One face, faces 2σ to 6σ apart (the undecided middle included),
        // along the sheets' normal and along tilted ones.
        let mut offsets = Vec::new();
        let (mut cases, mut splits) = (0, 0);
        for (seed, gap) in [None, Some(0.008), Some(0.012), Some(0.016), Some(0.024)]
            .into_iter()
            .enumerate()
        {
            let pts = sheets(4000, 0.004, gap, 11 + seed as u64);
            let ids: Vec<u64> = (0..pts.len() as u64).collect();
            let g = KnnGraph::build(&pts, &ids, 48);
            for normal in [[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.48, 0.0, 0.877]] {
                for i in 0..pts.len() {
                    let c = cut(&pts, i, g.of(i), normal, &mut offsets);
                    assert_eq!(c, cut_as_written(&pts, i, g.of(i), normal), "point {i}");
                    cases += 1;
                    splits += usize::from(c.is_some());
                }
            }
        }
        // Both decisions are exercised.
        assert!(
            splits > cases / 10 && splits < cases * 9 / 10,
            "{splits} of {cases}"
        );
    }

    #[test]
    fn the_offsets_and_cuts_are_the_same_on_every_isa() {
        let pts = sheets(3000, 0.004, Some(0.012), 17);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        // Rows of 32 to 39 neighbours: every length of the last quad.
        for k in 32..40 {
            let g = KnnGraph::build(&pts, &ids, k);
            for normal in [[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]] {
                for i in 0..pts.len() {
                    let (mut want, mut got) = (Vec::new(), Vec::new());
                    let want_range =
                        offsets_and_range(Isa::Baseline, &pts, pts[i], normal, g.of(i), &mut want);
                    let want_cut = cut_on(Isa::Baseline, &pts, i, g.of(i), normal, &mut want);
                    for isa in crate::core::simd::isas_under_test() {
                        let r = offsets_and_range(isa, &pts, pts[i], normal, g.of(i), &mut got);
                        let bits = |v: &[f64]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&got), bits(&want), "{isa:?}, k = {k}, point {i}");
                        assert_eq!(r, want_range, "{isa:?}, k = {k}, point {i}");
                        let c = cut_on(isa, &pts, i, g.of(i), normal, &mut got);
                        assert_eq!(c, want_cut, "{isa:?}, k = {k}, point {i}");
                    }
                }
            }
        }
    }

    #[test]
    fn after_the_refit_only_the_refitted_points_are_tested_again() {
        // Faces 4σ apart: about two thirds of the neighbourhoods split.
        let pts = sheets(8000, 0.004, Some(0.016), 13);
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        let g = KnnGraph::build(&pts, &ids, 64);
        let (mut ranges, _) = crate::core::range::estimate_with_spacing(&pts, &g);
        let n = pts.len();
        let refitted = refit_ranges(&pts, &g, &mut ranges, n);
        let all = SideMask::find(&pts, &ranges, &g, n).expect("the sheets split");
        let some = SideMask::find_refitted(&pts, &ranges, &g, &refitted, n).expect("the same");
        assert_eq!((&all.row, &all.keep), (&some.row, &some.keep));
        let refits = refitted.split.iter().filter(|&&s| s).count();
        assert!(
            refits > 0 && refits < pts.len() * 9 / 10,
            "{refits} refitted"
        );
    }

    #[test]
    fn small_neighbourhoods_are_not_tested() {
        let pts = sheets(2000, 0.004, Some(0.024), 7);
        assert_eq!(split_fraction(&pts, MIN_NEIGHBOURS - 1), 0.0);
    }
}
