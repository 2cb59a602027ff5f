//! Regions: each processing tile read from the bins with a halo, its region
//! built once (the points within [`HOPS`] hops of the interior, the k-NN
//! rows of those within [`ROW_HOPS`], each row judged trusted or not), what it cannot finish
//! handed to fallback regions ([`super::fallback`]); every region stored
//! ([`RegionState`]) and, as it is stored, sweep 0: the ranges and the
//! bandwidth terms of the first pass.
//!
//! Completeness is decided here, not by the core's box test: a row is
//! trusted when its k-NN ball lies in the set the points were loaded from.
//! Untrusted rows get an infinite radius and the region an unbounded box,
//! so the core's own hop propagation marks exactly them and what depends
//! on them incomplete.

use super::super::spill::Blocks;
use super::super::store::release_pages;
use super::arrays::PointArrays;
use super::deferred::HELD_BY_LATER;
use super::halo::{bbox_intersection, bbox_union, covers, Points, Shape, Skip, RADIUS_SLACK};
use super::ledger::{Lease, Leased};
use super::part;
use super::prefetch::prefetch_each;
use super::state::RegionState;
use super::sweep::first_terms;
use super::{budget, debug, Engine};
use crate::core::geom::Vec3;
use crate::core::neighbors::{KnnGraph, NeighborIndex};
use crate::core::range::{self, BandwidthSum};
use crate::core::{Aabb, Settings};
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// An interior point a region could not finish: its id, position and its
/// k-NN radius there (an upper bound of the true one; 0 if unknown).
#[derive(Clone, Copy, Debug)]
pub(super) struct Failed {
    pub id: u64,
    pub pos: Vec3,
    pub radius: f64,
}

/// A region built from loaded points ([`Engine::region_from`]).
pub(super) struct Built {
    /// The state, interior first, passing interior points only; `None` if
    /// no interior point passed.
    pub state: Option<RegionState>,
    /// The interior points that failed.
    pub failed: Vec<Failed>,
    /// The box of the k-NN balls the failed points' incomplete rows lack;
    /// `None` where a radius is not known.
    pub lacking: Option<Aabb>,
    /// Region points within [`ROW_HOPS`] hops of the failed points: about
    /// what fallback regions for them would hold.
    pub failed_reach: usize,
}

/// What building a tile's region came to ([`Engine::tile_parts`]).
enum TileBuild {
    /// Its regions were emitted, from this many parts.
    Parts(usize),
    /// Nothing was emitted: the tile is better built again from this
    /// wider box.
    Widen(Aabb),
}

/// Counts for the report.
#[derive(Clone, Copy, Default)]
pub(super) struct RegionStats {
    /// Interior points whose tile could not finish them.
    pub reprocessed_points: u64,
    pub fallback_regions: usize,
    /// Points held over all regions (interior and halo).
    pub loaded_points: u64,
    /// Tiles built as regions of parts.
    pub split_tiles: usize,
    /// Tiles built again from a wider box.
    pub widened_tiles: usize,
}

impl RegionStats {
    fn add(&mut self, o: RegionStats) {
        self.reprocessed_points += o.reprocessed_points;
        self.fallback_regions += o.fallback_regions;
        self.loaded_points += o.loaded_points;
        self.split_tiles += o.split_tiles;
        self.widened_tiles += o.widened_tiles;
    }
}

/// What building a tile hands on, in order: each of its regions (the
/// tile's own, or its parts, then its fallback regions) as soon as it is
/// built, with the lease on its memory, then the tile's counts.
pub(super) enum TileItem {
    Region(Leased<RegionState>),
    Done(RegionStats),
}

/// Where a tile's regions go as they are built.
pub(super) type Emit<'e> = dyn FnMut(TileItem) -> Result<()> + 'e;

/// What the regions stage leaves: every region stored (none with
/// [`super::TempSpace::Small`], whose sweeps rebuild them), the first pass's
/// bandwidth terms, the counts.
pub(super) struct Regions {
    pub states: Blocks,
    /// Regions built (tiles and fallback regions).
    pub count: usize,
    pub terms: BandwidthSum,
    pub stats: RegionStats,
}

/// The share of a region's points its failed points may reach before the
/// tile is built again from a wider box ([`Engine::tile_parts`]): fallback
/// regions hold about what the failed points reach, and every sweep runs
/// over them, while building the tile again costs once.
const WIDEN_SHARE: f64 = 0.125;

/// Sorts the interior (`..n_int`) of loaded points by Morton code: k-NN
/// queries in spatial order run about three times faster than in scan-line
/// order, and every later step reads neighbours that are near in memory.
/// (The halo is queried in the order the breadth-first search meets it,
/// which follows the interior's.) Results do not depend on the order
/// (neighbourhoods are ordered by global index on ties, labels are smallest
/// ids, bandwidth sums are exact).
fn morton_sort(pts: &mut Points, n_int: usize) {
    let Some(bounds) = Aabb::of(pts.pos[..n_int].iter().copied()) else {
        return;
    };
    let mut keyed: Vec<(u64, u32)> = pts.pos[..n_int]
        .par_iter()
        .enumerate()
        .map(|(i, &p)| (crate::core::morton_code(p, &bounds), i as u32))
        .collect();
    keyed.par_sort_unstable();
    let sorted_ids: Vec<u64> = keyed.iter().map(|&(_, i)| pts.ids[i as usize]).collect();
    let sorted_pos: Vec<Vec3> = keyed.iter().map(|&(_, i)| pts.pos[i as usize]).collect();
    pts.ids[..n_int].copy_from_slice(&sorted_ids);
    pts.pos[..n_int].copy_from_slice(&sorted_pos);
}

/// The error when the state writer stopped (its own error is reported).
fn writer_gone() -> Error {
    Error::InvalidParameter {
        name: "out-of-core",
        what: "internal: the region state writer stopped".into(),
    }
}

impl Engine<'_> {
    /// The regions stage: every tile's regions built, stored, and run
    /// through sweep 0 (input positions, ranges, the first pass's terms;
    /// the normals when there is no pass).
    pub(super) fn build_regions(
        &self,
        settings: &Settings,
        arrays: &mut PointArrays,
        progress: &dyn Progress,
    ) -> Result<Regions> {
        let dir = self.temp.as_ref().map(|t| t.path());
        // Region states are written once and read every sweep, on the
        // critical path: zstd's fast negative level.
        let mut states = Blocks::new(dir, "regions", 0)?.with_level(-3);
        progress.begin("regions", self.scan.taking_part);
        let mut stats = RegionStats::default();
        let mut terms = BandwidthSum::default();
        let mut count = 0;
        // Stored for the sweeps to read back; with the temp space small,
        // each sweep builds the same regions again instead.
        let stored = settings.iterations > 0 && !self.rebuilds_regions();
        {
            let cur = arrays.positions.as_mut_slice();
            let ranges = arrays.ranges.as_mut_slice();
            let normals = arrays.normals.as_mut_slice();
            let status = arrays.status.as_mut_slice();
            let flags = arrays.flags.as_mut_slice();
            let file_backed = arrays.file_backed;
            let mut since_release = 0u64;
            let states = &mut states;
            let (stats, terms, count) = (&mut stats, &mut terms, &mut count);
            // States are encoded here, then compressed and written by
            // their own thread, beside the next region's k-NN work; a
            // bounded channel of one keeps at most two encodings in memory,
            // each with its region's lease.
            std::thread::scope(|s| -> Result<()> {
                let (tx, rx) = crossbeam::channel::bounded::<(Vec<u8>, Arc<Lease>)>(1);
                let writer = s.spawn(move || -> Result<()> {
                    let mut packed = Vec::new();
                    for (bytes, lease) in rx {
                        let key = states.add_key();
                        states.append_from(key, &bytes, &mut packed)?;
                        // The encoding's memory, then its region's lease
                        // (if the consumer is done with it) go back.
                        drop((bytes, lease));
                    }
                    Ok(())
                });
                // Each encoding is fresh memory, covered by its region's
                // lease until written: reused buffers would hold memory
                // no lease counts.
                let send = |st: &RegionState, lease: &Arc<Lease>| {
                    if !stored {
                        return Ok(());
                    }
                    let mut bytes = Vec::new();
                    st.encode_into(&mut bytes);
                    tx.send((bytes, Arc::clone(lease)))
                        .map_err(|_| writer_gone())
                };
                // The loader thread reads a tile and builds its regions (the
                // k-NN work, fallbacks included) while this one finishes the
                // previous tile's: their serial parts overlap each other's
                // parallel ones.
                let built = prefetch_each(
                    self.plan.tiles.len(),
                    |t, emit| self.tile_regions(t, settings.k, emit),
                    |_, item| {
                        let Leased {
                            item: mut st,
                            lease,
                        } = match item {
                            TileItem::Region(r) => r,
                            TileItem::Done(tile) => {
                                stats.add(tile);
                                return Ok(());
                            }
                        };
                        *count += 1;
                        stats.loaded_points += st.ids.len() as u64;
                        let pos0 = std::mem::take(&mut st.pos0);
                        for i in 0..st.n_interior {
                            cur[st.ids[i] as usize] = pos0[i];
                        }
                        progress.advance(st.n_interior as u64);
                        let in_sample = self.first_flags(&st, &pos0, flags);
                        // Its halo points, whose owners (if stored
                        // before) must hold their results back.
                        if !flags.is_empty() {
                            for &id in &st.ids[st.n_interior..] {
                                flags[id as usize] |= HELD_BY_LATER;
                            }
                        }
                        if settings.iterations == 0 {
                            if !normals.is_empty() {
                                let r = range::estimate(&pos0, &st.graph);
                                for i in 0..st.n_interior {
                                    normals[st.ids[i] as usize] = r[i].n;
                                }
                            }
                            return send(&st, &Arc::new(lease));
                        }
                        let lease = Arc::new(lease);
                        send(&st, &lease)?;
                        since_release += st.ids.len() as u64;
                        let mut r = st.into_region(pos0);
                        r.set_sample(in_sample);
                        *terms = terms.merge(first_terms(&mut r, settings, ranges, status)?);
                        // The region's memory is given back only now.
                        drop((r, lease));
                        // The arrays' pages, as the sweeps release them.
                        if file_backed && since_release >= super::sweep::RELEASE_EVERY {
                            release_pages(cur);
                            release_pages(ranges);
                            release_pages(normals);
                            release_pages(status);
                            release_pages(flags);
                            self.page_cache.trim_if_over();
                            since_release = 0;
                        }
                        Ok(())
                    },
                );
                drop(tx);
                // The writer's own error (a full disk) explains a closed channel.
                let written = writer.join().unwrap_or_else(|_| Err(writer_gone()));
                written.and(built)
            })?;
        }
        progress.end("regions");
        self.bins.forget();
        Ok(Regions {
            states,
            count,
            terms,
            stats,
        })
    }

    /// Sweep 0's flags of a region's interior (at the input positions
    /// `pos0`) to `flags`: in the sample, and, in a part run, tainted; which
    /// of all its points are in the sample (empty: every point).
    fn first_flags(&self, st: &RegionState, pos0: &[Vec3], flags: &mut [u8]) -> Vec<bool> {
        let in_sample = crate::core::sample::members(self.sample.as_ref(), pos0);
        if flags.is_empty() {
            return in_sample;
        }
        let taint = match self.options.part {
            Some(_) => part::first_taint(&self.trusted, pos0, &st.graph, self.reach().hops),
            None => Vec::new(),
        };
        for i in 0..st.n_interior {
            let mut b = 0;
            if in_sample.get(i) == Some(&true) {
                b |= part::IN_SAMPLE;
            }
            if taint.get(i) == Some(&true) {
                b |= part::taint_bit(0);
            }
            // Clears a mark by a region stored before: a sweep runs the
            // regions in this order, so they will have read the point.
            flags[st.ids[i] as usize] = b;
        }
        in_sample
    }

    /// The regions of processing tile `t` at neighbourhood size `k`, handed
    /// to `emit` as they are built: its interior with a halo, from the bins;
    /// the tile's region (or, when that is larger than the regions' whole
    /// share of the budget, regions of parts of it: [`Engine::tile_parts`]),
    /// then fallback regions for what it could not finish.
    pub(super) fn tile_regions(&self, t: usize, k: usize, emit: &mut Emit<'_>) -> Result<()> {
        let t0 = Instant::now();
        let mut pts = self.read_tile(t)?;
        let n_int = pts.len();
        let mut stats = RegionStats::default();
        let Some(bounds) = Aabb::of(pts.pos.iter().copied()) else {
            return emit(TileItem::Done(stats));
        };
        let k_eff = self.k_eff(k);
        // Twice and a half the estimated reach (the k-NN balls of the
        // points ROW_HOPS hops out end HOPS radii from the interior): the
        // estimate assumes an even surface density, and walls and
        // vegetation have larger k-NN radii. Measured on the synthetic
        // scenes at 1 M points: at 1.25x, 16 % halo and 675 points in 41
        // fallback regions; at 2.5x, 10 % and 3 points in 5 (the kept halo
        // is bounded by the hops, not by the box, from there on).
        let w = self.reach().hops as f64 * 2.5 * self.radius_estimate(t, k_eff);
        let mut shape = Shape::Box(self.expand(&bounds, w));
        let skip = Skip {
            tile: Some(t),
            ..Skip::default()
        };
        self.load_shape(&shape, skip, &mut pts)?;
        morton_sort(&mut pts, n_int);
        let t_load = t0.elapsed().as_secs_f64();
        let mut failed = Vec::new();
        // A tile whose failed points would need fallback regions of much
        // of its own size is built once more from a wider box: noise many
        // spacings deep has a fringe of points whose k-NN balls are a few
        // times the typical one. At most half the halo width again, so
        // what is loaded stays near the first box; rows still incomplete
        // then go to fallback regions. (Dense fandisk, 1 M points, noise
        // 13 spacings, k = 128: 914 failed points had 184 fallback regions
        // built, which loaded 18.8 M points and held 2.1 M; widened, the
        // 8 tiles need none, halo 3.22 -> 1.17, wall 0.56x.)
        let mut widen = Some(self.expand(&bounds, 1.5 * w));
        let parts = loop {
            match self.tile_parts(
                &pts,
                0..n_int,
                &shape,
                k_eff,
                widen.take(),
                emit,
                &mut failed,
            )? {
                TileBuild::Parts(n) => break n,
                TileBuild::Widen(b) => {
                    shape = Shape::Box(b);
                    pts.truncate(n_int);
                    self.load_shape(&shape, skip, &mut pts)?;
                    stats.widened_tiles += 1;
                }
            }
        };
        stats.split_tiles += usize::from(parts > 1);
        if !failed.is_empty() {
            stats.reprocessed_points += failed.len() as u64;
            self.fallback_regions(t, &pts, &shape, failed, k_eff, emit, &mut stats)?;
        }
        if debug() {
            eprintln!(
                "tile {t}: build {:.3}s (load {t_load:.3}s)",
                t0.elapsed().as_secs_f64()
            );
        }
        emit(TileItem::Done(stats))
    }

    /// The region of the interior points `part` of the loaded points `pts`
    /// (interior first, in Morton order), emitted with its lease, its
    /// failed points added to `failed`. A region larger than the regions'
    /// whole share of the budget (a scan whose halos are wider than the
    /// model's, [`super::ledger`]) is not built: each half of `part` (in
    /// Morton order, so a compact half) is built instead, the other half
    /// among its halo. The outputs do not depend on the split: every
    /// region's completeness is measured.
    ///
    /// With `widen` (a box around `shape`), a region whose failed points
    /// reach more than [`WIDEN_SHARE`] of its points is not emitted: the
    /// box of what they lack, within `widen`, is returned instead.
    #[allow(clippy::too_many_arguments)]
    fn tile_parts(
        &self,
        pts: &Points,
        part: std::ops::Range<usize>,
        shape: &Shape,
        k_eff: usize,
        widen: Option<Aabb>,
        emit: &mut Emit<'_>,
        failed: &mut Vec<Failed>,
    ) -> Result<TileBuild> {
        let mut lease = self.ledger.lease();
        // The loaded points count while the region is built from them, as
        // far as the share goes: parts of a tile share its loaded points,
        // so only the region itself can be too large (and split).
        let mut loaded = pts.build_bytes();
        if part.start > 0 {
            loaded *= 2; // the part's copy below
        }
        let capacity = self.ledger.capacity();
        let built = {
            let mut grow = |bytes: u64| {
                bytes <= capacity && lease.grow_to((loaded + bytes).min(capacity), &mut || false)
            };
            if part.start == 0 {
                self.region_from(pts, part.len(), shape, k_eff, f64::INFINITY, &mut grow)?
            } else {
                // The part first, then every other loaded point.
                let mut p = Points::default();
                let rest = (0..part.start).chain(part.end..pts.len());
                for i in part.clone().chain(rest) {
                    p.push(pts.ids[i], pts.pos[i]);
                }
                self.region_from(&p, part.len(), shape, k_eff, f64::INFINITY, &mut grow)?
            }
        };
        let Some(built) = built else {
            // What the refused region held goes back before its halves
            // wait for theirs.
            drop(lease);
            if part.len() < 2 {
                return Err(self.region_too_large(k_eff));
            }
            if debug() {
                eprintln!("tile part of {} interior points: split", part.len());
            }
            let mid = part.start + part.len() / 2;
            // Halves are built without widening: each comes back as parts.
            let mut parts = 0;
            for half in [part.start..mid, mid..part.end] {
                if let TileBuild::Parts(n) =
                    self.tile_parts(pts, half, shape, k_eff, None, emit, failed)?
                {
                    parts += n;
                }
            }
            return Ok(TileBuild::Parts(parts));
        };
        if let (Some(limit), Some(lacking)) = (widen, built.lacking) {
            let held = built.state.as_ref().map_or(0, |st| st.ids.len());
            let wider = bbox_intersection(&bbox_union(&shape.bbox(), &lacking), &limit);
            if built.failed_reach as f64 > WIDEN_SHARE * held as f64
                && !covers(&shape.bbox(), &wider)
            {
                if debug() {
                    eprintln!(
                        "tile part of {} interior points: {} failed, reaching {} of {held}: widen",
                        part.len(),
                        built.failed.len(),
                        built.failed_reach
                    );
                }
                return Ok(TileBuild::Widen(wider));
            }
        }
        failed.extend(built.failed);
        if let Some(st) = built.state {
            lease.shrink_to(budget::region_bytes(st.ids.len(), k_eff));
            emit(TileItem::Region(Leased { item: st, lease }))?;
        }
        Ok(TileBuild::Parts(1))
    }

    /// The error when the region of a single point does not fit the
    /// regions' share of the budget.
    pub(super) fn region_too_large(&self, k_eff: usize) -> Error {
        Error::OutOfMemory {
            what: format!(
                "the neighbourhoods of a single point at k = {k_eff} reach more points than \
                 the budget's share for regions ({} MiB of --memory {} MiB) holds; raise \
                 --memory, or lower --k",
                self.ledger.capacity() >> 20,
                self.options.memory >> 20
            ),
        }
    }

    /// A region over the loaded points `pts` (the first `n_int` are the
    /// interior) that are complete within `shape`: the k-NN rows of the
    /// points within [`ROW_HOPS`] hops of the interior, found breadth
    /// first; points one hop further are kept as inputs (values only) with
    /// rows marked incomplete, the rest of the loaded points are dropped. The failed
    /// interior points come with their k-NN radius here (an upper bound of
    /// their true one); what they lack grows by at most `cap` a row.
    ///
    /// The region's memory is leased as it grows: `grow(bytes)` before each
    /// ring of the search, for the points found so far at the model's bytes
    /// a point ([`budget::region_bytes`]). `None` when it refuses: the
    /// region would be larger than the regions' whole share of the budget.
    pub(super) fn region_from(
        &self,
        pts: &Points,
        n_int: usize,
        shape: &Shape,
        k_eff: usize,
        cap: f64,
        grow: &mut dyn FnMut(u64) -> bool,
    ) -> Result<Option<Built>> {
        let (li, lp) = (&pts.ids, &pts.pos);
        // The region's largest buffers are reserved fallibly: past the
        // budget (a scan whose halos outgrow the model) the run ends in an
        // error that says so, and removes its temp files, instead of an
        // abort.
        let short = |rows: usize| crate::Error::OutOfMemory {
            what: format!(
                "building a region of {n_int} interior points and {rows} k-NN rows of \
                     {k_eff} ({} MiB), the run needed more memory than this machine or its \
                     limit allows: this scan's halos are wider than the budget's model; \
                     raise the limit, or --memory (the budget was {} MiB)",
                (rows as u64 * k_eff as u64 * 4) >> 20,
                self.options.memory >> 20
            ),
        };
        let row_hops = self.reach().row_hops;
        let tq = Instant::now();
        let index = NeighborIndex::new(lp, li);
        let t_tree = tq.elapsed().as_secs_f64();
        let n = lp.len();
        // Position of each loaded point in the region (u32::MAX: not in it).
        let mut slot = vec![u32::MAX; n];
        let mut members: Vec<u32> = (0..n_int as u32).collect();
        for (i, s) in slot.iter_mut().enumerate().take(n_int) {
            *s = i as u32;
        }
        let mut rows: Vec<u32> = Vec::new(); // neighbour rows, by member
        let mut radius2: Vec<f64> = Vec::new();
        let mut exact: Vec<bool> = Vec::new();
        let mut k_got = k_eff;
        let mut level_start = 0usize;
        // Members in breadth-first order: `hop_ends[d]` of them are within
        // `d` hops of the interior.
        let mut hop_ends = vec![n_int];
        for _level in 0..=row_hops {
            if !grow(budget::region_bytes(members.len(), k_eff)) {
                return Ok(None);
            }
            let queries: Vec<u32> = members[level_start..].to_vec();
            level_start = members.len();
            if queries.is_empty() {
                break;
            }
            let g = index.graph_of(&queries, k_eff);
            k_got = g.k;
            let held = rows.len() / g.k.max(1) + queries.len();
            rows.try_reserve_exact(queries.len() * g.k)
                .map_err(|_| short(held))?;
            for (row, &q) in queries.iter().enumerate() {
                let r2 = g.radius2[row];
                let ok = g.k == k_eff && shape.contains_ball(lp[q as usize], r2);
                exact.push(ok);
                radius2.push(r2);
                for &j in g.of(row) {
                    if slot[j as usize] == u32::MAX {
                        slot[j as usize] = members.len() as u32;
                        members.push(j);
                    }
                    rows.push(j);
                }
            }
            hop_ends.push(members.len());
        }
        drop(index);
        let t_q = tq.elapsed().as_secs_f64();
        let k = k_got;
        let queried = exact.len();
        if !grow(budget::region_bytes(members.len(), k_eff)) {
            return Ok(None);
        }
        // The outer ring: inputs only.
        rows.try_reserve_exact((members.len() - queried) * k)
            .map_err(|_| short(members.len()))?;
        for m in queried..members.len() {
            exact.push(false);
            radius2.push(f64::INFINITY);
            rows.extend(std::iter::repeat_n(members[m], k));
        }
        let mut need = exact.clone();
        // From loaded indices to region slots, in place: a second array of
        // rows would double the region's largest buffer while it is built.
        let mut neighbors = rows;
        for j in neighbors.iter_mut() {
            *j = slot[*j as usize];
        }
        let hop_graph = KnnGraph {
            k,
            neighbors,
            radius2: Vec::new(),
        };
        for _ in 0..row_hops {
            need = hop_graph.hop(&need);
        }
        // What the failing points lack: the k-NN balls of the incomplete
        // rows within ROW_HOPS hops of them (radii here bound the true ones).
        let mut lacking: Option<Aabb> = None;
        let mut unknown = false;
        let mut failed_reach = 0;
        {
            let mut level = vec![u8::MAX; members.len()];
            let mut frontier: Vec<usize> = (0..n_int).filter(|&i| !need[i]).collect();
            for &i in &frontier {
                level[i] = 0;
            }
            for l in 0..=row_hops {
                let mut next = Vec::new();
                for &m in &frontier {
                    if !exact[m] {
                        if k != k_eff || !radius2[m].is_finite() {
                            unknown = true;
                        } else {
                            // The radius here is only an upper bound, loose
                            // for rows that saw few points: grow by at most
                            // `cap` per round.
                            let r = radius2[m].sqrt().min(cap) * (1.0 + 4.0 * RADIUS_SLACK) + 1e-9;
                            let p = lp[members[m] as usize];
                            let b = Aabb {
                                min: p.map(|v| v - r),
                                max: p.map(|v| v + r),
                            };
                            lacking = Some(match lacking {
                                None => b,
                                Some(a) => bbox_union(&a, &b),
                            });
                        }
                    }
                    if l < row_hops {
                        for &j in hop_graph.of(m) {
                            if level[j as usize] == u8::MAX {
                                level[j as usize] = (l + 1) as u8;
                                next.push(j as usize);
                            }
                        }
                    }
                }
                failed_reach += frontier.len();
                frontier = next;
            }
        }
        let lacking = if unknown { None } else { lacking };
        let failed: Vec<Failed> = (0..n_int)
            .filter(|&i| !need[i])
            .map(|i| Failed {
                id: li[i],
                pos: lp[i],
                radius: if k == k_eff && radius2[i].is_finite() {
                    radius2[i].sqrt()
                } else {
                    0.0
                },
            })
            .collect();
        let passed = n_int - failed.len();
        if debug() && n_int > 10000 {
            eprintln!(
                "region_from n={n} tree {t_tree:.3} queries {t_q:.3} total {:.3}",
                tq.elapsed().as_secs_f64()
            );
        }
        if passed == 0 {
            return Ok(Some(Built {
                state: None,
                failed,
                lacking,
                failed_reach,
            }));
        }
        // Rows the region may not trust get an infinite radius: the core
        // then marks them incomplete (its loaded box is unbounded here).
        let radius2: Vec<f64> = radius2
            .iter()
            .zip(&exact)
            .map(|(&r, &ok)| if ok { r } else { f64::INFINITY })
            .collect();
        let graph = KnnGraph {
            k,
            neighbors: hop_graph.neighbors,
            radius2,
        };
        let ids: Vec<u64> = members.iter().map(|&m| li[m as usize]).collect();
        let pos: Vec<Vec3> = members.iter().map(|&m| lp[m as usize]).collect();
        let state = if failed.is_empty() {
            RegionState {
                ids,
                pos0: pos,
                n_interior: n_int,
                hop_ends,
                graph,
            }
        } else {
            let mut order: Vec<u32> = (0..n_int as u32).filter(|&i| need[i as usize]).collect();
            order.extend((0..n_int as u32).filter(|&i| !need[i as usize]));
            order.extend(n_int as u32..members.len() as u32);
            RegionState::permuted(ids, pos, graph, &order, passed, hop_ends)
        };
        Ok(Some(Built {
            state: Some(state),
            failed,
            lacking,
            failed_reach,
        }))
    }
}
