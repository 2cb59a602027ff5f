//! Step 3: clustering of similar modes.
//!
//! Two neighbours `i` and `j ∈ N_k(i)` are *mode-similar* when their modes
//! are close in space and in range (`rho < 1`, Eq. 8 applied to the modes).
//! The influence region of `i` (the paper's Fig. 4) is
//! `Q_i = { j ∈ N_k(i) : mode-similar(i, j) }`, the intersection of the
//! spatial and range neighbours (Eq. 9). Segment labels are the connected
//! components of the mode-similarity graph, each named by its smallest
//! global point index, so the label does not depend on tiling or threads.

use super::geom::{self, Vec3};
use super::meanshift::Mode;
use super::neighbors::KnnGraph;
use super::params::Clustering;
use super::range::Bandwidth;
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

    /// Total size of all influence regions.
    pub fn total(&self) -> usize {
        self.member.iter().filter(|&&m| m).count()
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
        let k = graph.k;
        let mut member = vec![false; graph.neighbors.len()];
        if k > 0 {
            member.par_chunks_mut(k).enumerate().for_each(|(i, flags)| {
                for (flag, &j) in flags.iter_mut().zip(graph.of(i)) {
                    *flag = self.similar(&modes[i], &modes[j as usize], spacing[i]);
                }
            });
        }
        InfluenceRegions { k, member }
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
            // Path halving: point `a` at its grandparent (still <= a).
            let gp = self.parent[p as usize].load(Ordering::Acquire);
            if gp != p {
                let _ = self.parent[a as usize].compare_exchange_weak(
                    p,
                    gp,
                    Ordering::AcqRel,
                    Ordering::Acquire,
                );
            }
            a = p;
        }
    }

    fn union(&self, a: u32, b: u32) {
        loop {
            let (ra, rb) = (self.find(a), self.find(b));
            if ra == rb {
                return;
            }
            let (hi, lo) = if ra > rb { (ra, rb) } else { (rb, ra) };
            // Fails only if another thread linked `hi` meanwhile: retry
            // from the new roots.
            if self.parent[hi as usize]
                .compare_exchange(hi, lo, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                return;
            }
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
            parent: (0..n as u32).map(AtomicU32::new).collect(),
        };
        (0..n).into_par_iter().for_each(|i| {
            if include(i) {
                for (&j, &member) in graph.of(i).iter().zip(regions.of(i)) {
                    if member {
                        f.union(i as u32, j);
                    }
                }
            }
        });
        let smallest: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(u64::MAX)).collect();
        (0..n).into_par_iter().for_each(|i| {
            smallest[f.find(i as u32) as usize].fetch_min(ids[i], Ordering::Relaxed);
        });
        (0..n)
            .into_par_iter()
            .map(|i| smallest[f.find(i as u32) as usize].load(Ordering::Relaxed))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_the_smallest_id_of_each_component_in_any_thread_count() {
        let mut x = 99u64;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let (n, k) = (3000usize, 6usize);
        let graph = KnnGraph {
            k,
            neighbors: (0..n * k).map(|_| (rnd() % n as u64) as u32).collect(),
            radius2: vec![0.0; n],
        };
        // Sparse edges: many components of many sizes.
        let regions = InfluenceRegions {
            k,
            member: (0..n * k).map(|_| rnd() % 7 == 0).collect(),
        };
        let ids: Vec<u64> = (0..n as u64).map(|i| (i * 7919) % 3001).collect();
        let include = |i: usize| i % 11 != 0;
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
