//! Step 3: clustering of similar modes.
//!
//! Two neighbours `i` and `j ∈ N_k(i)` are *mode-similar* when their modes
//! are close in space and in range (`rho < 1`, Eq. 8 applied to the modes).
//! The influence region of `i` (the paper's Fig. 4) is
//! `Q_i = { j ∈ N_k(i) : mode-similar(i, j) }`, the intersection of the
//! spatial and range neighbours (Eq. 9). Segment labels are the connected
//! components of the mode-similarity graph, each named by its smallest
//! global point index, so the label does not depend on tiling or threads.
//!
//! The pairwise test is `PairTest::similar` here, and four neighbours at a
//! time, with the same flags, in `cluster/avx2.rs`.

#[cfg(target_arch = "x86_64")]
mod avx2;

use super::geom::{self, Vec3};
use super::meanshift::Mode;
use super::neighbors::KnnGraph;
use super::params::Clustering;
use super::range::Bandwidth;
use super::sides::SideMask;
use super::simd::Isa;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

/// `Q_i` for every point: one flag per slot of `N_k(i)`.
#[derive(Clone, Debug)]
pub struct InfluenceRegions {
    k: usize,
    member: Vec<bool>,
}

impl InfluenceRegions {
    /// `Q_i = N_k(i)` for every point: no clustering.
    pub fn all(graph: &KnnGraph) -> InfluenceRegions {
        InfluenceRegions {
            k: graph.k,
            member: vec![true; graph.neighbors.len()],
        }
    }

    /// Whether the `slot`-th neighbour of `i` is in `Q_i`.
    #[inline]
    pub fn contains(&self, i: usize, slot: usize) -> bool {
        self.member[i * self.k + slot]
    }

    /// Flags of `Q_i`, aligned with `graph.of(i)`.
    #[inline]
    pub fn of(&self, i: usize) -> &[bool] {
        &self.member[i * self.k..(i + 1) * self.k]
    }

    /// Leaves the neighbours on the other face of a thin part out of every
    /// `Q_i` ([`SideMask`]).
    pub fn keep_sides(&mut self, sides: &SideMask) {
        self.member
            .par_chunks_mut(self.k)
            .enumerate()
            .filter(|(i, _)| sides.splits(*i))
            .for_each(|(i, row)| {
                for (m, &keep) in row.iter_mut().zip(sides.of(i)) {
                    *m &= keep;
                }
            });
    }

    /// Total size of all influence regions.
    pub fn total(&self) -> usize {
        self.member.par_iter().filter(|&&m| m).count()
    }
}

/// The mode-similarity test of step 3.
#[derive(Clone, Copy, Debug)]
pub struct ModeSimilarity {
    pub clustering: Clustering,
    pub bandwidth: Bandwidth,
    /// Pairwise: `r` in units of the point's local spacing.
    /// Octree: the absolute cell size.
    pub radius: f64,
}

impl ModeSimilarity {
    #[inline]
    fn cell(&self, x: Vec3) -> [i64; 3] {
        // Cells keyed to the region's coordinate origin, which is the
        // cloud's global origin: every tile cuts the same cells.
        [
            (x[0] / self.radius).floor() as i64,
            (x[1] / self.radius).floor() as i64,
            (x[2] / self.radius).floor() as i64,
        ]
    }

    /// Whether `j`'s mode is similar to `i`'s; `spacing_i` scales `r`.
    #[inline]
    pub fn similar(&self, mi: &Mode, mj: &Mode, spacing_i: f64) -> bool {
        if self.bandwidth.rho2(&mi.range, &mj.range) >= 1.0 {
            return false;
        }
        match self.clustering {
            Clustering::Pairwise => {
                let r = self.radius * spacing_i;
                geom::dist2(mi.x, mj.x) < r * r
            }
            Clustering::Octree => self.cell(mi.x) == self.cell(mj.x),
        }
    }

    /// `Q_i` for every point of the region.
    pub fn influence_regions(
        &self,
        modes: &[Mode],
        spacing: &[f64],
        graph: &KnnGraph,
    ) -> InfluenceRegions {
        self.influence_regions_on(Isa::detect(), modes, spacing, graph)
    }

    /// [`ModeSimilarity::influence_regions`] with the pairwise test compiled
    /// for `isa`, which must be one of [`Isa::available`]. The flags are the
    /// same for every `isa`, and the same as [`ModeSimilarity::similar`]'s.
    pub fn influence_regions_on(
        &self,
        isa: Isa,
        modes: &[Mode],
        spacing: &[f64],
        graph: &KnnGraph,
    ) -> InfluenceRegions {
        self.influence_regions_of_first(isa, modes, spacing, graph, graph.len())
    }

    /// `Q_i` of the first `upto` points; the later ones' are empty (a
    /// region's halo points far from its interior, whose `Q_i` no kept
    /// result reads).
    pub fn influence_regions_of_first(
        &self,
        isa: Isa,
        modes: &[Mode],
        spacing: &[f64],
        graph: &KnnGraph,
        upto: usize,
    ) -> InfluenceRegions {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        let k = graph.k;
        let mut member = vec![false; graph.neighbors.len()];
        let upto = upto.min(graph.len());
        if k > 0 {
            let member = &mut member[..upto * k];
            match self.clustering {
                Clustering::Pairwise => {
                    member.par_chunks_mut(k).enumerate().for_each(|(i, flags)| {
                        self.pairwise_on(isa, modes, i, graph.of(i), spacing[i], flags);
                    })
                }
                Clustering::Octree => {
                    member.par_chunks_mut(k).enumerate().for_each(|(i, flags)| {
                        for (flag, &j) in flags.iter_mut().zip(graph.of(i)) {
                            *flag = self.similar(&modes[i], &modes[j as usize], spacing[i]);
                        }
                    })
                }
            }
        }
        InfluenceRegions { k, member }
    }

    #[inline(always)]
    fn pairwise_on(
        &self,
        isa: Isa,
        modes: &[Mode],
        i: usize,
        nb: &[u32],
        spacing_i: f64,
        flags: &mut [bool],
    ) {
        match isa {
            // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected
            // (or listed as available) on a CPU that has AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe {
                avx2::pairwise(self, modes, i, nb, spacing_i, flags)
            },
            _ => {
                let t = PairTest::new(self, &modes[i], spacing_i);
                for (flag, &j) in flags.iter_mut().zip(nb) {
                    *flag = t.similar(&modes[j as usize]);
                }
            }
        }
    }
}

/// [`ModeSimilarity::similar`] (pairwise) for one `i`.
struct PairTest {
    /// `x_i*`.
    x: Vec3,
    /// `(n_i*, H_i*)` as one row.
    range: [f64; 4],
    /// `h_n²`, `h_H²`, `r²`.
    hn2: f64,
    hh2: f64,
    r2: f64,
}

impl PairTest {
    #[inline(always)]
    fn new(sim: &ModeSimilarity, mi: &Mode, spacing_i: f64) -> PairTest {
        let r = sim.radius * spacing_i;
        PairTest {
            x: mi.x,
            range: *mi.range.as_row(),
            hn2: sim.bandwidth.normal * sim.bandwidth.normal,
            hh2: sim.bandwidth.curvature * sim.bandwidth.curvature,
            r2: r * r,
        }
    }

    /// The same IEEE operations in the same order as `Bandwidth::rho2` and
    /// `geom::dist2`; the sign flip of `geom::aligned` is a multiplication
    /// by ±1 (exact). A NaN `rho²` passes the range test (`rho² >= 1` is
    /// false), as there.
    #[inline(always)]
    fn similar(&self, mj: &Mode) -> bool {
        let (a, b) = (&self.range, mj.range.as_row());
        let sign = if b[0] * a[0] + b[1] * a[1] + b[2] * a[2] < 0.0 {
            -1.0
        } else {
            1.0
        };
        let d = [a[0] - b[0] * sign, a[1] - b[1] * sign, a[2] - b[2] * sign];
        let dn2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let dh = a[3] - b[3];
        let rho2 = dn2 / self.hn2 + dh * dh / self.hh2;
        let p = [
            self.x[0] - mj.x[0],
            self.x[1] - mj.x[1],
            self.x[2] - mj.x[2],
        ];
        let d2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        (rho2 < 1.0 || rho2.is_nan()) && d2 < self.r2
    }
}

/// Connected components of the mode-similarity graph, named by the
/// smallest global id in each.
pub struct Segments;

/// Concurrent disjoint sets over local indices. A root is only ever linked
/// below a smaller index, so `parent[a] <= a` always holds and the forest
/// cannot form a cycle whatever order threads link in; the components are
/// the same in every order, and so is each one's smallest global id, which
/// is the only thing read out. The output therefore does not depend on the
/// number of threads.
struct Forest {
    parent: Vec<AtomicU32>,
}

impl Forest {
    fn find(&self, mut a: u32) -> u32 {
        loop {
            let p = self.parent[a as usize].load(Ordering::Acquire);
            if p == a {
                return a;
            }
            let gp = self.parent[p as usize].load(Ordering::Acquire);
            if gp == p {
                return p;
            }
            // Path halving: point `a` at its grandparent and go on from
            // there. A plain store, no compare-and-swap: `a` is not a root
            // (and never will be again), so only other halvings write its
            // parent, and each writes an ancestor of `a` below `a` — which
            // one wins does not matter. Links only ever replace a root's
            // parent, by compare-and-swap in `union_all`.
            self.parent[a as usize].store(gp, Ordering::Release);
            a = gp;
        }
    }

    /// Joins `a`'s set with each of `bs`'. `r` starts as `a`'s root and is
    /// kept between the links instead of found again for each: it is
    /// always a node that `a` hangs below (a root once, perhaps linked
    /// below a smaller one since by another thread). So `find(b) == r`
    /// means joined already; a link of `find(b)` below a stale `r` still
    /// joins the two sets; a link of a stale `r` fails (it is no longer
    /// its own parent) and `r` is found again.
    fn union_all(&self, a: u32, bs: impl Iterator<Item = u32>) {
        let mut r = None;
        for b in bs {
            let mut ra = r.unwrap_or_else(|| self.find(a));
            // Most edges join a point to one already below `a`'s root: one
            // read tells (`ra` may have been linked below another root
            // since, but `b` is then in its set all the same).
            if b == ra || self.parent[b as usize].load(Ordering::Acquire) == ra {
                r = Some(ra);
                continue;
            }
            loop {
                let rb = self.find(b);
                if ra == rb {
                    break;
                }
                let (hi, lo) = if ra > rb { (ra, rb) } else { (rb, ra) };
                // Fails only if another thread linked `hi` meanwhile: retry
                // from the new roots.
                if self.parent[hi as usize]
                    .compare_exchange(hi, lo, Ordering::AcqRel, Ordering::Acquire)
                    .is_ok()
                {
                    // Both sets now hang below `lo`.
                    ra = lo;
                    break;
                }
                ra = self.find(ra);
            }
            r = Some(ra);
        }
    }
}

impl Segments {
    /// Connected components of the graph with an edge `i–j` for every
    /// `j ∈ Q_i` (and only for points with `include[i]`); returns for each
    /// point the smallest global id of its component.
    pub fn labels(
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        ids: &[u64],
        include: impl Fn(usize) -> bool + Sync,
    ) -> Vec<u64> {
        let n = graph.len();
        let f = Forest {
            parent: (0..n as u32).into_par_iter().map(AtomicU32::new).collect(),
        };
        (0..n).into_par_iter().for_each(|i| {
            if include(i) {
                let edges = graph.of(i).iter().zip(regions.of(i));
                f.union_all(i as u32, edges.filter(|e| *e.1).map(|e| *e.0));
            }
        });
        // Every link is in: the roots no longer change.
        let roots: Vec<u32> = (0..n as u32).into_par_iter().map(|i| f.find(i)).collect();
        let smallest: Vec<AtomicU64> = (0..n)
            .into_par_iter()
            .map(|_| AtomicU64::new(u64::MAX))
            .collect();
        roots.par_iter().zip(ids).for_each(|(&r, &id)| {
            // Read first: in a large component almost every point finds a
            // smaller id there already, and the read leaves the root's
            // cache line shared between the threads where a read-modify-
            // write would bounce it from core to core at every point.
            let s = &smallest[r as usize];
            if id < s.load(Ordering::Relaxed) {
                s.fetch_min(id, Ordering::Relaxed);
            }
        });
        roots
            .par_iter()
            .map(|&r| smallest[r as usize].load(Ordering::Relaxed))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::range::Range;

    #[test]
    fn vectorised_pairwise_test_gives_the_flags_of_similar_on_every_isa() {
        let mut rnd = crate::core::test_rng::unit(7);
        let (n, k) = (2000usize, 13usize);
        // Normals of both signs near each other, some exactly opposite, and
        // NaN curvature now and then: every branch of `similar`.
        let modes: Vec<Mode> = (0..n)
            .map(|i| {
                let n = geom::normalized([rnd() - 0.5, rnd() - 0.5, 2.0 * rnd() + 0.5]).unwrap();
                let s = if i % 3 == 0 { -1.0 } else { 1.0 };
                Mode {
                    x: [0.3 * rnd(), 0.3 * rnd(), 0.03 * rnd()],
                    range: Range {
                        n: geom::scale(n, s),
                        h: if i % 97 == 0 { f64::NAN } else { rnd() * 0.1 },
                    },
                    steps: 0,
                }
            })
            .collect();
        let spacing: Vec<f64> = (0..n).map(|_| 0.05 + 0.1 * rnd()).collect();
        let graph = KnnGraph {
            k,
            neighbors: (0..n * k).map(|_| (rnd() * n as f64) as u32).collect(),
            radius2: vec![0.0; n],
        };
        let sim = ModeSimilarity {
            clustering: Clustering::Pairwise,
            bandwidth: Bandwidth {
                normal: 0.4,
                curvature: 0.03,
            },
            radius: 2.0,
        };
        let want: Vec<bool> = (0..n)
            .flat_map(|i| {
                let (modes, spacing) = (&modes, &spacing);
                graph
                    .of(i)
                    .iter()
                    .map(move |&j| sim.similar(&modes[i], &modes[j as usize], spacing[i]))
            })
            .collect();
        let some = want.iter().filter(|&&m| m).count();
        assert!(some > n && some < n * k - n / 10, "{some}");
        for isa in crate::core::simd::isas_under_test() {
            let got = sim.influence_regions_on(isa, &modes, &spacing, &graph);
            assert_eq!(got.member, want, "{isa:?}");
        }
    }

    #[test]
    fn labels_are_the_smallest_id_of_each_component_in_any_thread_count() {
        let mut rnd = crate::core::test_rng::bits(99);
        let (n, k) = (3000usize, 6usize);
        let graph = KnnGraph {
            k,
            neighbors: (0..n * k).map(|_| (rnd() % n as u64) as u32).collect(),
            radius2: vec![0.0; n],
        };
        // Sparse edges: many components of many sizes.
        let regions = InfluenceRegions {
            k,
            member: (0..n * k).map(|_| rnd().is_multiple_of(7)).collect(),
        };
        let ids: Vec<u64> = (0..n as u64).map(|i| (i * 7919) % 3001).collect();
        let include = |i: usize| !i.is_multiple_of(11);
        // Reference: sequential relabelling until nothing changes.
        let mut want = ids.clone();
        loop {
            let mut changed = false;
            for i in (0..n).filter(|&i| include(i)) {
                for (slot, &j) in graph.of(i).iter().enumerate() {
                    let j = j as usize;
                    if regions.contains(i, slot) && want[i] != want[j] {
                        let m = want[i].min(want[j]);
                        (want[i], want[j]) = (m, m);
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let got = pool.install(|| Segments::labels(&graph, &regions, &ids, include));
            assert_eq!(got, want, "{threads} threads");
        }
    }
}
