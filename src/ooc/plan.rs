//! Plan: tiles cut from the density grid by recursive bisection, each with
//! at most a target number of points (a single grid cell may exceed it).
//!
//! The plan depends only on the grid and the target, so it is the same on
//! every run with the same input and budget; it goes into the report.

use super::scan::DensityGrid;
use serde::Serialize;

/// A tile: a box of grid cells, `lo` inclusive, `hi` exclusive.
#[derive(Clone, Debug, Serialize)]
pub struct Tile {
    pub lo: [usize; 3],
    pub hi: [usize; 3],
    /// Finite points whose cell is in the box.
    pub points: u64,
}

/// The tiles of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    /// Largest number of interior points a tile was cut for.
    pub target: u64,
    pub tiles: Vec<Tile>,
    /// Index of the tile of each grid cell (`u32::MAX` for empty cells).
    #[serde(skip)]
    pub cell_tile: Vec<u32>,
}

/// Summed-volume table of the grid counts, for O(1) box counts.
struct Prefix {
    d: [usize; 3],
    s: Vec<u64>,
}

impl Prefix {
    fn new(g: &DensityGrid) -> Prefix {
        let d = [g.dims[0] + 1, g.dims[1] + 1, g.dims[2] + 1];
        let mut s = vec![0u64; d[0] * d[1] * d[2]];
        let at = |x: usize, y: usize, z: usize| x + d[0] * (y + d[1] * z);
        for z in 1..d[2] {
            for y in 1..d[1] {
                for x in 1..d[0] {
                    let c = g.counts[g.index([x - 1, y - 1, z - 1])] as u64;
                    s[at(x, y, z)] =
                        c + s[at(x - 1, y, z)] + s[at(x, y - 1, z)] + s[at(x, y, z - 1)]
                            - s[at(x - 1, y - 1, z)]
                            - s[at(x - 1, y, z - 1)]
                            - s[at(x, y - 1, z - 1)]
                            + s[at(x - 1, y - 1, z - 1)];
                }
            }
        }
        Prefix { d, s }
    }

    fn count(&self, lo: [usize; 3], hi: [usize; 3]) -> u64 {
        let d = self.d;
        let at = |x: usize, y: usize, z: usize| self.s[x + d[0] * (y + d[1] * z)];
        // Inclusion–exclusion over the 8 corners, in i128 to stay exact.
        let v = at(hi[0], hi[1], hi[2]) as i128
            - at(lo[0], hi[1], hi[2]) as i128
            - at(hi[0], lo[1], hi[2]) as i128
            - at(hi[0], hi[1], lo[2]) as i128
            + at(lo[0], lo[1], hi[2]) as i128
            + at(lo[0], hi[1], lo[2]) as i128
            + at(hi[0], lo[1], lo[2]) as i128
            - at(lo[0], lo[1], lo[2]) as i128;
        v as u64
    }
}

impl Plan {
    /// Cuts the grid into tiles of at most `target` points.
    pub fn new(grid: &DensityGrid, target: u64) -> Plan {
        let target = target.max(1);
        let prefix = Prefix::new(grid);
        let mut tiles = Vec::new();
        let mut stack = vec![([0usize; 3], grid.dims)];
        while let Some((lo, hi)) = stack.pop() {
            let n = prefix.count(lo, hi);
            if n == 0 {
                continue;
            }
            // Split the longest axis (in cells) that can still be split.
            let axis = (0..3)
                .filter(|&a| hi[a] - lo[a] > 1)
                .max_by_key(|&a| (hi[a] - lo[a], 3 - a));
            let Some(axis) = axis.filter(|_| n > target) else {
                tiles.push(Tile { lo, hi, points: n });
                continue;
            };
            // The cut nearest to half the points, strictly inside the box.
            let below = |s: usize| {
                let mut h = hi;
                h[axis] = s;
                prefix.count(lo, h)
            };
            let (mut a, mut b) = (lo[axis] + 1, hi[axis] - 1);
            while a < b {
                let m = (a + b) / 2;
                if 2 * below(m) < n {
                    a = m + 1;
                } else {
                    b = m;
                }
            }
            // a: the first cut with at least half below; maybe the one
            // before is closer to half.
            let mut cut = a;
            if cut > lo[axis] + 1 {
                let (x, y) = (below(cut - 1), below(cut));
                if n.abs_diff(2 * x) < n.abs_diff(2 * y) {
                    cut -= 1;
                }
            }
            let mut h1 = hi;
            h1[axis] = cut;
            let mut l2 = lo;
            l2[axis] = cut;
            // Pushed so the lower half is cut first: a stable tile order.
            stack.push((l2, hi));
            stack.push((lo, h1));
        }
        let mut cell_tile = vec![u32::MAX; grid.counts.len()];
        for (t, tile) in tiles.iter().enumerate() {
            for z in tile.lo[2]..tile.hi[2] {
                for y in tile.lo[1]..tile.hi[1] {
                    for x in tile.lo[0]..tile.hi[0] {
                        cell_tile[grid.index([x, y, z])] = t as u32;
                    }
                }
            }
        }
        Plan {
            target,
            tiles,
            cell_tile,
        }
    }
}
