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

/// A guess of the point spacing in each tile, from the grid: the tile's
/// points spread over its occupied cells, `cell · sqrt(occupied / points)`
/// (a surface crossing each occupied cell over about one cell's area; a
/// noisy surface thicker than a cell occupies more cells, and the guess
/// errs towards a wider halo). Measured over the whole tile, not at its
/// centre: the centre of a large tile over a closed model is often empty,
/// and a guess from the coarse cells around it came out several times too
/// small (fandisk, 1 M points, σ = 3 spacings, tiles of 150 000 points:
/// 683 fallback regions, halo 5.6 times the interior). Only the first halo
/// width comes from it; completeness is measured, not trusted.
pub(super) fn spacing_guesses(scan: &Scan, plan: &Plan) -> Vec<f64> {
    let g = &scan.grid;
    plan.tiles
        .iter()
        .map(|tile| {
            let (mut occupied, mut points) = (0u64, 0u64);
            for z in tile.lo[2]..tile.hi[2] {
                for y in tile.lo[1]..tile.hi[1] {
                    for x in tile.lo[0]..tile.hi[0] {
                        let c = u64::from(g.counts[x + g.dims[0] * (y + g.dims[1] * z)]);
                        occupied += u64::from(c > 0);
                        points += c;
                    }
                }
            }
            if points == 0 {
                return g.cell;
            }
            g.cell * (occupied as f64 / points as f64).sqrt()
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
            // As large as the budget allows with the halo band of this k
            // (at least 100 points: a tiny budget at a large k makes slow
            // progress in small tiles, still within the budget's reach).
            let target = budget::tile_points_for_reach(
                self.options.memory,
                k,
                budget::halo_reach(k, self.reach().hops),
            )
            .unwrap_or(0)
            .max(100);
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
