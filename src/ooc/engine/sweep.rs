//! The sweeps: one per pass, over every stored region.
//!
//! The range bandwidth of a pass is a global mean (exact integer sums), and
//! it is needed before step 2 of that pass can start anywhere; so a pass
//! cannot run tile by tile to the end, and each pass is a sweep. A sweep
//! decodes a region's graph, takes the current positions and ranges of all
//! its points from the per-point arrays (exact for every point: each was
//! written by its own region in the previous sweep), runs the filter with
//! the pass's bandwidth and writes its interior's new positions; then, but
//! in the last pass, the next pass's ranges and bandwidth terms, and in the
//! last pass the normals, labels and the label pairs of its halo. New
//! positions and ranges of points that later regions hold are held back
//! until the sweep ends ([`Deferred`]); the rest are written in place.

use super::super::spill::ReadBuffers;
use super::super::store::release_pages;
use super::arrays::{pack_range, refit_bit, unpack_range, PointArrays, StatusByte};
use super::deferred::{Deferred, HELD_BY_LATER};
use super::labels::{LabelPairs, PairWriter};
use super::ledger::{Lease, Leased, Ledger};
use super::part;
use super::prefetch::prefetch_each;
use super::regions::{Emit, Regions, TileItem};
use super::state::{RegionState, Spare};
use super::{Engine, FlagBits};
use crate::core::geom::Vec3;
use crate::core::range::{Bandwidth, BandwidthSum};
use crate::core::{Region, Settings, Status};
use crate::ooc::cache::PageCache;
use crate::progress::Progress;
use crate::{Error, Result};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Every interior point of a region must give its bandwidth terms: a
/// missing one would change the global bandwidth silently.
/// (Points held back from the bandwidths, [`Status`] other than surface,
/// give none.)
fn check_terms(terms: &BandwidthSum, r: &Region) -> Result<()> {
    let status = r.status();
    let giving = (0..r.n_interior)
        .filter(|&i| status.get(i).is_none_or(|&s| s == Status::Surface) && r.sampled(i))
        .count() as u64;
    if terms.count() == giving {
        return Ok(());
    }
    Err(Error::InvalidParameter {
        name: "out-of-core",
        what: format!(
            "internal: {} of {} interior surface points lack bandwidth terms (halo rule out of date)",
            giving - terms.count().min(giving),
            giving
        ),
    })
}

/// Step 1 of the next pass on a region whose positions are this pass's
/// output: its bandwidth terms, checked complete (the interior's ranges are
/// the region's). Bandwidth sums are exact integers, so the caller may
/// merge them in any order.
fn pass_terms(r: &mut Region) -> Result<BandwidthSum> {
    r.estimate_range();
    checked_terms(r)
}

/// The region's bandwidth terms, checked complete.
fn checked_terms(r: &Region) -> Result<BandwidthSum> {
    let terms = r.bandwidth_terms();
    check_terms(&terms, r)?;
    Ok(terms)
}

/// Sweep 0's step 1, at the input positions: [`pass_terms`], the volumes
/// held back first (their interior's status to `status`, by global id).
pub(super) fn first_terms(
    r: &mut Region,
    settings: &Settings,
    ranges: &mut [[f64; 4]],
    status: &mut [u8],
) -> Result<BandwidthSum> {
    r.estimate_range();
    if let (Some(test), true) = (&settings.surface, settings.sorts_points()) {
        r.hold_volumes(test);
        let st = r.status();
        for i in 0..r.n_interior {
            status[r.ids[i] as usize] = st[i] as u8;
        }
    }
    let terms = checked_terms(r)?;
    // (Not kept where every sweep estimates the ranges itself.)
    if !ranges.is_empty() {
        let rs = r.ranges();
        for i in 0..r.n_interior {
            ranges[r.ids[i] as usize] = pack_range(&rs[i]);
        }
    }
    Ok(terms)
}

/// The per-point arrays as one sweep sees them: read the current, write the
/// next in place (but what others hold, [`Deferred`]).
struct SweepArrays<'s> {
    positions: &'s mut [Vec3],
    ranges: &'s mut [[f64; 4]],
    held: Deferred,
    normals: &'s mut [Vec3],
    labels: Option<&'s mut [u64]>,
    /// Read for every point of a region, written for its interior.
    status: &'s mut [u8],
    /// Sample and taint bits, likewise (empty: none).
    flags: &'s mut [u8],
    /// Whether the arrays are file-backed maps (their pages can be released
    /// during the sweep, see [`SweepArrays::release`]).
    file_backed: bool,
}

/// Points a sweep processes (regions' points, halos included) between two
/// releases of the arrays' pages: about 150 MB of the arrays a time.
pub(super) const RELEASE_EVERY: u64 = 1 << 20;

impl SweepArrays<'_> {
    /// Releases the mapped pages of the per-point arrays (file-backed only:
    /// they stay in the page cache, written back, and are read back the
    /// same), so that the sweep's file-backed resident memory stays near
    /// what a few regions touch, not the whole arrays (at 100 M points the
    /// page cache held 10 GiB of them, which a container's memory limit
    /// counts).
    fn release(&self) {
        if !self.file_backed {
            return;
        }
        release_pages(self.positions);
        release_pages(self.ranges);
        release_pages(self.normals);
        if let Some(l) = &self.labels {
            release_pages(l);
        }
        release_pages(self.status);
        release_pages(self.flags);
    }
}

/// Where a sweep's regions come from, in the regions stage's order.
pub(super) enum Source<'a> {
    /// Stored by the regions stage, one a key.
    Stored(&'a super::super::spill::Blocks),
    /// Built again from the bins, tile by tile ([`super::TempSpace::Small`]):
    /// `build(t, emit)` gives tile `t`'s regions, as the regions stage built
    /// them.
    Rebuilt {
        tiles: usize,
        build: &'a (dyn Fn(usize, &mut Emit<'_>) -> Result<()> + Sync),
    },
}

/// The pool of spares, whatever a panic left in it.
fn lock(spares: &Mutex<Vec<Recycled>>) -> std::sync::MutexGuard<'_, Vec<Recycled>> {
    spares.lock().unwrap_or_else(|p| p.into_inner())
}

/// A region's memory after its pass, for the next region to reuse, with
/// its lease (none when fresh).
#[derive(Default)]
struct Recycled {
    state: Spare,
    positions: Vec<Vec3>,
    lease: Option<Lease>,
}

/// The memory the sweeps reuse from region to region and sweep to sweep
/// (fresh buffers of a region's size are page faults and zeroing, a
/// quarter of the out-of-core run's CPU at k = 128): as many regions' as
/// are in flight (consumed, queued, loading), and the reads' buffers.
#[derive(Default)]
struct SweepMemory {
    regions: Mutex<Vec<Recycled>>,
    read: Mutex<ReadBuffers>,
}

/// One sweep: the pass's settings, bandwidth, its index (from 0) and
/// whether it is the last.
struct Sweep<'a> {
    settings: &'a Settings,
    bandwidth: Bandwidth,
    pass: usize,
    last: bool,
    /// Whether taint is spread (a part run).
    part: bool,
    /// What the flags carry.
    bits: FlagBits,
    /// Trimmed with each release of the arrays' pages.
    page_cache: &'a PageCache,
    /// Where held-back results spill (`None`: memory).
    temp_dir: Option<&'a std::path::Path>,
    /// How far the regions reach, and whether the sweep estimates ranges.
    reach: super::Reach,
    /// The regions' share of the budget: each region in memory (and each
    /// spare kept for reuse) holds a lease on it.
    ledger: &'a Arc<Ledger>,
}

impl Sweep<'_> {
    /// Whether the sweep writes the next pass's ranges: in every pass but
    /// the last, where the ranges are stored between sweeps.
    fn writes_ranges(&self) -> bool {
        !self.last && !self.reach.estimates_ranges()
    }

    /// Runs the pass over every region of `source`; the next pass's
    /// bandwidth terms (none in the last pass).
    fn run(
        &self,
        source: &Source<'_>,
        arrays: &mut PointArrays,
        pairs: &mut PairWriter<'_>,
        memory: &SweepMemory,
        progress: &dyn Progress,
    ) -> Result<BandwidthSum> {
        let mut a = SweepArrays {
            positions: arrays.positions.as_mut_slice(),
            ranges: arrays.ranges.as_mut_slice(),
            held: Deferred::new(self.temp_dir, self.writes_ranges())?,
            normals: arrays.normals.as_mut_slice(),
            labels: arrays.labels.as_mut().map(|l| l.as_mut_slice()),
            status: arrays.status.as_mut_slice(),
            flags: arrays.flags.as_mut_slice(),
            file_backed: arrays.file_backed,
        };
        let mut next_terms = BandwidthSum::default();
        let mut since_release = 0u64;
        let (spares, read) = (&memory.regions, &memory.read);
        let items = match source {
            Source::Stored(states) => states.keys(),
            Source::Rebuilt { tiles, .. } => *tiles,
        };
        prefetch_each(
            items,
            |i, emit: &mut dyn FnMut((RegionState, Vec<Vec3>, Lease)) -> Result<()>| {
                let states = match source {
                    Source::Stored(states) => states,
                    // The input positions serve as the buffer the current
                    // ones are gathered into.
                    Source::Rebuilt { build, .. } => {
                        return build(i, &mut |item| match item {
                            TileItem::Region(Leased {
                                item: mut st,
                                lease,
                            }) => {
                                let positions = std::mem::take(&mut st.pos0);
                                emit((st, positions, lease))
                            }
                            TileItem::Done(_) => Ok(()),
                        });
                    }
                };
                let mut bufs = read.lock().unwrap_or_else(|p| p.into_inner());
                if !states.read_first_into(i, &mut bufs)? {
                    return Err(Error::InvalidParameter {
                        name: "tmp-dir",
                        what: "a region state is missing from the temp directory".into(),
                    });
                }
                let mut spare = lock(spares).pop().unwrap_or_default();
                let mut lease = spare.lease.take().unwrap_or_else(|| self.ledger.lease());
                // The region's memory, at the model's bytes a point, before
                // it is decoded; spares kept for reuse go first. Every
                // stored region fitted the ledger when it was built.
                let (points, k) = RegionState::size_of(&bufs.raw);
                let bytes = super::budget::region_bytes(points, k);
                if !lease.grow_to(bytes, &mut || lock(spares).pop().is_some()) {
                    return Err(Error::OutOfMemory {
                        what: format!(
                            "a stored region of {points} points does not fit the regions' \
                             share of the budget ({} MiB)",
                            self.ledger.capacity() >> 20
                        ),
                    });
                }
                let state = RegionState::decode_into(&bufs.raw, spare.state)?;
                emit((state, spare.positions, lease))
            },
            |_, (st, positions, lease)| {
                let n_interior = st.n_interior as u64;
                since_release += st.ids.len() as u64;
                let (terms, mut spare) = self.region(st, positions, &mut a, pairs)?;
                if matches!(source, Source::Stored(_)) {
                    spare.lease = Some(lease);
                    lock(spares).push(spare);
                    // A loader waiting for memory may take it.
                    self.ledger.notify();
                }
                if let Some(terms) = terms {
                    next_terms = next_terms.merge(terms);
                }
                if since_release >= RELEASE_EVERY {
                    a.release();
                    if a.file_backed {
                        self.page_cache.trim_if_over();
                    }
                    since_release = 0;
                }
                progress.advance(n_interior);
                Ok(())
            },
        )?;
        a.held.apply(a.positions, a.ranges)?;
        Ok(next_terms)
    }

    /// A part run's taint of this sweep, from the last sweep's for every
    /// point of the region: its interior's written, [`HOPS`] hops on.
    fn spread_taint(&self, r: &Region, flags: &mut [u8]) {
        let (read, write) = (part::taint_bit(self.pass), part::taint_bit(self.pass + 1));
        let t = r
            .ids
            .iter()
            .map(|&id| flags[id as usize] & read != 0)
            .collect();
        let t = part::spread(t, r.graph(), self.reach.hops);
        for i in 0..r.n_interior {
            let id = r.ids[i] as usize;
            flags[id] = (flags[id] & !write) | if t[i] { write } else { 0 };
        }
    }

    /// The pass on one region, its positions gathered into `positions`;
    /// its next pass's terms (but in the last pass) and its memory.
    fn region(
        &self,
        mut st: RegionState,
        mut positions: Vec<Vec3>,
        a: &mut SweepArrays<'_>,
        pairs: &mut PairWriter<'_>,
    ) -> Result<(Option<BandwidthSum>, Recycled)> {
        if !self.last {
            // Every result this sweep keeps (interior positions, ranges and
            // bandwidth terms) reads only rows the region was built to trust
            // (the reach's rows around the interior); the other rows only feed halo
            // results, which are dropped. Trusting them all lets the core
            // skip its completeness hops. The last sweep keeps them: halo
            // labels must come from complete rows only.
            st.graph.radius2.iter_mut().for_each(|r| *r = 0.0);
        }
        // The region's values gathered from the arrays, in parallel: reads
        // spread over the arrays (ids are input order), each a cache miss
        // or a page fault; serial, the positions' alone took 0.04-0.07 s of
        // a dense region's 0.3-0.6 s on one core while the other waited.
        // (Scattering the results back in parallel, each thread writing its
        // part of the array, gained nothing: 1.03x, 3 pairs at 10 M.)
        let (cur, flags) = (&*a.positions, &*a.flags);
        positions.clear();
        // Exactly: a recycled buffer grown by doubling holds memory past
        // the region's lease.
        positions.reserve_exact(st.ids.len());
        positions.par_extend(st.ids.par_iter().map(|&id| cur[id as usize]));
        let n_interior = st.n_interior;
        let ranges = (!self.reach.estimates_ranges()).then(|| {
            let ranges = &*a.ranges;
            st.ids
                .par_iter()
                .map(|&id| unpack_range(&ranges[id as usize]))
                .collect()
        });
        // Which ranges their owners refitted, for this pass's side test.
        let read = refit_bit(self.pass);
        let refitted = self.bits.refits.then(|| {
            st.ids
                .par_iter()
                .map(|&id| flags[id as usize] & read != 0)
                .collect()
        });
        let mut r = st.into_region(positions);
        match ranges {
            Some(ranges) => r.set_ranges(ranges, refitted),
            // As far out as the modes read them (the region is one hop
            // wider for it, [`super::Reach`]).
            None => r.estimate_range_of_pass(self.pass, self.reach.row_hops),
        }
        if self.bits.sample {
            r.set_sample(
                r.ids
                    .par_iter()
                    .map(|&id| flags[id as usize] & part::IN_SAMPLE != 0)
                    .collect(),
            );
        }
        if self.part {
            self.spread_taint(&r, a.flags);
        }
        let sorted = self.settings.sorts_points();
        if sorted {
            let (ids, status) = (&r.ids, &*a.status);
            r.set_status(
                ids.par_iter()
                    .map(|&id| StatusByte::read(status[id as usize], self.pass))
                    .collect::<Vec<Status>>(),
            );
        }
        r.filter_pass(self.settings, self.bandwidth, self.pass);
        let complete = r.complete();
        if let Some(i) = (0..n_interior).find(|&i| !complete[i]) {
            return Err(Error::InvalidParameter {
                name: "out-of-core",
                what: format!(
                    "internal: point {} incomplete in its region (halo rule out of date)",
                    r.ids[i]
                ),
            });
        }
        if sorted && self.pass == 0 {
            for (i, &st) in r.status()[..n_interior].iter().enumerate() {
                let id = r.ids[i] as usize;
                a.status[id] = StatusByte::sorted(a.status[id], st);
            }
        }
        let terms = if !self.last {
            let terms = pass_terms(&mut r)?;
            if self.bits.refits {
                let write = refit_bit(self.pass + 1);
                for i in 0..n_interior {
                    let f = &mut a.flags[r.ids[i] as usize];
                    *f = (*f & !write) | if r.refitted(i) { write } else { 0 };
                }
            }
            Some(terms)
        } else {
            if !a.normals.is_empty() {
                for i in 0..n_interior {
                    a.normals[r.ids[i] as usize] = r.normals[i];
                }
            }
            None
        };
        // The new positions and (but in the last pass) ranges, once this
        // region no longer reads the current ones.
        let ranges = r.ranges();
        for i in 0..n_interior {
            let id = r.ids[i] as usize;
            let range = self.writes_ranges().then(|| pack_range(&ranges[i]));
            if a.flags[id] & HELD_BY_LATER != 0 {
                a.held.hold(id as u64, r.positions[i], range.as_ref());
            } else {
                a.positions[id] = r.positions[i];
                if let Some(range) = range {
                    a.ranges[id] = range;
                }
            }
        }
        a.held.end_region()?;
        if self.last {
            if let (Some(ls), Some(rl)) = (a.labels.as_mut(), r.labels.as_ref()) {
                for i in 0..n_interior {
                    ls[r.ids[i] as usize] = rl[i];
                }
                for i in n_interior..r.ids.len() {
                    pairs.add(r.ids[i], rl[i]);
                }
                pairs.end_region()?;
            }
        }
        let (positions, ids, graph) = r.into_buffers();
        Ok((
            terms,
            Recycled {
                state: Spare::from_parts(ids, graph),
                positions,
                lease: None,
            },
        ))
    }
}

impl Engine<'_> {
    /// Sweeps 1..=P: pass p-1 with its bandwidth, from the terms of the
    /// sweep before, then the next pass's terms. On return the current
    /// positions are the output, and `pairs` holds the label pairs.
    pub(super) fn sweeps(
        &mut self,
        settings: &Settings,
        bits: FlagBits,
        regions: &Regions,
        arrays: &mut PointArrays,
        pairs: &LabelPairs,
        progress: &dyn Progress,
    ) -> Result<()> {
        let iterations = settings.iterations;
        let given = self
            .options
            .part
            .as_ref()
            .and_then(|p| p.bandwidths.as_ref());
        if given.is_some_and(|b| b.len() != iterations) {
            return Err(Error::Incompatible(format!(
                "the plan has bandwidths for {} passes, the run makes {iterations}",
                given.map_or(0, |b| b.len())
            )));
        }
        let mut terms = regions.terms;
        let memory = SweepMemory::default();
        for pass in 0..iterations {
            let t = Instant::now();
            let bandwidth = match given {
                Some(b) => b[pass],
                None => settings.bandwidth(terms.bandwidth(settings.k)),
            };
            progress.begin(
                &format!("pass {}/{}", pass + 1, iterations),
                self.scan.taking_part,
            );
            arrays.before_sweep(pass, iterations)?;
            let mut writer = pairs.writer();
            terms = {
                let engine = &*self;
                let build =
                    |t: usize, emit: &mut Emit<'_>| engine.tile_regions(t, settings.k, emit);
                let source = if engine.rebuilds_regions() {
                    Source::Rebuilt {
                        tiles: engine.plan.tiles.len(),
                        build: &build,
                    }
                } else {
                    Source::Stored(&regions.states)
                };
                let sweep = Sweep {
                    settings,
                    bandwidth,
                    pass,
                    last: pass + 1 == iterations,
                    part: engine.options.part.is_some(),
                    bits,
                    page_cache: &engine.page_cache,
                    temp_dir: engine.temp.as_ref().map(|t| t.path()),
                    reach: engine.reach(),
                    ledger: &engine.ledger,
                };
                sweep.run(&source, arrays, &mut writer, &memory, progress)?
            };
            writer.finish()?;
            progress.end("pass");
            arrays.after_sweep();
            self.report.bandwidths.push(bandwidth);
            self.report.seconds_sweeps.push(t.elapsed().as_secs_f64());
            self.sample_memory();
        }
        Ok(())
    }
}
