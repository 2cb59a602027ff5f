//! The bandwidth sample: the points whose terms make the automatic range
//! bandwidths of every pass (the paper's rule is the mean over the whole
//! cloud; step 1's `L∞^i` averaged).
//!
//! Up to [`SAMPLE_POINTS`] points taking part, the sample is every point:
//! the paper's rule as it stands. Above, it is the points whose *input*
//! position lies in a few blocks of the density grid, picked by a fixed
//! hash of the block's index until they hold [`SAMPLE_POINTS`]: a mean over
//! a million points scattered over the scan differs from the whole cloud's
//! in the fourth digit, and blocks, unlike scattered points, let a process
//! that sees only part of a catalog (a shard) compute the bandwidths
//! exactly: the plan step denoises the blocks with a halo deep enough for
//! every pass, and no more. The grid and the blocks are a function of the
//! points taking part only (their bounds and counts), so every path picks
//! the same sample.

use super::geom::Vec3;
use serde::{Deserialize, Serialize};

/// The sample is every point up to this many points taking part; above, a
/// set of blocks holding at least this many.
pub const SAMPLE_POINTS: u64 = 1 << 20;

/// Blocks hold about this share of the sample on average, so the sample is
/// spread over about this many places.
const BLOCKS: u64 = 16;

/// Cells of the density grid, about (a power of two keeps it cheap to hold).
const GRID_CELLS: f64 = (1u64 << 18) as f64;

/// A coarse grid of point counts over the local bounds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DensityGrid {
    /// Cells per axis.
    pub dims: [usize; 3],
    /// Edge of a (cubic) cell, in local coordinates.
    pub cell: f64,
    /// Finite points per cell, x fastest.
    #[serde(skip)]
    pub counts: Vec<u32>,
}

impl DensityGrid {
    /// The grid over local bounds `[0, local_max]`, counts zero.
    pub fn new(local_max: Vec3) -> DensityGrid {
        let ext_max = local_max.iter().cloned().fold(0.0f64, f64::max);
        if ext_max <= 0.0 {
            return DensityGrid {
                dims: [1, 1, 1],
                cell: 1.0,
                counts: vec![0],
            };
        }
        // Flat axes count as 1/256 of the longest, so terrain gets a 2-D grid.
        let floor = ext_max / 256.0;
        let volume: f64 = local_max.iter().map(|&e| e.max(floor)).product();
        let mut cell = (volume / GRID_CELLS).cbrt();
        let dims = loop {
            let d = local_max.map(|e| ((e / cell).floor() as usize + 1).max(1));
            if (d[0] * d[1] * d[2]) as f64 <= 2.0 * GRID_CELLS {
                break d;
            }
            cell *= 1.25;
        };
        DensityGrid {
            dims,
            cell,
            counts: vec![0; dims[0] * dims[1] * dims[2]],
        }
    }

    /// The grid over `[0, local_max]` with the points `local` counted, as
    /// the tiled engine's scan counts them.
    pub fn counted(local_max: Vec3, local: &[Vec3]) -> DensityGrid {
        let mut g = DensityGrid::new(local_max);
        for &p in local {
            let i = g.index(g.cell_of(p));
            g.counts[i] += 1;
        }
        g
    }

    /// The cell of a local position (clamped into the grid).
    #[inline]
    pub fn cell_of(&self, p: Vec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let q = (p[a] / self.cell).floor();
            c[a] = if q > 0.0 {
                (q as usize).min(self.dims[a] - 1)
            } else {
                0
            };
        }
        c
    }

    /// Flat index of a cell.
    #[inline]
    pub fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }
}

/// The points whose bandwidth terms count: blocks of `2^shift` grid cells a
/// side, by flat block index (sorted).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BandwidthSample {
    /// Edge of a grid cell and cells per axis (the scan's grid).
    pub cell: f64,
    pub dims: [usize; 3],
    /// Grid cells per block edge: `1 << shift`.
    pub shift: u32,
    /// The blocks taken, by flat block index, ascending.
    pub blocks: Vec<u64>,
    /// Points taking part inside them.
    pub points: u64,
}

/// A fixed 64-bit mix (splitmix64's finaliser): the order blocks are taken
/// in, the same on every platform.
pub(crate) fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

impl BandwidthSample {
    /// The sample of a cloud whose points taking part fill `grid`: `None`
    /// (every point) up to [`SAMPLE_POINTS`] of them.
    pub fn choose(grid: &DensityGrid) -> Option<BandwidthSample> {
        let total: u64 = grid.counts.iter().map(|&c| c as u64).sum();
        if total <= SAMPLE_POINTS {
            return None;
        }
        // The smallest blocks whose occupied ones hold SAMPLE_POINTS / BLOCKS
        // points on average.
        let mut shift = 0;
        let counts = loop {
            let counts = block_counts(grid, shift);
            let mean = total / counts.len().max(1) as u64;
            let whole = (0..3).all(|a| grid.dims[a] <= 1 << shift);
            if mean * BLOCKS >= SAMPLE_POINTS || whole {
                break counts;
            }
            shift += 1;
        };
        let mut order: Vec<(u64, u64, u64)> =
            counts.into_iter().map(|(b, c)| (mix(b), b, c)).collect();
        order.sort_unstable();
        let mut blocks = Vec::new();
        let mut points = 0;
        for (_, b, c) in order {
            if points >= SAMPLE_POINTS {
                break;
            }
            blocks.push(b);
            points += c;
        }
        blocks.sort_unstable();
        Some(BandwidthSample {
            cell: grid.cell,
            dims: grid.dims,
            shift,
            blocks,
            points,
        })
    }

    /// Blocks per axis.
    fn block_dims(&self) -> [usize; 3] {
        self.dims.map(|d| (d - 1) / (1 << self.shift) + 1)
    }

    /// Whether the point at local input position `p` is in the sample.
    pub fn contains(&self, p: Vec3) -> bool {
        let g = DensityGrid {
            dims: self.dims,
            cell: self.cell,
            counts: Vec::new(),
        };
        let c = g.cell_of(p).map(|v| v >> self.shift);
        let bd = self.block_dims();
        let b = (c[0] + bd[0] * (c[1] + bd[1] * c[2])) as u64;
        self.blocks.binary_search(&b).is_ok()
    }

    /// The blocks as boxes in local coordinates (a block on the grid's
    /// upper face reaches to infinity there: `cell_of` clamps into it).
    pub fn boxes(&self) -> Vec<super::Aabb> {
        let bd = self.block_dims();
        let side = self.cell * (1u64 << self.shift) as f64;
        self.blocks
            .iter()
            .map(|&b| {
                let b = b as usize;
                let c = [b % bd[0], (b / bd[0]) % bd[1], b / (bd[0] * bd[1])];
                let mut min = [0.0; 3];
                let mut max = [0.0; 3];
                for a in 0..3 {
                    min[a] = if c[a] == 0 {
                        f64::NEG_INFINITY
                    } else {
                        c[a] as f64 * side
                    };
                    max[a] = if c[a] + 1 == bd[a] {
                        f64::INFINITY
                    } else {
                        (c[a] + 1) as f64 * side
                    };
                }
                super::Aabb { min, max }
            })
            .collect()
    }
}

/// Points per occupied block of `2^shift` cells a side, by flat block index.
fn block_counts(grid: &DensityGrid, shift: u32) -> Vec<(u64, u64)> {
    let bd = grid.dims.map(|d| (d - 1) / (1 << shift) + 1);
    let mut m = std::collections::BTreeMap::new();
    for z in 0..grid.dims[2] {
        for y in 0..grid.dims[1] {
            for x in 0..grid.dims[0] {
                let c = grid.counts[grid.index([x, y, z])] as u64;
                if c > 0 {
                    let b = (x >> shift) + bd[0] * ((y >> shift) + bd[1] * (z >> shift));
                    *m.entry(b as u64).or_insert(0u64) += c;
                }
            }
        }
    }
    m.into_iter().collect()
}

/// Which of `local` (input positions, local coordinates) are in the sample;
/// empty for every point.
pub fn members(sample: Option<&BandwidthSample>, local: &[Vec3]) -> Vec<bool> {
    use rayon::prelude::*;
    match sample {
        None => Vec::new(),
        Some(s) => local.par_iter().map(|&p| s.contains(p)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_of(points: &[Vec3]) -> DensityGrid {
        let mut max = [0.0f64; 3];
        for p in points {
            for a in 0..3 {
                max[a] = max[a].max(p[a]);
            }
        }
        let mut g = DensityGrid::new(max);
        for &p in points {
            let i = g.index(g.cell_of(p));
            g.counts[i] += 1;
        }
        g
    }

    #[test]
    fn small_clouds_sample_every_point() {
        let pts: Vec<Vec3> = (0..1000)
            .map(|i| [i as f64, (i * 7 % 13) as f64, 0.0])
            .collect();
        assert!(BandwidthSample::choose(&grid_of(&pts)).is_none());
    }

    #[test]
    fn large_clouds_sample_blocks_holding_the_sample_size() {
        // A 1500 x 1000 terrain-like grid: 1.5 M points.
        let pts: Vec<Vec3> = (0..1_500_000u64)
            .map(|i| {
                [
                    (i % 1500) as f64,
                    (i / 1500) as f64,
                    ((i * 31) % 7) as f64 * 0.01,
                ]
            })
            .collect();
        let g = grid_of(&pts);
        let s = BandwidthSample::choose(&g).expect("a sample above SAMPLE_POINTS");
        let inside = pts.iter().filter(|&&p| s.contains(p)).count() as u64;
        assert_eq!(inside, s.points);
        assert!(
            s.points >= SAMPLE_POINTS && s.points < 1_500_000,
            "{}",
            s.points
        );
        assert!(s.blocks.len() >= 4, "{} blocks", s.blocks.len());
        // The boxes hold the members (up to rounding on their faces).
        let boxes = s.boxes();
        let e = 1e-9 * s.cell;
        for &p in pts.iter().filter(|&&p| s.contains(p)) {
            let in_box = boxes
                .iter()
                .any(|b| (0..3).all(|a| p[a] >= b.min[a] - e && p[a] <= b.max[a] + e));
            assert!(in_box, "{p:?}");
        }
        // Deterministic.
        assert_eq!(BandwidthSample::choose(&g), Some(s));
    }
}
