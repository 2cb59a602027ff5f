//! The per-point arrays a run keeps by global index, between and across
//! sweeps: positions, ranges, output normals and segment labels, status and
//! flags. Out of core they are file-backed maps in the temp directory (page
//! cache, written back and dropped under pressure, released after each
//! sweep); else anonymous memory.
//!
//! Each point's entries are written by its own region only (the one where
//! it is interior), where its results are complete; every region holding
//! the point reads them in the next sweep. So all loaded positions and
//! ranges are exact at the start of a sweep. One copy of each: a sweep
//! writes in place, and holds back the results of the points other
//! regions still read ([`super::deferred`]).
//!
//! Temp disk: an array is made when it is first written and its file goes
//! when it is dropped, so the arrays never all exist at once: the regions
//! stage writes the input positions and first ranges (beside the bins and
//! region states); the last sweep has the normals and labels too. On the
//! 10 M-point LiDAR scene (286 MiB of LAS) the temp disk at its peak went
//! from 1 811 to 1 421 MiB with the bins and region states gone when done
//! with, and to 1 115 MiB with one copy of the positions and ranges.

use super::super::spill::TempDir;
use super::super::store::Store;
use crate::core::geom::Vec3;
use crate::core::range::Range;
use crate::core::{Method, Settings, Status};
use crate::Result;

/// An array of `n` in the file `dir/name`, else anonymous memory.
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

/// [`store`] when `wanted`, else an empty array.
fn store_if<T: super::super::store::Plain>(
    wanted: bool,
    dir: Option<&std::path::Path>,
    name: &str,
    n: usize,
) -> Result<Store<T>> {
    if wanted {
        store(dir, name, n)
    } else {
        Store::anon(0)
    }
}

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
    /// Positions at the start of the current pass (local coordinates),
    /// replaced by the pass's output during its sweep.
    pub positions: Store<Vec3>,
    /// The ranges of the current positions, written by each point's own
    /// region (where its neighbourhood is complete) at the end of a sweep,
    /// read by every region holding the point in the next: step 1 is
    /// computed once per pass, as in memory, not again at the start of
    /// each sweep. Empty without passes, or where every sweep estimates
    /// them.
    pub ranges: Store<[f64; 4]>,
    /// Output normals, when kept.
    pub normals: Store<Vec3>,
    /// Segment labels: for the mean-shift method with at least one pass,
    /// when asked for.
    pub labels: Option<Store<u64>>,
    /// Each point's [`Status`] as its region decided it ([`StatusByte`]):
    /// with a surface test, else empty.
    pub status: Store<u8>,
    /// Each point's sample and taint bits ([`super::part`]), refit bits
    /// ([`refit_bit`]), written by its own region, and whether a region
    /// after its own holds it ([`super::deferred::HELD_BY_LATER`]); with passes
    /// or a bandwidth sample or in a part run, else empty.
    pub flags: Store<u8>,
    pub file_backed: bool,
    /// Where the arrays made later go ([`PointArrays::before_sweep`]).
    dir: Option<std::path::PathBuf>,
    n: usize,
    with_labels: bool,
    with_normals: bool,
}

/// The flag bit of a point whose range sweep `s` (0: the regions stage)
/// refitted to its own side of a thin part, read by sweep `s + 1` for
/// every point it holds while the owners write the next (two bits, as
/// taint's, [`super::part::taint_bit`]).
#[inline]
pub(super) fn refit_bit(s: usize) -> u8 {
    8 << (s & 1)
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
    /// flags with passes or when `flagged`, the normals `with_normals`, the
    /// ranges with passes when `with_ranges` (else each sweep estimates
    /// them, [`super::TempSpace::Small`]).
    pub fn new(
        temp: Option<&TempDir>,
        n: usize,
        settings: &Settings,
        flagged: bool,
        with_normals: bool,
        with_ranges: bool,
    ) -> Result<PointArrays> {
        let dir = temp.map(|t| t.path());
        let iterations = settings.iterations;
        let with_labels = settings.params.method == Method::MeanShift
            && iterations > 0
            && settings.params.segment_labels;
        Ok(PointArrays {
            positions: store(dir, "positions", n)?,
            // Written by the regions stage only without passes, else by the
            // last sweep.
            normals: store_if(iterations == 0 && with_normals, dir, "normals", n)?,
            // Written by the last sweep.
            labels: None,
            ranges: store_if(iterations > 0 && with_ranges, dir, "ranges", n)?,
            status: store_if(settings.surface.is_some(), dir, "status", n)?,
            flags: store_if(iterations > 0 || flagged, dir, "flags", n)?,
            file_backed: dir.is_some(),
            dir: dir.map(|d| d.to_path_buf()),
            n,
            with_labels,
            with_normals,
        })
    }

    /// Before the sweep of pass `pass` (from 0) of `iterations`: the arrays
    /// it writes made. The last sweep writes the normals (and labels).
    pub fn before_sweep(&mut self, pass: usize, iterations: usize) -> Result<()> {
        let dir = self.dir.as_deref();
        if pass + 1 == iterations {
            if self.with_normals && self.normals.len() != self.n {
                self.normals = store(dir, "normals", self.n)?;
            }
            if self.with_labels && self.labels.is_none() {
                self.labels = Some(store(dir, "labels", self.n)?);
            }
        }
        Ok(())
    }

    /// After a sweep: the mapped pages are released.
    pub fn after_sweep(&mut self) {
        self.positions.release(self.file_backed);
        self.ranges.release(self.file_backed);
    }

    /// The outputs, once no sweep is left; the other arrays are dropped.
    pub fn into_results(self) -> Results {
        Results {
            positions: self.positions,
            normals: self.normals,
            labels: self.labels,
            status: self.status,
            flags: self.flags,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::Params;

    fn files(dir: &TempDir) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn arrays_exist_only_while_a_sweep_writes_or_reads_them() {
        let dir = TempDir::new(&std::env::temp_dir()).unwrap();
        let params = Params {
            segment_labels: true,
            ..Params::default()
        };
        let settings = Settings::explicit(params, 8, 3, 0.01);
        let mut a = PointArrays::new(Some(&dir), 100, &settings, false, true, true).unwrap();
        // The regions stage: input positions, first ranges, flags.
        assert_eq!(files(&dir), ["flags", "positions", "ranges"]);
        for pass in 0..3 {
            a.before_sweep(pass, 3).unwrap();
            a.positions.as_mut_slice()[7] = [pass as f64; 3];
            let want: &[&str] = if pass < 2 {
                &["flags", "positions", "ranges"]
            } else {
                &["flags", "labels", "normals", "positions", "ranges"]
            };
            assert_eq!(files(&dir), want, "pass {pass}");
            a.after_sweep();
        }
        let results = a.into_results();
        assert_eq!(results.positions.as_slice()[7], [2.0; 3]);
        assert_eq!(results.normals.len(), 100);
        // What the results do not hold is gone.
        assert_eq!(files(&dir).len(), 4, "{:?}", files(&dir));
    }
}
