//! The per-point arrays a run keeps by global index, between and across
//! sweeps: current and next positions, current and next ranges, output
//! normals and segment labels. Out of core they are file-backed maps in the
//! temp directory (page cache, written back and dropped under pressure,
//! released after each sweep); else anonymous memory.
//!
//! Each point's entries are written by its own region only (the one where
//! it is interior), where its results are complete; every region holding
//! the point reads them in the next sweep. So all loaded positions and
//! ranges are exact at the start of a sweep.

use super::super::spill::TempDir;
use super::super::store::Store;
use crate::core::geom::Vec3;
use crate::core::range::Range;
use crate::core::{Method, Settings, Status};
use crate::Result;

/// A range as stored between sweeps.
#[inline]
pub(super) fn pack_range(r: &Range) -> [f64; 4] {
    [r.n[0], r.n[1], r.n[2], r.h]
}

#[inline]
pub(super) fn unpack_range(v: &[f64; 4]) -> Range {
    Range {
        n: [v[0], v[1], v[2]],
        h: v[3],
    }
}

/// The per-point arrays of a run.
pub(super) struct PointArrays {
    /// Positions at the start of the current pass (local coordinates).
    pub cur: Store<Vec3>,
    /// Positions the current pass writes.
    pub next: Store<Vec3>,
    /// The ranges of the current positions, written by each point's own
    /// region (where its neighbourhood is complete) at the end of a sweep,
    /// read by every region holding the point in the next: step 1 is
    /// computed once per pass, as in memory, not again at the start of
    /// each sweep. Empty without passes.
    pub ranges_cur: Store<[f64; 4]>,
    /// The ranges the current sweep writes for the next one; empty with
    /// fewer than two passes.
    pub ranges_next: Store<[f64; 4]>,
    pub normals: Store<Vec3>,
    /// Segment labels: for the mean-shift method with at least one pass,
    /// when asked for.
    pub labels: Option<Store<u64>>,
    /// Each point's [`Status`] as its region decided it ([`StatusByte`]):
    /// with a surface test, else empty.
    pub status: Store<u8>,
    /// Each point's sample and taint bits ([`super::part`]), written by its
    /// own region: with a bandwidth sample or in a part run, else empty.
    pub flags: Store<u8>,
    pub file_backed: bool,
}

/// A point's status as stored: the low nibble before the first pass
/// (volume or surface, from sweep 0), the high nibble after the first
/// pass's sorting (sweep 1). Two nibbles, because sweep 1's regions read
/// the halo points' first status while their owners write the second.
pub(super) struct StatusByte;

impl StatusByte {
    /// The status pass `pass` (from 0) starts from.
    pub fn read(b: u8, pass: usize) -> Status {
        Status::from_u8(if pass == 0 { b & 0x0f } else { b >> 4 })
    }

    /// The byte once the first pass sorted the point as `st`.
    pub fn sorted(b: u8, st: Status) -> u8 {
        (b & 0x0f) | (st as u8) << 4
    }
}

/// The arrays a run hands back once the sweeps are done.
pub(super) struct Results {
    pub positions: Store<Vec3>,
    pub normals: Store<Vec3>,
    pub labels: Option<Store<u64>>,
    pub status: Store<u8>,
    pub flags: Store<u8>,
}

impl PointArrays {
    /// Arrays for `n` points: files in `temp`, else anonymous memory; the
    /// flags when `flagged`.
    pub fn new(
        temp: Option<&TempDir>,
        n: usize,
        settings: &Settings,
        flagged: bool,
    ) -> Result<PointArrays> {
        let dir = temp.map(|t| t.path());
        fn store<T: super::super::store::Plain>(
            dir: Option<&std::path::Path>,
            name: &str,
            n: usize,
        ) -> Result<Store<T>> {
            match dir {
                Some(d) => Store::file(&d.join(name), n),
                None => Store::anon(n),
            }
        }
        let iterations = settings.iterations;
        let with_labels = settings.params.method == Method::MeanShift
            && iterations > 0
            && settings.params.segment_labels;
        Ok(PointArrays {
            cur: store(dir, "positions-a", n)?,
            next: store(dir, "positions-b", n)?,
            normals: store(dir, "normals", n)?,
            labels: if with_labels {
                Some(store(dir, "labels", n)?)
            } else {
                None
            },
            ranges_cur: if iterations > 0 {
                store(dir, "ranges-a", n)?
            } else {
                Store::anon(0)?
            },
            ranges_next: if iterations > 1 {
                store(dir, "ranges-b", n)?
            } else {
                Store::anon(0)?
            },
            status: if settings.surface.is_some() {
                store(dir, "status", n)?
            } else {
                Store::anon(0)?
            },
            flags: if flagged {
                store(dir, "flags", n)?
            } else {
                Store::anon(0)?
            },
            file_backed: dir.is_some(),
        })
    }

    /// After a sweep: what it wrote becomes current; the mapped pages are
    /// released.
    pub fn advance(&mut self) {
        std::mem::swap(&mut self.cur, &mut self.next);
        std::mem::swap(&mut self.ranges_cur, &mut self.ranges_next);
        self.ranges_cur.release(self.file_backed);
        self.ranges_next.release(self.file_backed);
        self.cur.release(self.file_backed);
        self.next.release(self.file_backed);
    }

    /// The outputs, once no sweep is left; the other arrays are dropped.
    pub fn into_results(self) -> Results {
        Results {
            positions: self.cur,
            normals: self.normals,
            labels: self.labels,
            status: self.status,
            flags: self.flags,
        }
    }
}
