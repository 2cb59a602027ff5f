//! [`PlyMap`]: a binary PLY file memory-mapped, its body checked once and
//! then decoded chunk by chunk (the out-of-core scan; the streamed writer
//! walks it too).

use super::binary::{body_layout, decode_vertices};
use super::header::{parse_header, Encoding, PlyData, VCol};
use crate::io::interface::IndexedPositionSink;
use crate::{Error, Result};
use std::fs::File;
use std::path::Path;

/// A binary PLY file, memory-mapped: positions are decoded straight from
/// the vertex records (fixed-stride records by offset, without decoding
/// the other properties), chunk by chunk, by the code [`super::read`]
/// decodes with. Pages behind the cursor are released
/// (`madvise(DONTNEED)`): they belong to the page cache, and a scan of a
/// large file should not leave all of it mapped into the process.
pub(crate) struct PlyMap {
    path: std::path::PathBuf,
    pub(super) map: memmap2::Mmap,
    pub(super) data: PlyData,
    /// Byte range of each element's body.
    pub(super) ranges: Vec<(usize, usize)>,
}

/// Bytes of records processed between releases of mapped pages.
pub(super) const RELEASE_BYTES: usize = 64 << 20;

impl PlyMap {
    /// Maps `path` if it is a binary PLY (`None` for ASCII), checking the
    /// header and the body's layout as [`super::read`] does.
    pub(crate) fn open(path: &Path) -> Result<Option<PlyMap>> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: a read-only map of a file we do not write; a concurrent
        // truncation by another process would be the user's doing.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        let _ = map.advise(memmap2::Advice::Sequential);
        let (data, body) = parse_header(path, &map)?;
        if data.encoding == Encoding::Ascii {
            return Ok(None);
        }
        let ranges = body_layout(path, &map, body, &data)?;
        let m = PlyMap {
            path: path.to_path_buf(),
            map,
            data,
            ranges,
        };
        m.release(0, m.map.len());
        Ok(Some(m))
    }

    /// Number of vertices.
    pub(crate) fn len(&self) -> usize {
        self.data.elements[self.data.vertex].count
    }

    /// Drops the pages of bytes `from..to` from the map.
    pub(super) fn release(&self, from: usize, to: usize) {
        let a = from / 4096 * 4096;
        if to > a {
            // SAFETY: a read-only file map: dropped pages are read again
            // from the file if touched.
            let _ = unsafe {
                self.map.unchecked_advise_range(
                    memmap2::UncheckedAdvice::DontNeed,
                    a,
                    to.min(self.map.len()) - a,
                )
            };
        }
    }

    /// Decodes the `m` vertices whose records start at byte `at`: their
    /// positions into `positions`, and when `cols` is given every other
    /// property into it (as [`super::read`] decodes them). Returns the
    /// byte after the last record.
    pub(super) fn decode(
        &self,
        at: usize,
        m: usize,
        positions: &mut Vec<[f64; 3]>,
        cols: Option<&mut Vec<VCol>>,
    ) -> Result<usize> {
        decode_vertices(&self.path, &self.map, &self.data, at, m, positions, cols)
    }

    /// Calls `f(start, positions)` for consecutive chunks of `chunk`
    /// vertices, in order.
    pub(crate) fn for_each_position_chunk(
        &self,
        chunk: usize,
        f: &mut IndexedPositionSink<'_>,
    ) -> Result<()> {
        let n = self.len();
        let (mut at, end) = self.ranges[self.data.vertex];
        let mut released = at;
        let mut buf = Vec::with_capacity(chunk);
        let mut start = 0;
        while start < n {
            let m = chunk.min(n - start);
            at = self.decode(at, m, &mut buf, None)?;
            f(start as u64, &buf)?;
            start += m;
            if at - released >= RELEASE_BYTES {
                self.release(released, at);
                released = at;
            }
        }
        self.release(released, end);
        Ok(())
    }

    /// Calls `f(start, values)` with the scalar vertex property `prop` (an
    /// index into the vertex properties) for consecutive chunks of `chunk`
    /// vertices, in order.
    pub(crate) fn for_each_property_chunk(
        &self,
        prop: usize,
        chunk: usize,
        f: &mut dyn FnMut(u64, &[f64]) -> Result<()>,
    ) -> Result<()> {
        let n = self.len();
        let (mut at, end) = self.ranges[self.data.vertex];
        let mut released = at;
        let mut positions = Vec::with_capacity(chunk);
        let mut cols = Vec::new();
        let mut start = 0;
        while start < n {
            let m = chunk.min(n - start);
            at = self.decode(at, m, &mut positions, Some(&mut cols))?;
            if let Some(VCol::Scalar(c)) = cols.get(prop) {
                f(start as u64, &c.view().to_f64_vec())?;
            }
            start += m;
            if at - released >= RELEASE_BYTES {
                self.release(released, at);
                released = at;
            }
        }
        self.release(released, end);
        Ok(())
    }
}
