//! Fallback regions: the interior points a tile could not finish (outliers,
//! or points whose neighbourhood reaches past the tile's halo), finished in
//! small regions of their own.
//!
//! The failing points are grouped in cubes a few reaches wide (an isolated
//! outlier gets its own group); each group gets a region made of its
//! points' own k-NN balls and a box around their true neighbours; a group
//! that still fails grows by exactly the k-NN balls its incomplete rows
//! lack, capped per round. So an isolated point 100 m above the ground
//! costs one extra region around it, not a wider halo for every tile.
//!
//! The points the rounds need are gathered from a [`PointGrid`] over what
//! was read (the tile's own loaded points where they cover the need, else
//! the bins), kept while later rounds stay inside it.

use super::halo::{bbox_union, covers, Points, Shape, Skip, RADIUS_SLACK};
use super::ledger::Leased;
use super::regions::{Emit, Failed, RegionStats, TileItem};
use super::{debug, Engine};
use crate::core::geom::Vec3;
use crate::core::neighbors::NeighborIndex;
use crate::core::Aabb;
use crate::{Error, Result};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::time::Instant;

/// Loaded points bucketed in a uniform grid, so that the points of a small
/// shape are found without testing every loaded point (a tile's fallback
/// groups each gather theirs from the whole tile's points).
struct PointGrid {
    cell: f64,
    /// Point indices sorted by cell.
    sorted: Vec<u32>,
    /// Each occupied cell's range in `sorted`.
    cells: HashMap<[i64; 3], (u32, u32)>,
    /// Smallest and largest occupied cell per axis.
    lo: [i64; 3],
    hi: [i64; 3],
}

impl PointGrid {
    fn new(pos: &[Vec3], cell: f64) -> PointGrid {
        let cell = cell.max(f64::MIN_POSITIVE);
        let key = |p: &Vec3| p.map(|v| (v / cell).floor() as i64);
        let mut keyed: Vec<([i64; 3], u32)> = pos
            .par_iter()
            .enumerate()
            .map(|(i, p)| (key(p), i as u32))
            .collect();
        keyed.par_sort_unstable();
        let mut cells = HashMap::new();
        let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
        let mut start = 0usize;
        for i in 1..=keyed.len() {
            if i == keyed.len() || keyed[i].0 != keyed[start].0 {
                let c = keyed[start].0;
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a]);
                    hi[a] = hi[a].max(c[a]);
                }
                cells.insert(c, (start as u32, i as u32));
                start = i;
            }
        }
        PointGrid {
            cell,
            sorted: keyed.into_iter().map(|(_, i)| i).collect(),
            cells,
            lo,
            hi,
        }
    }

    /// Indices of the points of `pos` (the positions the grid was built
    /// on) in `shape`, ascending (the order a scan of all points gives).
    fn gather(&self, pos: &[Vec3], shape: &Shape) -> Vec<u32> {
        let mut parts = Vec::new();
        shape.primitives(&mut parts);
        let mut out = Vec::new();
        for part in parts {
            let b = part.bbox();
            let c0: [i64; 3] = [0, 1, 2].map(|a| {
                let v = (b.min[a] / self.cell).floor();
                (if v.is_finite() { v as i64 } else { i64::MIN }).max(self.lo[a])
            });
            let c1: [i64; 3] = [0, 1, 2].map(|a| {
                let v = (b.max[a] / self.cell).floor();
                (if v.is_finite() { v as i64 } else { i64::MAX }).min(self.hi[a])
            });
            if (0..3).any(|a| c0[a] > c1[a]) {
                continue;
            }
            let span: u128 = (0..3).map(|a| (c1[a] - c0[a] + 1) as u128).product();
            let mut take = |&(s, e): &(u32, u32)| {
                out.extend(
                    self.sorted[s as usize..e as usize]
                        .iter()
                        .copied()
                        .filter(|&i| part.holds(&pos[i as usize])),
                );
            };
            if span > self.cells.len() as u128 {
                for (c, range) in &self.cells {
                    if (0..3).all(|a| c0[a] <= c[a] && c[a] <= c1[a]) {
                        take(range);
                    }
                }
            } else {
                for z in c0[2]..=c1[2] {
                    for y in c0[1]..=c1[1] {
                        for x in c0[0]..=c1[0] {
                            if let Some(range) = self.cells.get(&[x, y, z]) {
                                take(range);
                            }
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }
}

/// Loaded points with their grid.
struct GriddedPoints {
    points: Points,
    grid: PointGrid,
}

impl GriddedPoints {
    fn new(points: Points, cell: f64) -> GriddedPoints {
        let grid = PointGrid::new(&points.pos, cell);
        GriddedPoints { points, grid }
    }

    /// Appends the points in `shape` to `out`, but those in `skip`.
    fn gather_into(&self, shape: &Shape, skip: &HashSet<u64>, out: &mut Points) {
        for j in self.grid.gather(&self.points.pos, shape) {
            let id = self.points.ids[j as usize];
            if !skip.contains(&id) {
                out.push(id, self.points.pos[j as usize]);
            }
        }
    }
}

/// Where the fallback rounds of one tile read their points: the tile's own
/// loaded points where they cover the box asked for, else the bins. What
/// was read last is kept: a round whose shapes lie in what the previous one
/// read reads nothing again (the first round reads what the ball search
/// read).
struct FallbackSource<'a, 'e> {
    engine: &'a Engine<'e>,
    tile: &'a Points,
    /// The tile's loaded box, if it was a box.
    tile_box: Option<Aabb>,
    /// Cell of the grids built over what is read.
    cell: f64,
    held: Option<(Aabb, GriddedPoints)>,
    /// Reads and their seconds, for the debug output.
    reads: usize,
    seconds: f64,
}

impl FallbackSource<'_, '_> {
    /// The points inside box `b`, with a grid: those kept, if they cover it.
    fn covering(&mut self, b: &Aabb) -> Result<&GriddedPoints> {
        if !self.held.as_ref().is_some_and(|(h, _)| covers(h, b)) {
            let t0 = Instant::now();
            let got = self.read(b)?;
            self.reads += 1;
            self.seconds += t0.elapsed().as_secs_f64();
            self.held = Some((*b, got));
        }
        Ok(&self.held.as_ref().expect("filled above").1)
    }

    fn read(&self, b: &Aabb) -> Result<GriddedPoints> {
        let mut out = Points::default();
        match self.tile_box {
            Some(tb) if covers(&tb, b) => {
                for (id, p) in self.tile.ids.iter().zip(&self.tile.pos) {
                    if (0..3).all(|a| p[a] >= b.min[a] && p[a] <= b.max[a]) {
                        out.push(*id, *p);
                    }
                }
            }
            _ => self
                .engine
                .load_shape(&Shape::Box(*b), Skip::default(), &mut out)?,
        }
        Ok(GriddedPoints::new(out, self.cell))
    }
}

/// `b` widened by `w` on every side.
fn widen(b: Aabb, w: f64) -> Aabb {
    Aabb {
        min: b.min.map(|v| v - w),
        max: b.max.map(|v| v + w),
    }
}

/// The bounds of the failing points' k-NN balls widened by `reach`.
fn failed_bbox(failed: &[Failed], reach: f64) -> Aabb {
    let mut b = Aabb {
        min: [f64::INFINITY; 3],
        max: [f64::NEG_INFINITY; 3],
    };
    for f in failed {
        for a in 0..3 {
            let w = f.radius * (1.0 + 1e-5) + reach + 1e-9;
            b.min[a] = b.min[a].min(f.pos[a] - w);
            b.max[a] = b.max[a].max(f.pos[a] + w);
        }
    }
    b
}

/// The failed points grouped by cubes `cube` wide, in cube order.
fn group_by_cube(failed: Vec<Failed>, cube: f64) -> Vec<Vec<Failed>> {
    let mut groups: HashMap<[i64; 3], Vec<Failed>> = HashMap::new();
    for f in failed {
        let key = f.pos.map(|v| (v / cube).floor() as i64);
        groups.entry(key).or_default().push(f);
    }
    let mut keyed: Vec<([i64; 3], Vec<Failed>)> = groups.into_iter().collect();
    keyed.sort_unstable_by_key(|(key, _)| *key);
    keyed.into_iter().map(|(_, g)| g).collect()
}

/// The exact k-NN of a point from the loaded points inside the ball of
/// radius `r` (an upper bound of its k-NN radius) around it: the ball as a
/// shape and the box of the neighbours, or `None` if the ball did not hold
/// them.
fn true_neighbours(f: &Failed, k_eff: usize, src: &GriddedPoints) -> Option<(Shape, Aabb)> {
    let (id, p) = (f.id, f.pos);
    let ball = Shape::Ball(p, f.radius * (1.0 + 4.0 * RADIUS_SLACK) + 1e-9);
    let mut near = Points::default();
    near.push(id, p);
    src.gather_into(&ball, &[id].into_iter().collect(), &mut near);
    let g = NeighborIndex::new(&near.pos, &near.ids).graph_of(&[0], k_eff);
    if g.k != k_eff || !ball.contains_ball(p, g.radius2[0]) {
        return None;
    }
    let nb = Aabb::of(g.of(0).iter().map(|&j| near.pos[j as usize]).chain([p]))?;
    Some((ball, nb))
}

/// A group's first shape: its points' own k-NN balls and a box `reach`
/// around their true neighbours (around the point itself, by its radius,
/// where they are not known).
fn first_shape(group: &[Failed], k_eff: usize, reach: f64, src: &GriddedPoints) -> Shape {
    let mut parts = Vec::new();
    let mut near: Option<Aabb> = None;
    for f in group {
        let b = match (f.radius > 0.0)
            .then(|| true_neighbours(f, k_eff, src))
            .flatten()
        {
            Some((ball, nb)) => {
                parts.push(ball);
                widen(nb, reach)
            }
            None => widen(
                Aabb {
                    min: f.pos,
                    max: f.pos,
                },
                f.radius + reach,
            ),
        };
        near = Some(near.map_or(b, |a| bbox_union(&a, &b)));
    }
    if let Some(b) = near {
        // Balls inside the box add nothing.
        parts.retain(|s| !covers(&b, &s.bbox()));
        parts.push(Shape::Box(b));
    }
    Shape::Union(parts)
}

impl Engine<'_> {
    /// Finishes the interior points `failed` of tile `t` (loaded as `tile`
    /// from `tile_shape`) in fallback regions, handed to `emit` as each
    /// batch is built, counted in `stats`.
    ///
    /// Their leases are charged without waiting: the groups of a batch are
    /// built in parallel by one loader, and a wait could be for what the
    /// batch itself holds. They are small (a few points and their
    /// neighbourhoods), and later waiters count them.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fallback_regions(
        &self,
        t: usize,
        tile: &Points,
        tile_shape: &Shape,
        failed: Vec<Failed>,
        k_eff: usize,
        emit: &mut Emit<'_>,
        stats: &mut RegionStats,
    ) -> Result<()> {
        let reach = self.reach().hops as f64 * 1.25 * self.radius_estimate(t, k_eff);
        let cell = reach.max(self.diagonal() * 1e-9);
        let mut source = FallbackSource {
            engine: self,
            tile,
            tile_box: match tile_shape {
                Shape::Box(b) => Some(*b),
                _ => None,
            },
            cell,
            held: None,
            reads: 0,
            seconds: 0.0,
        };
        let union = failed_bbox(&failed, reach);
        let groups = group_by_cube(failed, 4.0 * cell);
        let src = source.covering(&union)?;
        // Groups are independent: each is built on its own, in parallel;
        // their regions are handed on in group order.
        let mut pending: Vec<(Vec<Failed>, Shape)> = groups
            .into_par_iter()
            .map(|group| {
                let shape = first_shape(&group, k_eff, reach, src);
                (group, shape)
            })
            .collect();
        let mut round: i32 = 0;
        while !pending.is_empty() {
            // Every point of every shape must be in what was read.
            let all = pending
                .iter()
                .map(|(_, s)| s.bbox())
                .reduce(|a, b| bbox_union(&a, &b))
                .expect("non-empty");
            let src = source.covering(&all)?;
            let cap = reach * 2f64.powi(round);
            // As many groups at once as there are threads: each holds its
            // loaded points and k-NN work while it is built, and a tile
            // with hundreds of groups built all at once went past the
            // budget (1.3 GB at 1 GiB, fandisk at k = 128 with too narrow
            // a halo). Each group's own work is parallel too; each batch's regions
            // are handed on before the next batch is built.
            let batch = rayon::current_num_threads().max(1);
            let mut rest = pending.into_iter();
            let mut next = Vec::new();
            loop {
                let chunk: Vec<(Vec<Failed>, Shape)> = rest.by_ref().take(batch).collect();
                if chunk.is_empty() {
                    break;
                }
                let built = chunk
                    .into_par_iter()
                    .map(|(group, shape)| {
                        let mut pts = Points::default();
                        for f in &group {
                            pts.push(f.id, f.pos);
                        }
                        let skip: HashSet<u64> = pts.ids.iter().copied().collect();
                        src.gather_into(&shape, &skip, &mut pts);
                        let mut lease = self.ledger.lease();
                        let mut charge = |bytes| {
                            lease.charge_to(bytes);
                            true
                        };
                        let region = self
                            .region_from(&pts, group.len(), &shape, k_eff, cap, &mut charge)?
                            .ok_or_else(|| self.region_too_large(k_eff))?;
                        // The loaded points go; only the region stays.
                        Ok((group, shape, pts.len(), region, lease))
                    })
                    .collect::<Result<Vec<_>>>()?;
                for (group, shape, n_loaded, region, lease) in built {
                    stats.fallback_regions += 1;
                    if debug() {
                        let bb = shape.bbox();
                        eprintln!(
                            "fallback t={t} round={round} group={} loaded={n_loaded} kept={} failed={} extent={:?} r={:?}",
                            group.len(),
                            region.state.as_ref().map_or(0, |s| s.ids.len()),
                            region.failed.len(),
                            [0, 1, 2].map(|a| (bb.max[a] - bb.min[a]).round()),
                            group.iter().map(|f| f.radius.round()).take(3).collect::<Vec<_>>()
                        );
                    }
                    if let Some(st) = region.state {
                        emit(TileItem::Region(Leased { item: st, lease }))?;
                    }
                    if !region.failed.is_empty() {
                        next.push((region.failed, self.grown(shape, region.lacking)));
                    }
                }
            }
            pending = next;
            round += 1;
            if round > 64 {
                return Err(Error::InvalidParameter {
                    name: "out-of-core",
                    what: format!("internal: tile {t}: fallback regions do not converge"),
                });
            }
        }
        if debug() {
            eprintln!(
                "tile {t}: fallback rounds {round}, reads {} ({:.3}s)",
                source.reads, source.seconds
            );
        }
        Ok(())
    }

    /// The shape of a group that failed again: grown by the box of the k-NN
    /// balls it lacks, or, with no radius to go by (too few points), twice
    /// as wide.
    fn grown(&self, shape: Shape, lacking: Option<Aabb>) -> Shape {
        match lacking {
            Some(l) => Shape::Union(vec![shape, Shape::Box(l)]),
            None => {
                let b = shape.bbox();
                let w = [0, 1, 2]
                    .map(|a| b.max[a] - b.min[a])
                    .into_iter()
                    .fold(self.diagonal() * 1e-9, f64::max);
                Shape::Box(widen(b, w))
            }
        }
    }
}
