//! The processing tiles: cut again once k is known (the bins were cut for
//! the largest automatic k), each tile's spacing guess (which sets its
//! first halo width), and reading a tile's interior from the bins it
//! overlaps. Bins and tiles are both boxes of grid cells, so whole bins
//! settle most of the tests.

use super::super::plan::{Plan, Tile};
use super::super::scan::Scan;
use super::budget;
use super::halo::Points;
use super::Engine;
use crate::core::noise;
use crate::core::Settings;
use crate::Result;

/// How the cell box of tile `a` lies to that of tile `b`.
pub(super) enum CellRelation {
    Inside,
    Apart,
    Partly,
}

pub(super) fn cell_relation(a: &Tile, b: &Tile) -> CellRelation {
    if (0..3).any(|x| a.hi[x] <= b.lo[x] || b.hi[x] <= a.lo[x]) {
        CellRelation::Apart
    } else if (0..3).all(|x| b.lo[x] <= a.lo[x] && a.hi[x] <= b.hi[x]) {
        CellRelation::Inside
    } else {
        CellRelation::Partly
    }
}

/// A guess of the point spacing around each tile, from the grid: for the
/// finest power-of-two coarsening of the grid in which the coarse cell at
/// the tile's centre holds at least 16 points, `cell / sqrt(points)` (a
/// surface crossing the cell). Only the first halo width comes from it;
/// completeness is measured, not trusted.
pub(super) fn spacing_guesses(scan: &Scan, plan: &Plan) -> Vec<f64> {
    let g = &scan.grid;
    // Pyramid of counts: level l has cells 2^l grid cells wide.
    let mut levels: Vec<([usize; 3], Vec<u64>)> =
        vec![(g.dims, g.counts.iter().map(|&c| c as u64).collect())];
    while levels.last().is_some_and(|(d, _)| d.iter().any(|&x| x > 1)) {
        let (d, c) = levels.last().expect("non-empty");
        let nd = d.map(|x| x.div_ceil(2));
        let mut nc = vec![0u64; nd[0] * nd[1] * nd[2]];
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    nc[x / 2 + nd[0] * (y / 2 + nd[1] * (z / 2))] += c[x + d[0] * (y + d[1] * z)];
                }
            }
        }
        levels.push((nd, nc));
    }
    plan.tiles
        .iter()
        .map(|tile| {
            let centre = [0, 1, 2].map(|a| (tile.lo[a] + tile.hi[a]) / 2);
            for (l, (d, c)) in levels.iter().enumerate() {
                let cc = centre.map(|x| x >> l);
                let n = c[cc[0].min(d[0] - 1)
                    + d[0] * (cc[1].min(d[1] - 1) + d[1] * cc[2].min(d[2] - 1))];
                if n >= 16 || l + 1 == levels.len() {
                    return g.cell * (1u64 << l) as f64 / (n.max(1) as f64).sqrt();
                }
            }
            g.cell
        })
        .collect()
}

impl Engine<'_> {
    /// The processing tiles for the k now known (unless the tile size is
    /// forced), their spacing guesses calibrated by the measured median
    /// spacing, and the plan in the report.
    pub(super) fn plan_tiles(&mut self, settings: &Settings) {
        if self.options.tile_points.is_none() {
            let k = self.k_eff(settings.k).max(1);
            let target = budget::tile_points(self.options.memory, Some(k));
            self.plan = Plan::new(&self.scan.grid, target);
            self.tile_spacing = spacing_guesses(&self.scan, &self.plan);
        }
        self.report.tile_target = self.plan.target;
        self.report.tiles = self.plan.tiles.len();
        self.report.bins = self.bin_plan.tiles.len();
        self.report.plan = self
            .plan
            .tiles
            .iter()
            .map(|t| (t.lo, t.hi, t.points))
            .collect();
        if let Some(e) = &settings.noise {
            let mut guesses: Vec<f64> = self.tile_spacing.clone();
            let g = noise::median(&mut guesses);
            if g > 0.0 && e.spacing > 0.0 {
                let c = (e.spacing / g).clamp(0.25, 4.0);
                for s in &mut self.tile_spacing {
                    *s *= c;
                }
            }
        }
    }

    /// The interior points of processing tile `t`: those of the bins it
    /// overlaps whose cell is the tile's.
    pub(super) fn read_tile(&self, t: usize) -> Result<Points> {
        let tile = &self.plan.tiles[t];
        let g = &self.scan.grid;
        let mut out = Points::default();
        for (b, bt) in self.bin_plan.tiles.iter().enumerate() {
            if !(0..3).all(|a| bt.lo[a] < tile.hi[a] && tile.lo[a] < bt.hi[a]) {
                continue;
            }
            let d = self.bins.read(b)?;
            if let CellRelation::Inside = cell_relation(bt, tile) {
                out.ids.extend_from_slice(&d.0);
                out.pos.extend_from_slice(&d.1);
                continue;
            }
            for (&id, &p) in d.0.iter().zip(&d.1) {
                if self.plan.cell_tile[g.index(g.cell_of(p))] as usize == t {
                    out.push(id, p);
                }
            }
        }
        Ok(out)
    }
}
