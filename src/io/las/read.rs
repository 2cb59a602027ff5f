//! Reading LAS/LAZ: [`PointStream`], a validated file decoded batch by
//! batch (sequentially for LAZ, a decoder panic caught and kept quiet);
//! [`read`], the whole file into a [`LasData`]; the streamed passes of the
//! out-of-core engine ([`for_each_position_batch`],
//! [`for_each_record_batch`], the latter decoding layered LAZ with its
//! chunks in parallel, [`par_layered`]).

use super::coords::record_positions;
use super::data::LasData;
use super::fields::{parse_extra_dims, std_fields};
use super::header::{las_err, open_raw, raw_point_count};
use super::validate::{validate, validate_chunks};
use crate::{Error, Result};
use ::las::LazParallelism;
use ::las::{Builder, Header, PointData, PointDataBuilder, Vlr};
use std::cell::Cell;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Once};

/// A file whose reads end at `limit` (shared, so it can be set once the
/// `las` reader owns the file).
struct Limited {
    inner: File,
    pos: u64,
    limit: Arc<AtomicU64>,
}

impl Read for Limited {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let limit = self.limit.load(Ordering::Relaxed);
        let room = limit.saturating_sub(self.pos);
        let m = (buf.len() as u64).min(room) as usize;
        if m == 0 {
            return Ok(0);
        }
        let k = self.inner.read(&mut buf[..m])?;
        self.pos += k as u64;
        Ok(k)
    }
}

impl Seek for Limited {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.inner.seek(to)?;
        Ok(self.pos)
    }
}

thread_local! {
    static QUIET_PANICS: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f`, catching a panic. The default panic hook would print the
/// message of a caught panic to stderr; a wrapper around the previous hook,
/// installed once, stays silent for panics on a thread inside this function
/// and passes every other panic (other threads, other times) to the
/// previous hook unchanged, so concurrent users are not affected. (A hook
/// set later by the application replaces it: the message is then printed,
/// and the panic still caught.)
fn catch_quietly<T>(f: impl FnOnce() -> T) -> std::thread::Result<T> {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET_PANICS.with(Cell::get) {
                prev(info)
            }
        }));
    });
    let was = QUIET_PANICS.with(|q| q.replace(true));
    let r = std::panic::catch_unwind(AssertUnwindSafe(f));
    QUIET_PANICS.with(|q| q.set(was));
    r
}

/// Points decoded per batch from a LAZ file.
const LAZ_BATCH: u64 = 1 << 16;

/// A validated LAS/LAZ file opened for sequential decoding, pulled batch
/// by batch.
///
/// Corrupt files are an [`Error::Malformed`] (or [`Error::Las`]), never a
/// panic or a huge allocation: [`validate`] checks the header, EVLRs, the
/// laszip VLR, the chunk table and the layered chunks first; LAZ points are
/// decoded sequentially in batches (the parallel decoder allocates by the
/// chunk table's counts, which are not checked; a lying point count
/// allocates only what is decoded), no further than the end of the
/// compressed data, and a panic of the decoder on damaged data is caught.
pub(crate) struct PointStream {
    path: std::path::PathBuf,
    reader: ::las::Reader,
    header: Header,
    n: u64,
    got: u64,
    laz: bool,
    points: PointData,
    batch: u64,
}

impl PointStream {
    /// Opens and validates `path`; decodes nothing yet.
    pub(crate) fn open(path: &Path) -> Result<PointStream> {
        let (mut file, file_len, raw) = open_raw(path)?;
        let laz_end = validate(path, &mut file, file_len, &raw)?;
        // The las crate takes the high bits of the point format as
        // "compressed" and then lets laz read a chunk table; only a
        // validated one may be read.
        if laz_end.is_none() && raw.point_data_record_format & 0xC0 != 0 {
            return Err(Error::malformed(
                path,
                "compressed point data without a valid laszip VLR",
            ));
        }
        file.seek(SeekFrom::Start(0))
            .map_err(|e| Error::io(path, e))?;
        let limit = Arc::new(AtomicU64::new(u64::MAX));
        let src = BufReader::new(Limited {
            inner: file,
            pos: 0,
            limit: Arc::clone(&limit),
        });
        let n = raw_point_count(&raw);
        // Never the parallel LAZ decoder, even if the las crate sees
        // compressed data the validation above did not: it allocates by
        // unchecked chunk-table counts.
        let options = ::las::ReaderOptions::default().with_laz_parallelism(LazParallelism::No);
        let reader = if let Some(end) = laz_end {
            let reader = catch_quietly(|| ::las::Reader::with_options(src, options))
                .map_err(|_| Error::malformed(path, "corrupt LAZ chunk table"))?
                .map_err(las_err(path))?;
            limit.store(end, Ordering::Relaxed);
            reader
        } else {
            catch_quietly(|| ::las::Reader::with_options(src, options))
                .map_err(|_| Error::malformed(path, "corrupt LAS header or VLRs"))?
                .map_err(las_err(path))?
        };
        let header = reader.header().clone();
        if laz_end.is_none() && header.point_format().is_compressed {
            return Err(Error::malformed(
                path,
                "compressed point data without a valid laszip VLR",
            ));
        }
        let header = all_evlrs(path, header, &raw)?;
        let points = PointDataBuilder::new().for_header(&header).build();
        Ok(PointStream {
            path: path.to_path_buf(),
            reader,
            header,
            n,
            got: 0,
            laz: laz_end.is_some(),
            points,
            batch: LAZ_BATCH,
        })
    }

    /// Batches of at most `n` points (at least 1).
    pub(crate) fn with_batch(mut self, n: u64) -> PointStream {
        self.batch = n.max(1);
        self
    }

    /// The header, with every EVLR (the `las` crate reads only the first).
    pub(crate) fn header(&self) -> &Header {
        &self.header
    }

    /// The number of points the header announces.
    pub(crate) fn len(&self) -> u64 {
        self.n
    }

    /// The next batch of (at most [`LAZ_BATCH`], or the batch size set)
    /// points; `None` after the
    /// last. Fewer points than announced is an error.
    pub(crate) fn next_batch(&mut self) -> Result<Option<&PointData>> {
        let (path, n, got) = (&self.path, self.n, self.got);
        if got >= n {
            return Ok(None);
        }
        let corrupt = |detail: String| {
            Error::malformed(
                path,
                format!(
                    "corrupt LAZ data at point {got} of {n} (truncated or damaged chunk){detail}"
                ),
            )
        };
        let want = self.batch.min(n - got);
        let (reader, points) = (&mut self.reader, &mut self.points);
        let k = match catch_quietly(|| reader.fill_points(want, points)) {
            Ok(Ok(k)) => k,
            Ok(Err(e)) if self.laz => return Err(corrupt(format!(": {e}"))),
            Ok(Err(e)) => return Err(las_err(path)(e)),
            Err(e) => {
                let msg = e
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| e.downcast_ref::<String>().cloned());
                return Err(corrupt(msg.map_or(String::new(), |m| format!(": {m}"))));
            }
        };
        if k == 0 {
            return Err(Error::malformed(
                path,
                format!("LAS header announces {n} points, read {got}"),
            ));
        }
        self.got += k;
        Ok(Some(&self.points))
    }
}

/// `header` with every EVLR of the file: the `las` crate reads only the
/// first.
fn all_evlrs(path: &Path, header: Header, raw: &::las::raw::Header) -> Result<Header> {
    let Some(e) = raw.evlr.filter(|e| e.number_of_evlrs > 1) else {
        return Ok(header);
    };
    let mut f = BufReader::new(File::open(path).map_err(|e| Error::io(path, e))?);
    f.seek(SeekFrom::Start(e.start_of_first_evlr))
        .map_err(|e| Error::io(path, e))?;
    let mut evlrs = Vec::new();
    for _ in 0..e.number_of_evlrs {
        let v = ::las::raw::Vlr::read_from(&mut f, true).map_err(las_err(path))?;
        evlrs.push(Vlr::new(v));
    }
    let mut b = Builder::from(header);
    b.evlrs = evlrs;
    b.into_header().map_err(las_err(path))
}

/// Decodes a LAS/LAZ file in batches, handing each batch of points to
/// `batch`; returns the header (every EVLR) and the number of points.
fn stream_points(
    path: &Path,
    batch: &mut dyn FnMut(&PointData) -> Result<()>,
) -> Result<(Header, u64)> {
    let mut s = PointStream::open(path)?;
    while let Some(pts) = s.next_batch()? {
        batch(pts)?;
    }
    Ok((s.header, s.n))
}

/// The number of points a LAS/LAZ file's header announces, after the same
/// validation as [`read`].
pub fn point_count(path: &Path) -> Result<u64> {
    let (mut file, file_len, raw) = open_raw(path)?;
    validate(path, &mut file, file_len, &raw)?;
    Ok(raw_point_count(&raw))
}

/// Streams the positions of a LAS/LAZ file in batches, validated as
/// [`read`] validates them (for the out-of-core engine, which never holds
/// the whole file). Returns the number of points.
pub fn for_each_position_batch(
    path: &Path,
    f: &mut dyn FnMut(&[[f64; 3]]) -> Result<()>,
) -> Result<u64> {
    let mut buf: Vec<[f64; 3]> = Vec::new();
    let (_, n) = stream_points(path, &mut |pts| {
        buf.clear();
        buf.extend(
            pts.x()
                .zip(pts.y())
                .zip(pts.z())
                .map(|((x, y), z)| [x, y, z]),
        );
        f(&buf)
    })?;
    Ok(n)
}

/// Receives a batch of positions and the raw records they come from.
pub(crate) type RecordSink<'a> = dyn FnMut(&[[f64; 3]], &[u8]) -> Result<()> + 'a;

/// Streams the positions and the raw point records of a LAS/LAZ file in
/// batches, validated as [`read`] validates them (the out-of-core engine
/// caches both of a LAZ file, so that it is decoded once). Returns the
/// number of points and the header.
///
/// Layered LAZ is decoded with its chunks in parallel ([`par_layered`]);
/// where that does not apply, or from the first chunk it fails on, the
/// sequential decoder of [`read`] takes over (giving its errors).
pub(crate) fn for_each_record_batch(path: &Path, f: &mut RecordSink<'_>) -> Result<(u64, Header)> {
    let skip = match par_layered(path, f)? {
        Par::Done(n, h) => return Ok((n, h)),
        Par::Fallback { done } => done,
    };
    let mut buf: Vec<[f64; 3]> = Vec::new();
    let mut seen = 0u64;
    let (h, n) = stream_points(path, &mut |pts| {
        // Points the parallel decoder already handed over.
        let k = pts.len() as u64;
        let from = skip.saturating_sub(seen).min(k) as usize;
        seen += k;
        if from == pts.len() {
            return Ok(());
        }
        let rec = pts.record_len();
        buf.clear();
        buf.extend(
            pts.x()
                .zip(pts.y())
                .zip(pts.z())
                .map(|((x, y), z)| [x, y, z])
                .skip(from),
        );
        f(&buf, &pts.raw_bytes()[from * rec..])
    })?;
    Ok((n, h))
}

/// What [`par_layered`] did (made once per file: its size does not matter).
#[allow(clippy::large_enum_variant)]
enum Par {
    /// Every point decoded and handed over.
    Done(u64, Header),
    /// Not applicable, or a chunk failed: the first `done` points were
    /// handed over, the rest is the sequential decoder's.
    Fallback { done: u64 },
}

/// Decompressed bytes of layered LAZ decoded in parallel at a time.
const PAR_GROUP_BYTES: u64 = 64 << 20;

/// Decodes a layered LAZ file (point formats 6–10, the LAS 1.4 ones) with
/// its chunks in parallel, handing the records to `f` in point order.
/// The chunks are the ones [`validate_chunks`] walked (offset, size and
/// point count from each chunk's own header), so nothing the `laz` crate
/// would allocate comes from the unchecked chunk table; each chunk holds at
/// most the VLR's chunk size and the counts must add up to the header's.
/// `Ok(None)` when that does not hold, the file is not layered LAZ, or a
/// chunk fails to decode (a panic of the decoder is caught): the caller
/// then decodes sequentially, which gives [`read`]'s error.
fn par_layered(path: &Path, f: &mut RecordSink<'_>) -> Result<Par> {
    const NONE: Par = Par::Fallback { done: 0 };
    let stream = PointStream::open(path)?;
    let header = stream.header().clone();
    drop(stream);
    if !header.point_format().is_compressed || header.point_format().to_u8().map_or(true, |f| f < 6)
    {
        return Ok(NONE);
    }
    let Ok(vlr) = header.laz_vlr() else {
        return Ok(NONE);
    };
    let (mut file, file_len, raw) = open_raw(path)?;
    let mut chunks = Vec::new();
    validate_chunks(path, &mut file, file_len, &raw, Some(&mut chunks))?;
    let n = raw_point_count(&raw);
    let len = header.point_format().len() as u64;
    let chunk_size = u64::from(vlr.chunk_size());
    let total: u64 = chunks.iter().map(|c| c.2).sum();
    if total != n
        || vlr.uses_variable_size_chunks()
        || chunk_size.saturating_mul(len) > PAR_GROUP_BYTES
        || chunks.iter().any(|c| c.2 > chunk_size || c.2 == 0)
    {
        return Ok(NONE);
    }
    // SAFETY: a read-only map of an input we do not write.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    let _ = map.advise(memmap2::Advice::Sequential);
    let group = (PAR_GROUP_BYTES / (chunk_size * len)).max(1) as usize;
    let mut out: Vec<u8> = Vec::new();
    let mut positions = Vec::new();
    let mut done = 0u64;
    for g in chunks.chunks(group) {
        let points: u64 = g.iter().map(|c| c.2).sum();
        out.resize((points * len) as usize, 0);
        let mut parts: Vec<&mut [u8]> = Vec::with_capacity(g.len());
        let mut rest = &mut out[..];
        for c in g {
            let (a, b) = rest.split_at_mut((c.2 * len) as usize);
            parts.push(a);
            rest = b;
        }
        use rayon::prelude::*;
        let ok = parts.into_par_iter().zip(g.par_iter()).all(|(dst, c)| {
            let src = &map[c.0 as usize..(c.0 + c.1) as usize];
            let entry = ::laz::laszip::ChunkTableEntry {
                point_count: c.2,
                byte_count: c.1,
            };
            // One chunk per call: decoded on this worker, whose panics
            // `catch_quietly` keeps quiet.
            matches!(
                catch_quietly(|| ::laz::par_decompress(src, dst, &vlr, &[entry])),
                Ok(Ok(()))
            )
        });
        if !ok {
            return Ok(Par::Fallback { done });
        }
        record_positions(&header, &out, &mut positions);
        f(&positions, &out)?;
        done += points;
        let (from, to) = (
            g[0].0 as usize,
            (g[g.len() - 1].0 + g[g.len() - 1].1) as usize,
        );
        let a = from / 4096 * 4096;
        // SAFETY: a read-only file map: dropped pages are read again if touched.
        let _ =
            unsafe { map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, a, to - a) };
    }
    Ok(Par::Done(n, header))
}

/// Reads a LAS/LAZ file whole.
pub(crate) fn read(path: &Path) -> Result<(Vec<[f64; 3]>, LasData)> {
    let mut bytes: Vec<u8> = Vec::new();
    let (header, n) = stream_points(path, &mut |pts| {
        bytes.extend_from_slice(pts.raw_bytes());
        Ok(())
    })?;
    let points = PointDataBuilder::new()
        .with_format(*header.point_format())
        .with_transforms(*header.transforms())
        .build_from_bytes(bytes)
        .map_err(las_err(path))?;
    if points.len() as u64 != n {
        return Err(Error::malformed(
            path,
            format!("LAS header announces {n} points, read {}", points.len()),
        ));
    }
    let positions: Vec<[f64; 3]> = points
        .x()
        .zip(points.y())
        .zip(points.z())
        .map(|((x, y), z)| [x, y, z])
        .collect();
    let format_id = header.point_format().to_u8().map_err(las_err(path))?;
    let data = LasData {
        std: std_fields(format_id),
        dims: parse_extra_dims(&header),
        header,
        points,
        legacy: super::header::LegacyCounts::of(path)?,
    };
    Ok((positions, data))
}

#[cfg(test)]
mod tests {
    use super::super::write::write_same;
    use super::*;
    use crate::io::interface::NewFields;
    use ::las::point::Format as PointFormat;

    /// A LAZ file of `n` points in point format `format` (1: point-wise
    /// chunks, 6/7: layered chunks), 50000 points per chunk.
    fn write_laz(path: &Path, format: u8, n: usize) {
        let mut b = Builder::from((1, 4));
        b.point_format = PointFormat::new(format).unwrap();
        b.point_format.is_compressed = true;
        let header = b.into_header().unwrap();
        let mut w = ::las::Writer::from_path(path, header).unwrap();
        for i in 0..n {
            let rgb = matches!(format, 2 | 3 | 5 | 7 | 8 | 10);
            let gps = !matches!(format, 0 | 2);
            w.write_point(::las::Point {
                x: (i % 1000) as f64 * 0.01,
                y: (i / 1000) as f64 * 0.01,
                z: ((i * 7919) % 100) as f64 * 0.01,
                intensity: (i % 500) as u16,
                gps_time: gps.then_some(i as f64 * 0.5),
                nir: matches!(format, 8 | 10).then_some(i as u16),
                color: rgb.then(|| ::las::Color::new(i as u16, 7, 9)),
                ..Default::default()
            })
            .unwrap();
        }
        w.close().unwrap();
    }

    fn assert_clean_error(r: Result<(Vec<[f64; 3]>, LasData)>, path: &Path, at: u64) {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        match r {
            Err(e @ (Error::Malformed { .. } | Error::Io { .. } | Error::Las { .. })) => {
                assert!(e.to_string().contains(&name), "cut at {at}: {e}")
            }
            Err(e) => panic!("cut at {at}: unexpected error {e:?}"),
            Ok((p, _)) => panic!("cut at {at}: read {} points of a truncated file", p.len()),
        }
    }

    /// Valid LAZ files of every size around the chunk boundaries read whole
    /// (decoding stops at the chunk table without losing a point).
    #[test]
    fn laz_at_chunk_boundaries_reads() {
        let dir = tempfile::tempdir().unwrap();
        for format in [0u8, 1, 3, 6, 7, 8] {
            for n in [0usize, 1, 2, 49_999, 50_000, 50_001, 100_000] {
                let path = dir.path().join(format!("f{format}-{n}.laz"));
                write_laz(&path, format, n);
                let (pos, _) = read(&path).unwrap();
                assert_eq!(pos.len(), n, "format {format}");
                if n > 0 {
                    let i = n - 1;
                    let want = [
                        (i % 1000) as f64 * 0.01,
                        (i / 1000) as f64 * 0.01,
                        ((i * 7919) % 100) as f64 * 0.01,
                    ];
                    for a in 0..3 {
                        assert!((pos[i][a] - want[a]).abs() < 1e-6, "format {format}, n {n}");
                    }
                }
            }
        }
    }

    /// The out-of-core cache's decode (layered LAZ: chunks in parallel)
    /// gives `read`'s records and positions; elsewhere, and on damaged
    /// chunks, the sequential decoder and its errors.
    #[test]
    fn parallel_layered_decode_equals_read() {
        let dir = tempfile::tempdir().unwrap();
        for (format, n) in [(6u8, 120_000usize), (7, 50_000), (6, 1), (1, 70_000)] {
            let path = dir.path().join(format!("p{format}-{n}.laz"));
            write_laz(&path, format, n);
            let (pos, data) = read(&path).unwrap();
            let (mut p, mut r) = (Vec::new(), Vec::new());
            let (m, _) = for_each_record_batch(&path, &mut |a, b| {
                p.extend_from_slice(a);
                r.extend_from_slice(b);
                Ok(())
            })
            .unwrap();
            assert_eq!(m as usize, n);
            assert_eq!(p, pos, "format {format}");
            assert!(r == data.points.raw_bytes(), "format {format}");
            let used = matches!(
                par_layered(&path, &mut |_, _| Ok(())).unwrap(),
                Par::Done(..)
            );
            assert_eq!(used, format >= 6, "format {format}");
        }
        let full = dir.path().join("d6.laz");
        write_laz(&full, 6, 120_000);
        let bytes = std::fs::read(&full).unwrap();
        let bad = dir.path().join("bad6.laz");
        let mut seed = 0x1234_5678_9abc_def1u64;
        let mut failed = 0;
        for _ in 0..40 {
            let mut b = bytes.clone();
            for _ in 0..3 {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                let i = 2000 + (seed % (b.len() as u64 - 3000)) as usize;
                b[i] = (seed >> 32) as u8;
            }
            std::fs::write(&bad, &b).unwrap();
            let want = read(&bad).map(|(p, _)| p).map_err(|e| e.to_string());
            let mut p = Vec::new();
            let got = for_each_record_batch(&bad, &mut |a, _| {
                p.extend_from_slice(a);
                Ok(())
            })
            .map(|_| p)
            .map_err(|e| e.to_string());
            failed += usize::from(want.is_err());
            assert_eq!(got, want);
        }
        assert!(failed > 0, "no damaged file was an error");
    }

    /// LAS and LAZ files with a damaged header or VLRs (bytes overwritten
    /// in the first 400) are read or an error naming the file, never a
    /// panic.
    #[test]
    fn damaged_header_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        for (format, ext) in [(1u8, "laz"), (6, "laz"), (1, "las"), (7, "las")] {
            let full = dir.path().join(format!("full{format}.laz"));
            write_laz(&full, format, 1000);
            let mut bytes = std::fs::read(&full).unwrap();
            if ext == "las" {
                let (pos, data) = read(&full).unwrap();
                let out = dir.path().join(format!("full{format}.las"));
                let file = File::create(&out).unwrap();
                let nf = NewFields {
                    overrides: Vec::new(),
                    appended: Vec::new(),
                };
                write_same(file, &out, &data, &pos, &nf, false).unwrap();
                bytes = std::fs::read(&out).unwrap();
            }
            let bad = dir.path().join(format!("bad{format}.{ext}"));
            let name = bad.file_name().unwrap().to_string_lossy().into_owned();
            let mut seed = 0x2545_f491_4f6c_dd1du64;
            for _ in 0..400 {
                let mut b = bytes.clone();
                for _ in 0..2 {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    let i = (seed % 400) as usize;
                    b[i] = (seed >> 32) as u8;
                }
                std::fs::write(&bad, &b).unwrap();
                if let Err(e) = read(&bad) {
                    assert!(e.to_string().contains(&name), "{e}");
                }
            }
        }
    }

    /// A LAZ file cut anywhere (header, VLRs, chunk table offset, inside a
    /// chunk, inside the chunk table) is an error naming the file, never a
    /// panic or a partial read.
    #[test]
    fn truncated_laz_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        for format in [1u8, 6, 7] {
            let full = dir.path().join(format!("full{format}.laz"));
            write_laz(&full, format, 120_000);
            let (pos, _) = read(&full).unwrap();
            assert_eq!(pos.len(), 120_000);
            let bytes = std::fs::read(&full).unwrap();
            let len = bytes.len() as u64;
            let raw = ::las::raw::Header::read_from(&bytes[..]).unwrap();
            let data = u64::from(raw.offset_to_point_data);
            let mut cuts: Vec<u64> = vec![0, 10, 100, 226, data - 1, data, data + 4, data + 8];
            cuts.extend([
                data + 9,
                data + 40,
                data + 200,
                len - 200,
                len - 9,
                len - 8,
                len - 1,
            ]);
            cuts.extend((1..40).map(|k| len * k / 40));
            let cut = dir.path().join(format!("cut{format}.laz"));
            for at in cuts {
                std::fs::write(&cut, &bytes[..at as usize]).unwrap();
                assert_clean_error(read(&cut), &cut, at);
            }
        }
    }

    /// Damaged LAZ data (bytes overwritten anywhere) is read or an error
    /// naming the file, never a panic (most of these make the decoder
    /// panic: the panic is caught, and not printed).
    #[test]
    fn damaged_laz_never_panics() {
        let dir = tempfile::tempdir().unwrap();
        for format in [1u8, 6] {
            let full = dir.path().join(format!("full{format}.laz"));
            write_laz(&full, format, 60_000);
            let bytes = std::fs::read(&full).unwrap();
            let bad = dir.path().join(format!("bad{format}.laz"));
            let mut seed = 0x9e37_79b9_7f4a_7c15u64;
            for _ in 0..200 {
                let mut b = bytes.clone();
                for _ in 0..3 {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    let i = (seed % b.len() as u64) as usize;
                    b[i] = (seed >> 32) as u8;
                }
                std::fs::write(&bad, &b).unwrap();
                if let Err(e) = read(&bad) {
                    let name = bad.file_name().unwrap().to_string_lossy().into_owned();
                    assert!(e.to_string().contains(&name), "{e}");
                }
            }
        }
    }
}
