//! Step 1a: the spatial neighbourhoods `N_k(i)`.
//!
//! `N_k(i)` is the k nearest neighbours of `v_i`, the point itself excluded,
//! ordered by (distance, global point index). Ordering by the global index
//! breaks ties between equidistant points the same way whichever subset of the
//! cloud (tile) is loaded and whichever thread asks, so the set and its order
//! are a property of the cloud alone.

use super::geom::Vec3;
use kiddo::{ImmutableKdTree, QueryResultItem, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZeroUsize;

/// A fixed rotation applied to the coordinates the kd-tree sees. kiddo splits
/// x, y, z in turn and is 2–3× slower on axis-aligned flat terrain; a rotation
/// restores its speed. It is the same for every region, so distances (and
/// therefore neighbourhoods and ties) are the same in every tiling.
const TREE_ROTATION: [[f64; 3]; 3] = [
    // (1/3) [[2, -1, 2], [2, 2, -1], [-1, 2, 2]]: a rotation by 60° about
    // (1, 1, 1), orthonormal to the last bit (its entries are thirds), so
    // distances in tree coordinates equal true distances to ~1e-16 and the
    // completeness test's margin covers them. It tilts every axis-aligned
    // plane away from the axes.
    [2.0 / 3.0, -1.0 / 3.0, 2.0 / 3.0],
    [2.0 / 3.0, 2.0 / 3.0, -1.0 / 3.0],
    [-1.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0],
];

#[inline]
fn tree_coords(p: Vec3) -> Vec3 {
    let r = &TREE_ROTATION;
    [
        r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2],
        r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2],
        r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2],
    ]
}

/// Up to this k a plain k-NN query is the faster one; above it, a radius
/// query around a guessed radius (measured on fandisk, 100 000 points,
/// k = 70, one thread: 0.61 s for k-NN queries, 0.30 s for radius queries;
/// `benches/pipeline.rs`, `knn_bare_kiddo/70` against `step1_knn_graph/70`).
const SORTED_QUERY_MAX: usize = 24;

/// The radius query asks for this factor times the previous squared k-NN
/// radius (about 14 % farther): few enough extra points to be cheap, enough
/// that the fallback to a k-NN query is rare (4 % on fandisk at k = 70).
const RADIUS_MARGIN: f64 = 1.3;

/// Relative margin for kiddo's rounding of squared distances (a few ulps).
const SLACK: f64 = 1e-9;

/// The k-nearest-neighbour graph of a region: `k` local indices per point.
#[derive(Clone, Debug)]
pub struct KnnGraph {
    /// Neighbours per point (the same for every point of the region).
    pub k: usize,
    /// `k` local indices per point, nearest first.
    pub neighbors: Vec<u32>,
    /// Squared distance (in tree coordinates) to the k-th neighbour.
    pub radius2: Vec<f64>,
}

impl KnnGraph {
    /// `N_k(i)` as local indices, nearest first.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.neighbors[i * self.k..(i + 1) * self.k]
    }

    /// Number of points in the graph.
    pub fn len(&self) -> usize {
        self.radius2.len()
    }

    /// Whether the graph has no points.
    pub fn is_empty(&self) -> bool {
        self.radius2.is_empty()
    }

    /// The k-NN radius of point `i`.
    #[inline]
    pub fn radius(&self, i: usize) -> f64 {
        self.radius2[i].sqrt()
    }

    /// Builds `N_k(i)` for every point of a region with the given positions
    /// and global ids, in parallel. Every position must be finite. `k` is
    /// clamped to `positions.len() - 1`.
    pub fn build(positions: &[Vec3], ids: &[u64], k: usize) -> KnnGraph {
        NeighborIndex::new(positions, ids).graph(k)
    }
}

/// A kd-tree over a region's points, answering `N_k(i)` queries.
pub struct NeighborIndex<'a> {
    ids: &'a [u64],
    rotated: Vec<Vec3>,
    tree: Option<ImmutableKdTree<f64, 3>>,
}

/// Per-thread query state: kiddo's scratch, a candidate buffer, and the
/// squared k-NN radius of the previous query (a guess for the next one:
/// queries come in spatial order).
type Scratch = (
    kiddo::QueryScratch<kiddo::Eytzinger, f64, 3>,
    Vec<(f64, u64, u32)>,
    f64,
);

impl<'a> NeighborIndex<'a> {
    /// Builds the tree. Every position must be finite.
    pub fn new(positions: &[Vec3], ids: &'a [u64]) -> NeighborIndex<'a> {
        assert_eq!(positions.len(), ids.len());
        let rotated: Vec<Vec3> = positions.par_iter().map(|&p| tree_coords(p)).collect();
        // Construction fails only for an empty slice.
        let tree = ImmutableKdTree::new_from_slice(&rotated).ok();
        NeighborIndex { ids, rotated, tree }
    }

    fn scratch(&self) -> Scratch {
        let s = match &self.tree {
            Some(t) => t.create_scratch::<SquaredEuclidean<f64>>(),
            None => Default::default(),
        };
        (s, Vec::new(), 0.0)
    }

    /// Writes `N_k(i)` into `out` (length k, k < number of points) and
    /// returns the squared k-NN radius.
    ///
    /// Distances are computed here, in one fixed order, not taken from
    /// kiddo: its radius and k-NN queries may round the same distance
    /// differently in the last bit, and the neighbourhood must not depend
    /// on which query a tile happened to use. kiddo only proposes
    /// candidates; a margin of `SLACK` covers its rounding.
    fn query(&self, i: usize, out: &mut [u32], scratch: &mut Scratch) -> f64 {
        let k = out.len();
        let Some(tree) = &self.tree else { return 0.0 };
        let (scratch, cand, guess) = scratch;
        let q = &self.rotated[i];
        let (ids, pts) = (self.ids, &self.rotated);
        // Candidates as (squared distance, global id, local index), the
        // point itself left out.
        let collect = |cand: &mut Vec<(f64, u64, u32)>, found: &[QueryResultItem<(), u32, f64>]| {
            cand.clear();
            cand.extend(found.iter().filter(|r| r.item as usize != i).map(|r| {
                let p = &pts[r.item as usize];
                let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
                (dx * dx + dy * dy + dz * dz, ids[r.item as usize], r.item)
            }));
        };
        let by_key =
            |a: &(f64, u64, u32), b: &(f64, u64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        // Sorts the candidates and keeps the first k if every point that
        // could beat the k-th is surely among them: kiddo returned every
        // point within `covered` (its own rounding aside).
        let settle = |cand: &mut Vec<(f64, u64, u32)>, covered: f64| -> bool {
            if cand.len() < k {
                return false;
            }
            if cand.len() > k {
                cand.select_nth_unstable_by(k - 1, by_key);
                cand.truncate(k);
            }
            cand.sort_unstable_by(by_key);
            cand[k - 1].0 < covered * (1.0 - SLACK)
        };

        // For large k, first try every point within a little more than the
        // previous query's k-NN radius: kiddo collects a radius query
        // without keeping it ordered, twice as fast as a k-NN query. If at
        // least k other points are inside, their k smallest by (distance,
        // id) are exactly N_k(i): every point outside is farther than all
        // of them, and every point tied with the k-th is inside too.
        if k > SORTED_QUERY_MAX && *guess > 0.0 {
            let radius = *guess * RADIUS_MARGIN;
            let found = tree
                .query(q)
                .within::<SquaredEuclidean<f64>>(radius)
                .unsorted()
                .execute();
            collect(cand, &found);
            if settle(cand, radius) {
                return self.emit(cand, out, guess);
            }
        }
        // A k-NN query for the point itself, its k neighbours and one more.
        // Every point not returned is at least as far as the farthest one
        // returned; if the k-th is strictly nearer than that, it is exact.
        let ask = NonZeroUsize::new((k + 2).min(pts.len())).unwrap_or(NonZeroUsize::MIN);
        let found = tree
            .query(q)
            .nearest_n::<SquaredEuclidean<f64>>(ask)
            .with_scratch(scratch)
            .execute();
        collect(cand, &found);
        let farthest = cand.iter().fold(0.0f64, |m, c| m.max(c.0));
        let all_returned = found.len() == pts.len();
        if settle(
            cand,
            if all_returned {
                f64::INFINITY
            } else {
                farthest
            },
        ) {
            return self.emit(cand, out, guess);
        }
        // Ties (or near-ties) at the k-th distance: collect every point up
        // to it, with margin, and order them by (distance, id).
        let cutoff = cand[k.min(cand.len()) - 1].0;
        let radius = cutoff * (1.0 + 4.0 * SLACK) + f64::MIN_POSITIVE;
        let all = tree
            .query(q)
            .within::<SquaredEuclidean<f64>>(radius)
            .unsorted()
            .execute();
        let mut wider = Vec::new();
        collect(&mut wider, &all);
        if wider.len() >= k {
            *cand = wider;
            settle(cand, f64::INFINITY);
        }
        self.emit(cand, out, guess)
    }

    /// Writes the first `out.len()` candidates' local indices (repeating the
    /// last if there are fewer, which a consistent tree never gives); their
    /// k-th squared distance is the next query's guess and the return value.
    fn emit(&self, cand: &[(f64, u64, u32)], out: &mut [u32], guess: &mut f64) -> f64 {
        let Some(last) = cand.get(out.len().min(cand.len()).wrapping_sub(1)).copied() else {
            return 0.0;
        };
        for (idx, slot) in out.iter_mut().enumerate() {
            *slot = cand.get(idx).unwrap_or(&last).2;
        }
        *guess = last.0;
        last.0
    }

    /// `N_k(i)` for every point.
    pub fn graph(&self, k: usize) -> KnnGraph {
        let queries: Vec<u32> = (0..self.rotated.len() as u32).collect();
        self.graph_of(&queries, k)
    }

    /// `N_k(i)` for the points `queries` (local indices), in that order: row
    /// `r` of the result belongs to point `queries[r]`.
    pub fn graph_of(&self, queries: &[u32], k: usize) -> KnnGraph {
        let k = k.min(self.rotated.len().saturating_sub(1));
        if k == 0 {
            return KnnGraph {
                k,
                neighbors: Vec::new(),
                radius2: vec![0.0; queries.len()],
            };
        }
        let mut neighbors = vec![0u32; queries.len() * k];
        let mut radius2 = vec![0.0f64; queries.len()];
        neighbors
            .par_chunks_mut(k)
            .zip(radius2.par_iter_mut())
            .zip(queries.par_iter())
            .for_each_init(
                || self.scratch(),
                |scratch, ((out, r2), &i)| *r2 = self.query(i as usize, out, scratch),
            );
        KnnGraph {
            k,
            neighbors,
            radius2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(positions: &[Vec3], ids: &[u64], i: usize, k: usize) -> Vec<u32> {
        let q = tree_coords(positions[i]);
        let mut all: Vec<(f64, u64, u32)> = (0..positions.len())
            .filter(|&j| j != i)
            .map(|j| {
                let p = tree_coords(positions[j]);
                let d = (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum::<f64>();
                (d, ids[j], j as u32)
            })
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.iter().take(k).map(|c| c.2).collect()
    }

    #[test]
    fn matches_brute_force_on_a_lattice_with_ties() {
        // An integer lattice has many equidistant neighbours: ties everywhere.
        let mut pts = Vec::new();
        for x in 0..7 {
            for y in 0..6 {
                for z in 0..2 {
                    pts.push([x as f64, y as f64, z as f64]);
                }
            }
        }
        // Global ids in a scrambled order, so tie-breaking by id is visible.
        let ids: Vec<u64> = (0..pts.len() as u64).map(|i| (i * 37) % 101).collect();
        // k above SORTED_QUERY_MAX takes the radius-query path.
        for k in [1, 4, 6, 12, 25, 30, 40, 83] {
            let g = KnnGraph::build(&pts, &ids, k);
            for i in 0..pts.len() {
                assert_eq!(g.of(i), &brute(&pts, &ids, i, k)[..], "k={k} i={i}");
            }
        }
    }

    #[test]
    fn matches_brute_force_on_a_line_of_heavy_duplicates() {
        // The fuzzer's case: ~300 points on x = y = z, most of them
        // repeated, where the k-th distance is tied by many points.
        let pts: Vec<Vec3> = (0..300)
            .map(|i| {
                let t = ((i * 7) % 23) as f64 * 0.125;
                [t, t, t]
            })
            .collect();
        let ids: Vec<u64> = (0..pts.len() as u64).rev().collect();
        for k in [1, 5, 14, 20, 24, 25, 40, 100, 299] {
            let g = KnnGraph::build(&pts, &ids, k);
            for i in 0..pts.len() {
                assert_eq!(g.of(i), &brute(&pts, &ids, i, k)[..], "k={k} i={i}");
            }
        }
    }

    #[test]
    fn duplicates_are_neighbours_and_self_is_excluded() {
        let pts = vec![[0.0; 3], [0.0; 3], [0.0; 3], [1.0, 0.0, 0.0]];
        let ids = vec![0, 1, 2, 3];
        let g = KnnGraph::build(&pts, &ids, 2);
        assert_eq!(g.of(0), &[1, 2]);
        assert_eq!(g.of(1), &[0, 2]);
        assert_eq!(g.of(3), &[0, 1]);
        assert_eq!(g.radius2[0], 0.0);
    }

    #[test]
    fn fewer_points_than_k() {
        let pts = vec![[0.0; 3], [1.0, 0.0, 0.0]];
        let g = KnnGraph::build(&pts, &[0, 1], 12);
        assert_eq!(g.k, 1);
        assert_eq!(g.of(0), &[1]);
        let single = KnnGraph::build(&[[0.0; 3]], &[0], 12);
        assert_eq!(single.k, 0);
    }
}
