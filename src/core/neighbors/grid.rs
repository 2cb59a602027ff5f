//! A uniform grid that proposes the shared candidates of a block of k-NN
//! queries: the points of the 3 × 3 × 3 cells around the block's cell.
//!
//! It replaces the kd-tree's radius query per block (a third of the graph's
//! cycles at k = 12) by a few binary searches: the points are sorted by cell
//! key with x varying fastest, so the three cells of a row `(·, y, z)` are
//! one contiguous run. A query in cell `c` is answered from the cube exactly
//! when its k-th neighbour is nearer than the cube's boundary (see
//! [`Grid::covered`]); the others try wider cubes ([`Grid::cube`]), then
//! the tree.

use super::Vec3;
use rayon::prelude::*;
use std::ops::Range;

/// Bits per axis of a cell key.
const AXIS_BITS: u32 = 21;
const AXIS_CELLS: u64 = 1 << AXIS_BITS;

/// Cell coordinates.
pub(super) type Cell = [u64; 3];

/// The points of a region binned into cubic cells.
pub(super) struct Grid {
    /// Lower corner of cell (0, 0, 0): the points' lower bounds.
    lo: Vec3,
    side: f64,
    inv_side: f64,
    /// Cells per axis.
    dims: [u64; 3],
    /// A distance that covers the rounding of cell indices and boundaries.
    margin: f64,
    /// Cell key of every point, ascending, and the points in that order.
    keys: Vec<u64>,
    points: Vec<u32>,
}

impl Grid {
    /// Bins `pts` into cells of the given side; `None` when the side is not
    /// a positive finite number or the cloud spans too many cells for a key.
    pub(super) fn new(pts: &[Vec3], side: f64) -> Option<Grid> {
        if !(side.is_finite() && side > 0.0) || pts.is_empty() {
            return None;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in pts {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let inv_side = 1.0 / side;
        let mut dims = [0u64; 3];
        let mut scale = 0.0f64;
        for a in 0..3 {
            let cells = ((hi[a] - lo[a]) * inv_side).floor() + 1.0;
            if !cells.is_finite() || cells >= AXIS_CELLS as f64 {
                return None;
            }
            dims[a] = cells as u64;
            scale = scale.max(lo[a].abs()).max(hi[a].abs());
        }
        let mut grid = Grid {
            lo,
            side,
            inv_side,
            dims,
            // Cell indices err by far less than 1e-9 cells (at most 2^21
            // cells per axis, a few ulps each); boundaries by a few ulps of
            // the coordinates.
            margin: side * 1e-6 + scale * 1e-12,
            keys: Vec::new(),
            points: Vec::new(),
        };
        let by_cell = grid.sort_by_cell(pts.len(), |i| grid.key_of(pts[i]));
        (grid.keys, grid.points) = by_cell;
        Some(grid)
    }

    /// The cell of `p` (clamped into the grid).
    #[inline]
    pub(super) fn cell_of(&self, p: Vec3) -> Cell {
        let mut c = [0u64; 3];
        for a in 0..3 {
            // `p - lo` is never negative, so the cast floors.
            let v = ((p[a] - self.lo[a]) * self.inv_side) as u64;
            c[a] = v.min(self.dims[a] - 1);
        }
        c
    }

    /// Items `0..n` (fewer than 2^32) in the order of their cell keys
    /// `key(item)`, ties in item order: the keys and the items in that
    /// order. A grid of fewer than 2^32 cells packs key and item into one
    /// word and radix-sorts it by the key's bits; a larger one sorts pairs.
    pub(super) fn sort_by_cell(
        &self,
        n: usize,
        key: impl Fn(usize) -> u64 + Sync,
    ) -> (Vec<u64>, Vec<u32>) {
        debug_assert!(u32::try_from(n).is_ok(), "items numbered in u32");
        let cells = self.dims[0] * self.dims[1] * self.dims[2];
        let key_bits = u64::BITS - (cells - 1).leading_zeros();
        if key_bits <= 32 {
            // A stable radix sort from item order leaves ties in item order.
            let mut packed: Vec<u64> = (0..n)
                .into_par_iter()
                .map(|i| key(i) << 32 | i as u64)
                .collect();
            radix_sort_above_32(&mut packed, key_bits);
            (
                packed.par_iter().map(|&v| v >> 32).collect(),
                packed.par_iter().map(|&v| v as u32).collect(),
            )
        } else {
            let mut order: Vec<(u64, u32)> =
                (0..n).into_par_iter().map(|i| (key(i), i as u32)).collect();
            order.par_sort_unstable();
            order.into_iter().unzip()
        }
    }

    /// The key of `p`'s cell: the order the points are sorted in.
    #[inline]
    pub(super) fn key_of(&self, p: Vec3) -> u64 {
        self.key(self.cell_of(p))
    }

    /// Cell key: z, then y, then x, so that a row of cells is one run.
    /// Cells are numbered densely (below 2^63: each axis has fewer than
    /// 2^21), so that a grid of fewer than 2^32 cells sorts its points by
    /// a radix sort of as many bits.
    #[inline]
    fn key(&self, c: Cell) -> u64 {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// The points of the 3 × 3 × 3 cells around `c`, as ranges of
    /// [`Grid::points`] (one per row of three cells), into `out`.
    ///
    /// `cursors` remembers where each of the nine rows started for the
    /// previous cell: for cells taken in key order every row moves forward,
    /// so a short gallop from there replaces a binary search over all the
    /// keys (which missed the cache at every step: 30 % of the graph's
    /// cycles at k = 12). Any order is still answered correctly.
    pub(super) fn neighbourhood(
        &self,
        c: Cell,
        cursors: &mut [usize; 9],
        out: &mut Vec<Range<usize>>,
    ) {
        out.clear();
        let x0 = c[0].saturating_sub(1);
        let x1 = (c[0] + 1).min(self.dims[0] - 1);
        for (row, cursor) in cursors.iter_mut().enumerate() {
            let (dy, dz) = ((row % 3) as u64, (row / 3) as u64);
            let (Some(y), Some(z)) = ((c[1] + dy).checked_sub(1), (c[2] + dz).checked_sub(1))
            else {
                continue;
            };
            if y >= self.dims[1] || z >= self.dims[2] {
                continue;
            }
            let (first, last) = (self.key([x0, y, z]), self.key([x1, y, z]));
            let start = gallop(&self.keys, *cursor, |k| k < first);
            let len = gallop(&self.keys[start..], 0, |k| k <= last);
            *cursor = start;
            if len > 0 {
                out.push(start..start + len);
            }
        }
    }

    /// The points of the `(2w + 1)³` cells around `c`, as ranges of
    /// [`Grid::points`] (one per row of cells, in the order of
    /// [`Grid::neighbourhood`]), into `out`: for the few queries a
    /// 3 × 3 × 3 cube does not settle. The rows come in key order, so each
    /// is galloped to from the one before, from `from` for the first (a
    /// binary search over all keys per row missed the cache at every step).
    pub(super) fn cube(&self, c: Cell, w: u64, from: usize, out: &mut Vec<Range<usize>>) {
        out.clear();
        let x0 = c[0].saturating_sub(w);
        let x1 = (c[0] + w).min(self.dims[0] - 1);
        let mut cursor = from;
        for z in c[2].saturating_sub(w)..=(c[2] + w).min(self.dims[2] - 1) {
            for y in c[1].saturating_sub(w)..=(c[1] + w).min(self.dims[1] - 1) {
                let (first, last) = (self.key([x0, y, z]), self.key([x1, y, z]));
                let start = gallop(&self.keys, cursor, |k| k < first);
                let len = gallop(&self.keys[start..], 0, |k| k <= last);
                cursor = start + len;
                if len > 0 {
                    out.push(start..start + len);
                }
            }
        }
    }

    /// The cell keys of [`Grid::points`], ascending.
    #[inline]
    pub(super) fn keys(&self) -> &[u64] {
        &self.keys
    }

    /// The points of the grid, in key order.
    #[inline]
    pub(super) fn points(&self) -> &[u32] {
        &self.points
    }

    /// A squared radius around `q` (a point of cell `c`) inside which every
    /// point lies in the `(2w + 1)³` cells around `c`: the distance to the
    /// cube's nearest face, less the rounding margin. A face with no cell
    /// beyond it bounds nothing.
    #[inline]
    pub(super) fn covered(&self, q: Vec3, c: Cell, w: u64) -> f64 {
        let mut side = f64::INFINITY;
        for a in 0..3 {
            if c[a] >= w {
                side = side.min(q[a] - (self.lo[a] + (c[a] - w) as f64 * self.side));
            }
            if c[a] + w + 1 < self.dims[a] {
                side = side.min(self.lo[a] + (c[a] + w + 1) as f64 * self.side - q[a]);
            }
        }
        if side == f64::INFINITY {
            return f64::INFINITY;
        }
        let r = (side - self.margin).max(0.0);
        r * r
    }
}

/// The first index of `keys` (ascending) where `before` stops holding,
/// searched from `from` by doubling steps (forwards, or backwards when it
/// already fails before `from`) and then bisecting.
#[inline]
fn gallop(keys: &[u64], from: usize, before: impl Fn(u64) -> bool) -> usize {
    let from = from.min(keys.len());
    if from > 0 && !before(keys[from - 1]) {
        // Invariant: `before` fails at `hi`.
        let (mut hi, mut step) = (from - 1, 1);
        while hi >= step && !before(keys[hi - step]) {
            hi -= step;
            step *= 2;
        }
        let lo = hi.saturating_sub(step);
        return lo + keys[lo..hi].partition_point(|&k| before(k));
    }
    let (mut lo, mut step) = (from, 1);
    while lo + step <= keys.len() && before(keys[lo + step - 1]) {
        lo += step;
        step *= 2;
    }
    let hi = (lo + step).min(keys.len());
    lo + keys[lo..hi].partition_point(|&k| before(k))
}

/// Sorts `v` stably by its bits `32..32 + bits` (the rest are ignored):
/// least significant digit first, each digit a counting pass. For the
/// cells of a grid, 24 bits on a 1 M-point sphere: three passes of 8
/// bits. (The comparison sort of (key, index) pairs it replaces was a
/// tenth of the k = 12 graph's instructions; `Grid::new` there took 54 ms
/// with it and 37 ms with this, on two threads.)
fn radix_sort_above_32(v: &mut Vec<u64>, bits: u32) {
    const DIGIT_MAX: u32 = 11;
    let passes = bits.div_ceil(DIGIT_MAX);
    if passes == 0 {
        return;
    }
    let digit = bits.div_ceil(passes);
    let mut from = std::mem::take(v);
    let mut to = vec![0u64; from.len()];
    let mask = (1u64 << digit) - 1;
    let mut starts = vec![0usize; 1 << digit];
    for pass in 0..passes {
        let shift = 32 + pass * digit;
        starts.fill(0);
        for &x in &from {
            starts[((x >> shift) & mask) as usize] += 1;
        }
        let mut at = 0;
        for s in starts.iter_mut() {
            (*s, at) = (at, at + *s);
        }
        for &x in &from {
            let s = &mut starts[((x >> shift) & mask) as usize];
            to[*s] = x;
            *s += 1;
        }
        std::mem::swap(&mut from, &mut to);
    }
    *v = from;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cube_holds_every_point_within_the_covered_radius() {
        // Points on a jittered lattice, including ones exactly on cell
        // boundaries; for every query and every point within `covered`,
        // the point must be in the cube's ranges.
        let mut pts = Vec::new();
        for a in 0..12 {
            for b in 0..12 {
                for c in 0..3 {
                    let j = ((a * 7 + b * 3 + c) % 5) as f64 * 0.05;
                    pts.push([a as f64 * 0.5 + j, b as f64 * 0.5, c as f64 * 0.5 - j]);
                }
            }
        }
        let grid = Grid::new(&pts, 0.5).unwrap();
        let mut ranges = Vec::new();
        // Cursors carried over from query to query in point order, which
        // is not key order: they must not change the answer.
        let mut cursors = [0; 9];
        for (i, &q) in pts.iter().enumerate() {
            let c = grid.cell_of(q);
            grid.neighbourhood(c, &mut cursors, &mut ranges);
            let inside: Vec<u32> = ranges
                .iter()
                .flat_map(|r| grid.points()[r.clone()].iter().copied())
                .collect();
            assert!(inside.contains(&(i as u32)));
            let mut wide = Vec::new();
            grid.cube(c, 1, i * 7 % pts.len(), &mut wide);
            assert_eq!(wide, ranges, "the wide cube at w = 1 is the cube");
            for w in [1, 2, 3] {
                grid.cube(c, w, 0, &mut wide);
                let inside: Vec<u32> = wide
                    .iter()
                    .flat_map(|r| grid.points()[r.clone()].iter().copied())
                    .collect();
                let cov = grid.covered(q, c, w);
                for (j, p) in pts.iter().enumerate() {
                    let d2: f64 = (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum();
                    if d2 < cov {
                        assert!(inside.contains(&(j as u32)), "query {i} point {j} w {w}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_radix_sort_orders_by_the_key_bits_and_keeps_ties_in_order() {
        let mut bits = crate::core::test_rng::bits(9);
        for key_bits in [0u32, 1, 5, 11, 12, 23, 24, 32] {
            for n in [0usize, 1, 2, 100, 5000] {
                let mask = if key_bits == 0 {
                    0
                } else {
                    u64::MAX >> (64 - key_bits)
                };
                // Keys of few distinct values (many ties) over the whole
                // width, the index in the low word as the grid packs it.
                let v: Vec<u64> = (0..n)
                    .map(|i| ((bits() % 7 * 0x9E37_79B9) & mask) << 32 | i as u64)
                    .collect();
                let mut want = v.clone();
                want.sort_unstable();
                let mut got = v.clone();
                radix_sort_above_32(&mut got, key_bits);
                assert_eq!(got, want, "bits {key_bits} n {n}");
            }
        }
    }

    #[test]
    fn gallop_finds_the_partition_point_from_any_start() {
        let keys: Vec<u64> = (0..50u64).map(|v| v / 3 * 2).collect();
        for target in 0..40u64 {
            let want = keys.partition_point(|&k| k < target);
            for from in 0..=keys.len() + 1 {
                assert_eq!(gallop(&keys, from, |k| k < target), want, "{target} {from}");
            }
        }
    }

    #[test]
    fn degenerate_sides_and_spans_give_no_grid() {
        let pts = vec![[0.0; 3], [1.0, 0.0, 0.0]];
        assert!(Grid::new(&pts, 0.0).is_none());
        assert!(Grid::new(&pts, f64::NAN).is_none());
        assert!(Grid::new(&[[0.0; 3], [1e12, 0.0, 0.0]], 1e-3).is_none());
        assert!(Grid::new(&[], 1.0).is_none());
    }
}
