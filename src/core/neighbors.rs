//! Step 1a: the spatial neighbourhoods `N_k(i)`.
//!
//! `N_k(i)` is the k nearest neighbours of `v_i`, the point itself excluded,
//! ordered by (distance, global point index). Ordering by the global index
//! breaks ties between equidistant points the same way whichever subset of the
//! cloud (tile) is loaded and whichever thread asks, so the set and its order
//! are a property of the cloud alone.

mod grid;
mod scan;

use super::geom::Vec3;
use super::simd::Isa;
use grid::Grid;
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

/// For queries outside a block (see [`BLOCK`]): up to this k a plain k-NN
/// query is the faster one; above it, a radius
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

    /// All `i` where `ok[i]` holds and `ok[j]` holds for every
    /// `j ∈ N_k(i)`: one hop of dependency (completeness spreads so).
    ///
    /// Cost: nothing beyond a scan of `ok` where every point is complete
    /// (the whole cloud in memory); else a read of each complete point's
    /// row. A region's complete points are mostly a leading run (a step
    /// computed for the points within some hops of the interior, which come
    /// first): a row whose neighbours all lie in that run is taken by its
    /// largest index, which vectorises, instead of k look-ups of flags.
    pub fn hop(&self, ok: &[bool]) -> Vec<bool> {
        debug_assert_eq!(ok.len() * self.k, self.neighbors.len());
        let run = ok.iter().position(|&v| !v).unwrap_or(ok.len());
        if run == ok.len() {
            return ok.to_vec();
        }
        let run32 = run as u32;
        (0..ok.len())
            .into_par_iter()
            .map(|i| {
                if !ok[i] {
                    return false;
                }
                let row = self.of(i);
                (i < run && row.iter().fold(0u32, |m, &j| m.max(j)) < run32)
                    || row.iter().all(|&j| ok[j as usize])
            })
            .collect()
    }

    /// Builds `N_k(i)` for every point of a region with the given positions
    /// and global ids, in parallel. Every position must be finite. `k` is
    /// clamped to `positions.len() - 1`.
    pub fn build(positions: &[Vec3], ids: &[u64], k: usize) -> KnnGraph {
        NeighborIndex::new(positions, ids).graph(k)
    }
}

/// A region's points, answering `N_k(i)` queries: from a uniform grid for
/// whole sets of queries, from a kd-tree for the rest.
pub struct NeighborIndex<'a> {
    ids: &'a [u64],
    /// What the block scans are compiled for (see [`scan`]).
    isa: Isa,
    rotated: Vec<Vec3>,
    /// Built on first use: the grid path answers a whole region without
    /// it, and building it was a sixth of a k = 12 graph's time.
    tree: std::sync::OnceLock<Option<ImmutableKdTree<f64, 3>>>,
    /// The grid of the first whole-region query set, and its k.
    grid: std::sync::OnceLock<(usize, Option<Grid>)>,
}

/// A candidate neighbour: squared distance, global id, local index.
type Cand = (f64, u64, u32);

/// Per-thread query state: kiddo's scratch (made when the tree is first
/// queried), a candidate buffer, and the
/// squared k-NN radius of the previous query (a guess for the next one:
/// queries come in spatial order); buffers for [`smallest_sorted`].
type Scratch = (
    Option<kiddo::QueryScratch<kiddo::Eytzinger, f64, 3>>,
    Vec<Cand>,
    f64,
    SortBuf,
    Block,
);

/// The buffers of [`smallest_sorted`]: sort keys, the candidates kept, and
/// the scratch of [`scan::sort_distinct`].
type SortBuf = (Vec<u64>, Vec<Cand>, Vec<u64>);

/// Queries answered together from one shared candidate set (see
/// [`NeighborIndex::query_block`]). Measured on a noisy sphere of 100 000
/// points, one thread: the graph at k = 12 in 0.11 s and at k = 68 in
/// 0.28 s, against 0.17 s and 0.53 s with one tree query per point; 8 and
/// 32 were no better.
const BLOCK: usize = 16;
/// A block whose points spread farther than this many guessed k-NN radii
/// from their centre is halved: each query filters the whole shared list,
/// which grows with the square of the block's radius plus the k-NN radius.
const BLOCK_SPREAD: f64 = 1.0;

/// The shared candidates of a block of queries, in columns.
#[derive(Default)]
struct Block {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    id: Vec<u64>,
    local: Vec<u32>,
    /// Squared distances of the candidates to the current query.
    d2: Vec<f64>,
    /// The largest squared k-NN radius of the previous block: the guess
    /// for the next one.
    reach2: f64,
}

/// Margin (on squared radii) of the block's guess.
const BLOCK_MARGIN: f64 = 1.3;

/// Margin (on squared radii) of a query's first threshold in a block: the
/// previous query's squared k-NN radius times this.
const QUERY_MARGIN: f64 = 1.25;

impl Block {
    /// Makes the points `items` (local indices) the shared candidates.
    /// `n` is the number of `items`.
    fn fill(&mut self, n: usize, items: impl Iterator<Item = u32>, pts: &[Vec3], ids: &[u64]) {
        // Written by index into columns already at length: no capacity
        // check per element, as `push` had.
        self.x.resize(n, 0.0);
        self.y.resize(n, 0.0);
        self.z.resize(n, 0.0);
        self.id.resize(n, 0);
        self.local.resize(n, 0);
        let cols = (self.x.iter_mut().zip(self.y.iter_mut())).zip(
            self.z
                .iter_mut()
                .zip(self.id.iter_mut().zip(self.local.iter_mut())),
        );
        let mut filled = 0;
        for (((x, y), (z, (id, local))), item) in cols.zip(items) {
            let p = &pts[item as usize];
            (*x, *y, *z, *id, *local) = (p[0], p[1], p[2], ids[item as usize], item);
            filled += 1;
        }
        assert_eq!(filled, n, "a block's candidate count");
        self.d2.resize(self.x.len(), 0.0);
    }
}

/// The order of `N_k(i)`: by distance, ties by global id.
#[inline]
fn by_key(a: &Cand, b: &Cand) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Bits of a sort key that hold the candidate's position in the list.
const IDX_BITS: u32 = 20;
const IDX_MASK: u64 = (1 << IDX_BITS) - 1;

/// Leaves in `cand` its `k` smallest elements by [`by_key`], in that order
/// (all of them if there are fewer).
///
/// Sorting 24-byte tuples through a comparator was half the cost of a
/// k = 68 graph. Here the sort runs on `u64` keys: the squared distance's
/// bits (monotonic for non-negative floats) with the low `IDX_BITS`
/// replaced by the candidate's position, which Rust sorts with its fast
/// integer paths. Truncation can only merge distances within a relative
/// 2^-32 of each other, never reorder them; an insertion pass with the full
/// key then fixes the order inside such groups, and the selection keeps
/// every candidate whose truncated key ties with the k-th.
fn smallest_sorted(isa: Isa, cand: &mut Vec<Cand>, k: usize, buf: &mut SortBuf) {
    let (keys, out, padded) = buf;
    if cand.len() > IDX_MASK as usize {
        if cand.len() > k {
            cand.select_nth_unstable_by(k - 1, by_key);
            cand.truncate(k);
        }
        cand.sort_unstable_by(by_key);
        return;
    }
    keys.clear();
    keys.extend(cand.iter().enumerate().map(|(i, c)| sort_key(c.0, i)));
    smallest_of_keys(isa, keys, k, |j| cand[j], (out, padded));
    std::mem::swap(cand, out);
}

/// The truncated sort key of [`smallest_sorted`] for distance `d2` of the
/// candidate at position `pos < 2^IDX_BITS`.
#[inline(always)]
fn sort_key(d2: f64, pos: usize) -> u64 {
    (d2.to_bits() & !IDX_MASK) | pos as u64
}

/// Up to this many keys, [`smallest_of_keys`] sorts them all rather than
/// selecting first; up to 128 (`scan/avx512.rs`) where the CPU sorts
/// them by a network (fandisk, 100 000 points, k = 68: the k-NN graph
/// 0.139–0.178 s with selection and `sort_unstable`, 0.111–0.140 s by the
/// network, five alternating runs). A counting sort on the distances, which
/// are close to uniform in d², was no faster at k = 68 than selection and
/// `sort_unstable`; nor was a bucket sort with as many buckets as keys,
/// linear in d².
const SORT_ALL_MAX: usize = 48;

/// The core of [`smallest_sorted`]: `keys` are [`sort_key`]s of candidates
/// `get(pos)`; leaves the `k` smallest candidates by [`by_key`] in `out`.
#[inline(always)]
fn smallest_of_keys(
    isa: Isa,
    keys: &mut [u64],
    k: usize,
    get: impl Fn(usize) -> Cand,
    (out, padded): (&mut Vec<Cand>, &mut Vec<u64>),
) {
    let mut len = keys.len();
    if len > SORT_ALL_MAX && k > 0 && !scan::sorts_without_branches(isa, len) {
        keys.select_nth_unstable(k - 1);
        let t = keys[k - 1] & !IDX_MASK;
        len = k;
        for r in k..keys.len() {
            if keys[r] & !IDX_MASK == t {
                keys.swap(len, r);
                len += 1;
            }
        }
    }
    let keys = &mut keys[..len];
    scan::sort_distinct(isa, keys, padded);
    if len > k && k > 0 {
        // Every key tied with the k-th (truncated) goes on to the exact
        // comparison below.
        let t = keys[k - 1] & !IDX_MASK;
        len = k + keys[k..]
            .iter()
            .take_while(|&&x| x & !IDX_MASK == t)
            .count();
    }
    let keys = &keys[..len];
    out.clear();
    out.extend(keys.iter().map(|&x| get((x & IDX_MASK) as usize)));
    for a in 1..out.len() {
        let mut b = a;
        while b > 0 && by_key(&out[b - 1], &out[b]).is_gt() {
            out.swap(b - 1, b);
            b -= 1;
        }
    }
    out.truncate(k);
}

impl<'a> NeighborIndex<'a> {
    /// An index over `positions`, each of which must be finite; the
    /// search structures are built when first needed.
    pub fn new(positions: &[Vec3], ids: &'a [u64]) -> NeighborIndex<'a> {
        assert_eq!(positions.len(), ids.len());
        let rotated: Vec<Vec3> = positions.par_iter().map(|&p| tree_coords(p)).collect();
        NeighborIndex {
            ids,
            isa: Isa::detect(),
            rotated,
            tree: std::sync::OnceLock::new(),
            grid: std::sync::OnceLock::new(),
        }
    }

    /// Whether the kd-tree has been built.
    fn has_tree(&self) -> bool {
        matches!(self.tree.get(), Some(Some(_)))
    }

    /// The kd-tree, built on first use; `None` for an empty region (the
    /// only case construction fails).
    fn tree(&self) -> Option<&ImmutableKdTree<f64, 3>> {
        self.tree.get_or_init(|| kd_tree(&self.rotated)).as_ref()
    }

    /// The same index with its block scans compiled for `isa`, one of
    /// [`Isa::available`] (for comparing the paths).
    pub fn with_isa(mut self, isa: Isa) -> Self {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        self.isa = isa;
        self
    }

    fn scratch(&self) -> Scratch {
        (None, Vec::new(), 0.0, Default::default(), Block::default())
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
        let Some(tree) = self.tree() else { return 0.0 };
        let (scratch, cand, guess, buf, _) = scratch;
        let scratch = scratch.get_or_insert_with(|| tree.create_scratch::<SquaredEuclidean<f64>>());
        let q = &self.rotated[i];
        let (ids, pts) = (self.ids, &self.rotated);
        // Candidates as (squared distance, global id, local index), the
        // point itself left out.
        let collect = |cand: &mut Vec<Cand>, found: &[QueryResultItem<(), u32, f64>]| {
            cand.clear();
            cand.extend(found.iter().filter(|r| r.item as usize != i).map(|r| {
                let p = &pts[r.item as usize];
                let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
                (dx * dx + dy * dy + dz * dz, ids[r.item as usize], r.item)
            }));
        };
        // Sorts the candidates and keeps the first k if every point that
        // could beat the k-th is surely among them: kiddo returned every
        // point within `covered` (its own rounding aside).
        let mut settle = |cand: &mut Vec<Cand>, covered: f64| -> bool {
            if cand.len() < k {
                return false;
            }
            smallest_sorted(self.isa, cand, k, buf);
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

    /// `N_k(i)` for a block of queries that are close together (in the
    /// in-memory driver, consecutive in Morton order), each written as
    /// [`NeighborIndex::query`] would; returns nothing, fills `out` (k per
    /// query) and `r2`.
    ///
    /// One radius query around the block's centre `c`, with radius `R` =
    /// the block's own radius plus the previous query's k-NN radius (with
    /// margin), collects every point within `R - |q - c|` of each query `q`
    /// (triangle inequality). Each query then only filters that shared list
    /// by its own distance; its result is exact by the same argument as a
    /// radius query of its own, with `covered = min(guess, (R - |q - c|)²)`.
    /// A block that is not compact (cut across a jump of the Morton curve)
    /// is halved.
    /// A query for which the list does not settle falls back to
    /// [`NeighborIndex::query`]. The result is the same whichever path is
    /// taken, so it does not depend on how queries are grouped.
    fn query_block(&self, rows: &[u32], out: &mut [u32], r2: &mut [f64], scratch: &mut Scratch) {
        let k = out.len() / rows.len().max(1);
        let per_point = |scratch: &mut Scratch, out: &mut [u32], r2: &mut [f64]| {
            for ((&i, o), r) in rows.iter().zip(out.chunks_mut(k)).zip(r2.iter_mut()) {
                *r = self.query(i as usize, o, scratch);
            }
            scratch.4.reach2 = r2.iter().fold(0.0, |m: f64, &v| m.max(v));
        };
        let Some(tree) = self.tree() else {
            return per_point(scratch, out, r2);
        };
        let block_guess = scratch.4.reach2;
        if block_guess <= 0.0 || rows.len() < 2 {
            return per_point(scratch, out, r2);
        }
        let pts = &self.rotated;
        let mut c = [0.0; 3];
        for &i in rows {
            let p = pts[i as usize];
            c = [c[0] + p[0], c[1] + p[1], c[2] + p[2]];
        }
        let inv = 1.0 / rows.len() as f64;
        c = [c[0] * inv, c[1] * inv, c[2] * inv];
        let dist_c = |p: &Vec3| {
            let (dx, dy, dz) = (p[0] - c[0], p[1] - c[1], p[2] - c[2]);
            (dx * dx + dy * dy + dz * dz).sqrt()
        };
        let rb = rows
            .iter()
            .fold(0.0f64, |m, &i| m.max(dist_c(&pts[i as usize])));
        let reach = (block_guess * BLOCK_MARGIN).sqrt();
        // A block cut across a jump of the Morton curve is not compact: its
        // shared list would be mostly wasted.
        if rb > BLOCK_SPREAD * reach {
            if rows.len() >= 4 {
                let h = rows.len() / 2;
                let (o1, o2) = out.split_at_mut(h * k);
                let (r1, r2b) = r2.split_at_mut(h);
                self.query_block(&rows[..h], o1, r1, scratch);
                self.query_block(&rows[h..], o2, r2b, scratch);
                return;
            }
            return per_point(scratch, out, r2);
        }
        let big_r = (rb + reach) * (1.0 + 4.0 * SLACK);
        let found = tree
            .query(&c)
            .within::<SquaredEuclidean<f64>>(big_r * big_r)
            .unsorted()
            .execute();
        if found.len() > IDX_MASK as usize {
            return per_point(scratch, out, r2);
        }
        scratch
            .4
            .fill(found.len(), found.iter().map(|r| r.item), pts, self.ids);
        let failed = self.settle_from_block(rows, out, r2, scratch, |q| {
            // Shrunk by the same relative margin the radius was grown by,
            // and by the rounding of |q - c|.
            let rho = (big_r * (1.0 - 8.0 * SLACK) - dist_c(&q) * (1.0 + SLACK)).max(0.0);
            (block_guess * BLOCK_MARGIN).min(rho * rho)
        });
        for slot in failed {
            r2[slot] = self.query(
                rows[slot] as usize,
                &mut out[slot * k..(slot + 1) * k],
                scratch,
            );
        }
        scratch.4.reach2 = r2.iter().fold(0.0, |m: f64, &v| m.max(v));
    }

    /// Answers each query of `rows` from the shared candidates in the
    /// scratch's [`Block`], which must hold every point within
    /// `sqrt(covered(q))` of each query `q`; returns the slots of the
    /// queries whose k-th neighbour is not surely among them.
    ///
    /// Each query first keeps the candidates within a little more than the
    /// previous query's k-NN radius (neighbouring queries have similar
    /// radii, so few more than k are left to select from), then, if that
    /// does not settle, all within `covered`. If at least k other points
    /// are inside the threshold and the k-th is strictly nearer than it,
    /// their k smallest by (distance, id) are exactly `N_k(i)`: every point
    /// outside is farther than all of them, and every point tied with the
    /// k-th is inside too.
    fn settle_from_block(
        &self,
        rows: &[u32],
        out: &mut [u32],
        r2: &mut [f64],
        scratch: &mut Scratch,
        covered: impl Fn(Vec3) -> f64,
    ) -> Vec<usize> {
        let k = out.len() / rows.len().max(1);
        let pts = &self.rotated;
        let (_, _, guess, buf, b) = scratch;
        let mut failed = Vec::new();
        for (slot, ((&i, o), r)) in rows
            .iter()
            .zip(out.chunks_mut(k))
            .zip(r2.iter_mut())
            .enumerate()
        {
            let q = pts[i as usize];
            let covered = covered(q);
            let tight = *guess * QUERY_MARGIN;
            let thresholds: &[f64] = if tight > 0.0 && tight < covered {
                &[tight, covered]
            } else {
                &[covered]
            };
            let (keys, out_c, padded) = &mut *buf;
            let settled = thresholds.iter().any(|&t| {
                // Distances as `query` computes them (the same expression,
                // so the same bits), and the keys of the candidates within
                // `t`.
                // Grown, never shrunk: no zeroing per query.
                let room = b.x.len() + scan::KEYS_SLACK;
                if keys.len() < room {
                    keys.resize(room, 0);
                }
                let m = scan::scan(self.isa, b, q, i, t, keys);
                if m < k {
                    return false;
                }
                let bx = &*b;
                let get = |j: usize| (bx.d2[j], bx.id[j], bx.local[j]);
                smallest_of_keys(self.isa, &mut keys[..m], k, get, (out_c, padded));
                out_c[k - 1].0 < t * (1.0 - SLACK)
            });
            if settled {
                *r = self.emit(out_c, o, guess);
            } else {
                failed.push(slot);
            }
        }
        failed
    }

    /// Writes the first `out.len()` candidates' local indices (repeating the
    /// last if there are fewer, which a consistent tree never gives); their
    /// k-th squared distance is the next query's guess and the return value.
    fn emit(&self, cand: &[Cand], out: &mut [u32], guess: &mut f64) -> f64 {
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
        // A grid already laid for this k serves any number of queries (a
        // tile's halo rings after its interior).
        let grid_ready = matches!(self.grid.get(), Some((gk, Some(_))) if *gk == k);
        if queries.len() >= GRID_MIN_QUERIES || grid_ready {
            if let Some(graph) = self.graph_by_grid(queries, k) {
                return graph;
            }
        }
        let mut neighbors = vec![0u32; queries.len() * k];
        let mut radius2 = vec![0.0f64; queries.len()];
        neighbors
            .par_chunks_mut(k * BLOCK)
            .zip(radius2.par_chunks_mut(BLOCK))
            .zip(queries.par_chunks(BLOCK))
            .for_each_init(
                || self.scratch(),
                |scratch, ((out, r2), rows)| self.query_block(rows, out, r2, scratch),
            );
        KnnGraph {
            k,
            neighbors,
            radius2,
        }
    }
}

/// From this many points a kd-tree is built on every thread (kiddo's
/// default waits for 262 144): on fandisk's 100 000 points the build took
/// 14 ms on one thread, 9–10 ms on two, and the noise estimate waits for it.
const TREE_PARALLEL_MIN: usize = 32_768;

/// A kd-tree over `points`: the region's own, or the sizing subsample's;
/// `None` for no points (the only case construction fails).
fn kd_tree(points: &[Vec3]) -> Option<ImmutableKdTree<f64, 3>> {
    ImmutableKdTree::builder()
        .with_parallel_construction_threshold(TREE_PARALLEL_MIN)
        .build_from_slice(points)
        .ok()
}

/// Below this many queries the grid does not pay for itself, unless it is
/// laid already: they go through blocks of tree queries. (The noise estimate's sample of about
/// 4 000 scattered points took 451 M instructions on fandisk through the
/// tree, 503 M through the grid.)
const GRID_MIN_QUERIES: usize = 4096;
/// The grid's cell side, in units of the median k-NN radius of a sample of
/// the queries. Larger cells settle more queries in their 3 × 3 × 3 cube
/// and scan more candidates for each. For small k the unsettled queries
/// (6 % on fandisk at k = 12 with 1.2) cost more than the wider scan; for
/// larger k the scan and the longer key lists cost more.
///
/// Measured on fandisk, 100 000 points, one thread, instructions of a
/// probe that reads it, sorts it and runs `KnnGraph::build` once (the rest
/// the same in every run): 1.2, 1.3, 1.4, 1.5
/// give 1165, 1139, 1136, 1149 M at k = 12; 1.2 and 1.4 give 1253 and
/// 1216 M at k = 16, 1366 and 1392 M at k = 24. On a 1 M-point noisy
/// sphere at k = 12, one thread, 3 runs each: 0.60-0.70 s with 1.2,
/// 0.56-0.63 s with 1.4. (Earlier, at k = 68: 1.0, 1.2, 1.5 took 2003,
/// 1996, 2455 M per graph.)
fn cell_factor(k: usize) -> f64 {
    if k <= 16 {
        1.4
    } else {
        1.2
    }
}
/// Queries sampled for that median.
const CELL_SAMPLE: usize = 256;
/// A cube with more candidates than this times k + 1 (a dense spot: many
/// duplicates, say) leaves its queries to the tree.
const CUBE_MAX_PER_K: usize = 32;
/// Queries per parallel task of the grid path.
const GRID_CHUNK: usize = 1024;
/// The widest cube, in cells from the query's own, that a query unsettled
/// by its 3 × 3 × 3 cube tries before the tree. (On a 1 M-point noisy
/// sphere at k = 12, 3 % of the queries need a wider cube.)
const WIDER_MAX: u64 = 3;
/// The ratios of the sample's exact median k-NN radius to the estimate the
/// grid was laid with that keep the grid.
const CELL_TOLERANCE: std::ops::RangeInclusive<f64> = 0.8..=1.03;
/// The factor the estimate is raised by (see [`NeighborIndex::build_grid`]).
const CELL_LEEWAY: f64 = 1.1;
/// The grid is sized from a kd-tree over every this-many-th point (a
/// tree over all of them would be built for nothing: the grid path needs
/// none).
const SIZING_STRIDE: usize = 16;

/// The median (the upper one of an even count) of squared radii, as a
/// radius; `None` for none.
fn median_radius(mut r2: Vec<f64>) -> Option<f64> {
    r2.sort_unstable_by(f64::total_cmp);
    Some(r2.get(r2.len() / 2)?.sqrt())
}

/// The rows of a graph under construction, written from several tasks,
/// each row by exactly one (see [`NeighborIndex::graph_by_grid`]).
struct RowWriter {
    neighbors: *mut u32,
    radius2: *mut f64,
    k: usize,
    rows: usize,
}

// SAFETY: the pointers are only written through `write`, whose callers
// guarantee that no row is written twice.
unsafe impl Sync for RowWriter {}
unsafe impl Send for RowWriter {}

impl RowWriter {
    fn new(neighbors: &mut [u32], radius2: &mut [f64], k: usize) -> RowWriter {
        assert_eq!(neighbors.len(), radius2.len() * k);
        RowWriter {
            neighbors: neighbors.as_mut_ptr(),
            radius2: radius2.as_mut_ptr(),
            k,
            rows: radius2.len(),
        }
    }

    /// Writes row `row`.
    ///
    /// # Safety
    /// No other call, on any thread, may write the same row, and the slices
    /// given to [`RowWriter::new`] must outlive every call.
    unsafe fn write(&self, row: usize, nb: &[u32], r2: f64) {
        assert!(
            row < self.rows && nb.len() == self.k,
            "a row inside the graph"
        );
        // SAFETY: inside the slices (asserted), and this row is written by
        // this call alone (the caller's guarantee).
        unsafe {
            std::ptr::copy_nonoverlapping(nb.as_ptr(), self.neighbors.add(row * self.k), self.k);
            *self.radius2.add(row) = r2;
        }
    }
}

/// Points in a cube's row ranges.
fn cube_len(ranges: &[std::ops::Range<usize>]) -> usize {
    ranges.iter().map(|r| r.len()).sum()
}

/// Per-thread state of the grid path: the query scratch, the cube's row
/// ranges, the chunk's query indices and its unsettled slots (with where
/// their cube's first row began).
type GridScratch = (
    Scratch,
    Vec<std::ops::Range<usize>>,
    Vec<u32>,
    Vec<(usize, usize)>,
);

impl NeighborIndex<'_> {
    /// A grid for queries like `queries` at `k`: cells sized from the
    /// median k-NN radius of a sample of them, big enough that most queries
    /// settle, small enough that the cube's candidates are few.
    ///
    /// The median is first estimated (see
    /// [`NeighborIndex::estimated_knn_radius`]) and the grid laid with it;
    /// the sample's exact radii are then found in that grid, and the grid is
    /// laid again (a sort of every point: 5 % of a k = 12 graph) if they
    /// fall outside [`CELL_TOLERANCE`]. The share of queries a cube settles
    /// is steep in the cell side when the side is too small (9 % too small
    /// gave four times the wider-cube queries on a sphere) and flat when it
    /// is too large; the estimate errs low (by 3–10 % on noisy spheres), so
    /// the grid is laid [`CELL_LEEWAY`] larger.
    ///
    /// When the tree is built already, the sample's exact radii come from
    /// it instead, and the grid is laid once.
    fn build_grid(&self, queries: &[u32], k: usize) -> Option<Grid> {
        let step = (queries.len() / CELL_SAMPLE).max(1);
        let sample: Vec<u32> = queries.iter().step_by(step).copied().collect();
        if self.has_tree() {
            let exact = sample
                .par_iter()
                .map_init(
                    || (self.scratch(), vec![0u32; k]),
                    |(scratch, row), &i| self.query(i as usize, row, scratch),
                )
                .collect();
            return Grid::new(&self.rotated, cell_factor(k) * median_radius(exact)?);
        }
        let estimate = CELL_LEEWAY * self.estimated_knn_radius(&sample, k)?;
        let grid = Grid::new(&self.rotated, cell_factor(k) * estimate)?;
        let exact = sample
            .par_iter()
            .map_init(
                || (self.scratch(), vec![0u32; k], Vec::new()),
                |(scratch, row, ranges), &i| {
                    let from = grid
                        .keys()
                        .partition_point(|&key| key < grid.key_of(self.rotated[i as usize]));
                    self.query_in_cubes(&grid, (i, from), 1, row, scratch, ranges)
                },
            )
            .collect();
        let median = median_radius(exact)?;
        if CELL_TOLERANCE.contains(&(median / estimate)) {
            return Some(grid);
        }
        drop(grid);
        Grid::new(&self.rotated, cell_factor(k) * median)
    }

    /// An estimate of the median k-NN radius of `sample`, from a kd-tree over
    /// every [`SIZING_STRIDE`]-th point: there, the radius `r_m` that holds
    /// m points holds about `m · stride` of the whole cloud, and radii grow
    /// as `m^(1/d)` with the sample's dimension d (2 on a surface), which
    /// the ratio of the medians at k and k / 4 measures. (For points
    /// scattered at random, the median of the m-th radius^d is about
    /// `m - 1/3`, not m: the Gamma distribution's median.)
    fn estimated_knn_radius(&self, sample: &[u32], k: usize) -> Option<f64> {
        let n = self.rotated.len();
        let stride = if n >= SIZING_STRIDE * 4 * (k + 1) {
            SIZING_STRIDE
        } else {
            1
        };
        let sub: Vec<Vec3> = self.rotated.iter().step_by(stride).copied().collect();
        let tree = kd_tree(&sub)?;
        let ask = NonZeroUsize::new((k + 1).min(sub.len()))?;
        let k_low = (k / 4).max(1);
        let (high, low): (Vec<f64>, Vec<f64>) = sample
            .par_iter()
            .map_init(
                || tree.create_scratch::<SquaredEuclidean<f64>>(),
                |scratch, &i| {
                    let found = tree
                        .query(&self.rotated[i as usize])
                        .nearest_n::<SquaredEuclidean<f64>>(ask)
                        .with_scratch(scratch)
                        .execute();
                    // Whether the query itself is in the subsample or
                    // not, the m-th result holds about m others.
                    let at = |m: usize| {
                        found
                            .get(m.min(found.len()) - 1)
                            .map_or(0.0, |r| r.distance)
                    };
                    (at(k.min(found.len())), at(k_low))
                },
            )
            .unzip();
        let (r_high, r_low) = (median_radius(high)?, median_radius(low)?);
        if stride == 1 {
            return Some(r_high);
        }
        let dim = if r_low > 0.0 && r_high > r_low {
            let gamma_median = |m: usize| m as f64 - 1.0 / 3.0;
            ((gamma_median(k) / gamma_median(k_low)).ln() / (r_high / r_low).ln()).clamp(1.0, 3.0)
        } else {
            2.0
        };
        Some(r_high * (stride as f64).powf(-1.0 / dim))
    }

    /// [`NeighborIndex::graph_of`] with the shared candidates of each block
    /// from a [`Grid`]: the queries are taken cell by cell, each cell's
    /// queries answered together from the 3 × 3 × 3 cells around it, and
    /// those the cube does not settle one by one (see
    /// [`NeighborIndex::grid_chunk`]). `None` when no grid can be laid over
    /// the region.
    fn graph_by_grid(&self, queries: &[u32], k: usize) -> Option<KnnGraph> {
        // The grid of the first k asked for is kept: a tile asks for the
        // same k once per ring of its halo, and rebuilding the grid (a sort
        // of every loaded point) each time cost more than the rings' queries.
        let fresh;
        let grid = match self.grid.get() {
            Some((gk, g)) if *gk == k => g.as_ref()?,
            Some(_) => {
                fresh = self.build_grid(queries, k)?;
                &fresh
            }
            None => self
                .grid
                .get_or_init(|| (k, self.build_grid(queries, k)))
                .1
                .as_ref()?,
        };
        // The queries in cell order (for the whole region, the grid's own).
        let all = queries.len() == self.rotated.len()
            && queries
                .par_iter()
                .enumerate()
                .all(|(row, &i)| i as usize == row);
        let sorted;
        let (cell_keys, rows): (&[u64], &[u32]) = if all {
            (grid.keys(), grid.points())
        } else {
            sorted = grid.sort_by_cell(queries.len(), |row| {
                grid.key_of(self.rotated[queries[row] as usize])
            });
            (&sorted.0, &sorted.1)
        };
        // Each task answers its queries into buffers of its own, in cell
        // order, and writes them to their rows: no graph-sized copy in cell
        // order to permute afterwards (on a 1 M-point sphere at k = 12 the
        // permutation took 6 % of the graph's time).
        let mut neighbors = vec![0u32; queries.len() * k];
        let mut radius2 = vec![0.0f64; queries.len()];
        let rows_out = RowWriter::new(&mut neighbors, &mut radius2, k);
        cell_keys
            .par_chunks(GRID_CHUNK)
            .zip(rows.par_chunks(GRID_CHUNK))
            .for_each_init(
                || {
                    (
                        (self.scratch(), Vec::new(), Vec::new(), Vec::new()),
                        Vec::new(),
                        Vec::new(),
                    )
                },
                |(state, out, r2), (cell_keys, rows)| {
                    out.resize(rows.len() * k, 0);
                    r2.resize(rows.len(), 0.0);
                    self.grid_chunk(grid, queries, (cell_keys, rows), out, r2, state);
                    for (s, &row) in rows.iter().enumerate() {
                        // SAFETY: `rows` holds each row of `queries` exactly
                        // once (it is sorted from `0..queries.len()`, or is
                        // the grid's points, a permutation of all of them
                        // when `all`), so no two writes in any task share a
                        // row.
                        unsafe { rows_out.write(row as usize, &out[s * k..(s + 1) * k], r2[s]) };
                    }
                },
            );
        Some(KnnGraph {
            k,
            neighbors,
            radius2,
        })
    }

    /// One task of [`NeighborIndex::graph_by_grid`]: the queries at rows
    /// `order.1` of `queries`, with cell keys `order.0`, in key order, into
    /// `out` and `r2` in the same order; each cell's queries from its cube,
    /// the unsettled ones from wider cubes, or from the tree when it is
    /// built already.
    fn grid_chunk(
        &self,
        grid: &Grid,
        queries: &[u32],
        (cell_keys, order): (&[u64], &[u32]),
        out: &mut [u32],
        r2: &mut [f64],
        (scratch, ranges, rows, failed): &mut GridScratch,
    ) {
        let k = out.len() / order.len().max(1);
        let cube_max = CUBE_MAX_PER_K * (k + 1);
        let mut cursors = [0; 9];
        rows.clear();
        rows.extend(order.iter().map(|&row| queries[row as usize]));
        failed.clear();
        let mut start = 0;
        while start < order.len() {
            let cell_key = cell_keys[start];
            let end = start + cell_keys[start..].partition_point(|&key| key == cell_key);
            let c = grid.cell_of(self.rotated[rows[start] as usize]);
            grid.neighbourhood(c, &mut cursors, ranges);
            let candidates = cube_len(ranges);
            if candidates <= cube_max {
                self.fill_from_cube(&mut scratch.4, grid, ranges, candidates);
                let unsettled = self.settle_from_block(
                    &rows[start..end],
                    &mut out[start * k..end * k],
                    &mut r2[start..end],
                    scratch,
                    |q| grid.covered(q, c, 1),
                );
                failed.extend(unsettled.into_iter().map(|slot| (start + slot, cursors[0])));
            } else {
                failed.extend((start..end).map(|slot| (slot, cursors[0])));
            }
            start = end;
        }
        // A built tree answers such a query for about what a 5 × 5 × 5 cube
        // costs at k = 12, and for less at larger k (the cube grows with k);
        // but it is not worth building for them (3 % of the queries on a
        // noisy sphere at k = 12, against a build that took a sixth of the
        // graph's time).
        let tree = self.has_tree();
        for &(slot, from) in failed.iter() {
            let row = &mut out[slot * k..(slot + 1) * k];
            r2[slot] = if tree {
                self.query(rows[slot] as usize, row, scratch)
            } else {
                self.query_in_cubes(grid, (rows[slot], from), 2, row, scratch, ranges)
            };
        }
    }

    /// Makes the points of a cube of `grid` (its row `ranges`, holding
    /// `candidates` points) the shared candidates of `block`.
    fn fill_from_cube(
        &self,
        block: &mut Block,
        grid: &Grid,
        ranges: &[std::ops::Range<usize>],
        candidates: usize,
    ) {
        let cube = ranges.iter().flat_map(|r| &grid.points()[r.clone()]);
        block.fill(candidates, cube.copied(), &self.rotated, self.ids);
    }

    /// `N_k(i)` for one query from the `(2w + 1)³` cubes of cells around
    /// its own, w from `w_first` to [`WIDER_MAX`] (`from` is a position in
    /// the grid's keys near its cube's), and from the tree when they fall
    /// short or hold too many points. For the queries a 3 × 3 × 3 cube did
    /// not settle (their k-th neighbour is farther than the cube's nearest
    /// face), and the sample that checks the grid's cell side. Exact by the
    /// argument of [`NeighborIndex::settle_from_block`], like every path.
    fn query_in_cubes(
        &self,
        grid: &Grid,
        (i, from): (u32, usize),
        w_first: u64,
        out: &mut [u32],
        scratch: &mut Scratch,
        ranges: &mut Vec<std::ops::Range<usize>>,
    ) -> f64 {
        let k = out.len();
        let c = grid.cell_of(self.rotated[i as usize]);
        for w in w_first..=WIDER_MAX {
            grid.cube(c, w, from, ranges);
            let candidates = cube_len(ranges);
            // Cubes grow with w² on a surface: so does the bound.
            if candidates > CUBE_MAX_PER_K * (k + 1) * (w * w) as usize {
                break;
            }
            self.fill_from_cube(&mut scratch.4, grid, ranges, candidates);
            let mut r2 = [0.0];
            let unsettled =
                self.settle_from_block(&[i], out, &mut r2, scratch, |q| grid.covered(q, c, w));
            if unsettled.is_empty() {
                return r2[0];
            }
        }
        self.query(i as usize, out, scratch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hop_is_its_definition() {
        // Rows of mostly near indices (a region in hop order), some far;
        // complete points a leading run, then stragglers.
        let (n, k) = (2_000usize, 9usize);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let neighbors: Vec<u32> = (0..n * k)
            .map(|e| {
                let i = e / k;
                let r = next();
                if r % 10 == 0 {
                    (r >> 8) as u32 % n as u32
                } else {
                    ((i + (r >> 8) as usize % 60).saturating_sub(30)).min(n - 1) as u32
                }
            })
            .collect();
        let graph = KnnGraph {
            k,
            neighbors,
            radius2: vec![0.0; n],
        };
        for run in [0, 1, 700, 1_500, n] {
            let ok: Vec<bool> = (0..n)
                .map(|i| i < run || (i > run && next() % 3 == 0))
                .collect();
            let want: Vec<bool> = (0..n)
                .map(|i| ok[i] && graph.of(i).iter().all(|&j| ok[j as usize]))
                .collect();
            assert_eq!(graph.hop(&ok), want, "run {run}");
        }
    }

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

    /// Uniform values in [-0.5, 0.5), seeded.
    fn jitter(seed: u64) -> impl FnMut() -> f64 {
        let mut unit = crate::core::test_rng::unit(seed);
        move || unit() - 0.5
    }

    #[test]
    fn blocks_of_queries_match_brute_force_in_any_query_order() {
        // A jittered lattice: shared block lists, near-ties, and blocks cut
        // across jumps of the query order. The rows must not depend on
        // which queries share a block.
        let mut rnd = jitter(7);
        let mut pts = Vec::new();
        for a in 0..40 {
            for b in 0..40 {
                pts.push([a as f64 + 0.2 * rnd(), b as f64 + 0.2 * rnd(), 0.1 * rnd()]);
            }
        }
        let ids: Vec<u64> = (0..pts.len() as u64).map(|i| (i * 7919) % 1601).collect();
        let index = NeighborIndex::new(&pts, &ids);
        let scrambled: Vec<u32> = (0..pts.len() as u32).map(|i| (i * 37) % 1600).collect();
        for k in [3, 12, 30] {
            let g = index.graph(k);
            let s = index.graph_of(&scrambled, k);
            for i in 0..pts.len() {
                assert_eq!(g.of(i), &brute(&pts, &ids, i, k)[..], "k={k} i={i}");
            }
            for (row, &i) in scrambled.iter().enumerate() {
                assert_eq!(s.of(row), g.of(i as usize), "k={k} i={i}");
                assert_eq!(s.radius2[row], g.radius2[i as usize]);
            }
        }
    }

    #[test]
    fn the_grid_path_matches_brute_force_and_the_tree_blocks() {
        // Enough queries for the grid: a jittered lattice with a dense
        // corner (cells over the cube's candidate limit), exact duplicates
        // (ties), and a few far outliers (unsettled queries, sparse cells).
        let mut rnd = jitter(3);
        let mut pts = Vec::new();
        for a in 0..72 {
            for b in 0..72 {
                pts.push([a as f64 + 0.3 * rnd(), b as f64 + 0.3 * rnd(), 0.2 * rnd()]);
            }
        }
        for _ in 0..1500 {
            pts.push([2.0 + 0.5 * rnd(), 2.0 + 0.5 * rnd(), 0.05 * rnd()]);
        }
        for j in 0..200 {
            pts.push(pts[j * 7]);
        }
        for j in 0..5 {
            pts.push([300.0 + 40.0 * j as f64, -80.0, 25.0 * rnd()]);
        }
        let n = pts.len();
        assert!(n >= GRID_MIN_QUERIES);
        let ids: Vec<u64> = (0..n as u64).map(|i| (i * 7919) % n as u64).collect();
        let every: Vec<u32> = (0..n as u32).collect();
        let scrambled: Vec<u32> = (0..n as u32).map(|i| (i * 4999) % n as u32).collect();
        for isa in crate::core::simd::isas_under_test() {
            for k in [1, 12, 40] {
                // A fresh index per k: its first graph runs without the
                // kd-tree (sized by the subsample, unsettled queries from
                // wider cubes), the later ones with it.
                let index = NeighborIndex::new(&pts, &ids).with_isa(isa);
                let g = index.graph(k);
                let again = index.graph(k);
                assert_eq!(again.neighbors, g.neighbors, "{isa:?} k={k}");
                // Fewer queries than the grid takes: the tree blocks answer
                // them on an index without a grid, the grid laid already on
                // this one.
                let fresh = NeighborIndex::new(&pts, &ids).with_isa(isa);
                for part in every.chunks(GRID_MIN_QUERIES - 1) {
                    for t in [fresh.graph_of(part, k), index.graph_of(part, k)] {
                        for (row, &i) in part.iter().enumerate() {
                            assert_eq!(t.of(row), g.of(i as usize), "{isa:?} k={k} i={i}");
                            assert_eq!(t.radius2[row], g.radius2[i as usize]);
                        }
                    }
                }
                let s = index.graph_of(&scrambled, k);
                for (row, &i) in scrambled.iter().enumerate() {
                    assert_eq!(s.of(row), g.of(i as usize), "{isa:?} k={k} i={i}");
                }
                for i in (0..n).step_by(37).chain(n - 205..n) {
                    assert_eq!(g.of(i), &brute(&pts, &ids, i, k)[..], "{isa:?} k={k} i={i}");
                }
            }
        }
    }

    #[test]
    fn wider_cubes_answer_exactly_whatever_the_cell_side() {
        // Density falling off from a dense core to scattered points, in
        // grids whose cells are far too small for many queries: each is
        // answered from the 3 × 3 × 3, 5 × 5 × 5 or 7 × 7 × 7 cube or,
        // failing those, the tree, and must equal brute force.
        let mut rnd = jitter(11);
        let pts: Vec<Vec3> = (0..1500)
            .map(|j| {
                let spread = 0.2 + (j as f64 / 150.0).powi(2);
                [spread * rnd(), spread * rnd(), 0.3 * spread * rnd()]
            })
            .collect();
        let ids: Vec<u64> = (0..pts.len() as u64).map(|i| (i * 37) % 1500).collect();
        let index = NeighborIndex::new(&pts, &ids);
        for (side, k) in [(0.05, 8), (0.2, 8), (0.02, 20)] {
            let grid = Grid::new(&index.rotated, side).unwrap();
            let (mut scratch, mut ranges) = (index.scratch(), Vec::new());
            let mut row = vec![0u32; k];
            for i in 0..pts.len() {
                index.query_in_cubes(&grid, (i as u32, 0), 1, &mut row, &mut scratch, &mut ranges);
                assert_eq!(row, brute(&pts, &ids, i, k), "side {side} k {k} i {i}");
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
