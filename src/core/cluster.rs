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

/// Disjoint sets over local indices with the smallest global id as the name
/// of each set.
pub struct Segments {
    parent: Vec<u32>,
}

impl Segments {
    fn find(&mut self, mut a: u32) -> u32 {
        while self.parent[a as usize] != a {
            let p = self.parent[a as usize];
            self.parent[a as usize] = self.parent[p as usize];
            a = p;
        }
        a
    }

    /// Connected components of the graph with an edge `i–j` for every
    /// `j ∈ Q_i` (and only for points with `include[i]`); returns for each
    /// point the smallest global id of its component.
    pub fn labels(
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        ids: &[u64],
        include: impl Fn(usize) -> bool,
    ) -> Vec<u64> {
        let n = graph.len();
        let mut s = Segments {
            parent: (0..n as u32).collect(),
        };
        for i in 0..n {
            if !include(i) {
                continue;
            }
            for (slot, &j) in graph.of(i).iter().enumerate() {
                if regions.contains(i, slot) {
                    let (a, b) = (s.find(i as u32), s.find(j));
                    if a != b {
                        // Union by smaller global id: the root is the name.
                        if ids[a as usize] < ids[b as usize] {
                            s.parent[b as usize] = a;
                        } else {
                            s.parent[a as usize] = b;
                        }
                    }
                }
            }
        }
        (0..n as u32).map(|i| ids[s.find(i) as usize]).collect()
    }
}
