//! Files in, file out, through the tiled engine: the CLI's out-of-core path.
//!
//! Input, read without holding the set in memory:
//! - uncompressed LAS: memory-mapped ([`super::las::LasMap`]);
//! - binary PLY (either byte order, `float` or `double` coordinates, any
//!   other properties): memory-mapped ([`PlyMap`]), positions decoded from
//!   the records by offset;
//! - LAZ, ASCII PLY, XYZ: decoded once (by the same parsers and checks as
//!   [`crate::io::read`]); the positions written to a file in the temp
//!   directory and mapped for the engine's passes; for LAZ the decoded raw
//!   records too, so the output pass does not decode the file again.
//!
//! Mapped pages are released with `madvise(DONTNEED)` behind the cursor
//! and after every pass: they are page cache, not the program's memory.
//!
//! Output, in point order, to a temp name renamed when complete:
//! - LAS → LAS without new fields: the input copied and X, Y, Z patched;
//! - LAS/LAZ → LAS/LAZ, PLY → PLY, XYZ → XYZ (new fields included): one
//!   streaming pass over the input ([`crate::io::stream`]), a chunk at a
//!   time, the bytes the in-memory writer would write;
//! - cross-format (PLY → LAS, LAZ → XYZ, ...): [`crate::io::read`] and
//!   [`crate::io::write`], which hold the whole set in memory — not yet
//!   bounded by the budget.

use super::engine::{self, Options, Outcome};
use super::las::{write_patched, LasMap};
use super::source::{PointSource, Slice, CHUNK};
use crate::core::geom::{self, Vec3};
use crate::core::Params;
use crate::io::stream::{self, LasRecords, StreamFields};
use crate::io::{self, ExtraFields, Format};
use crate::{Error, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to do.
pub struct FileJob<'a> {
    pub input: &'a Path,
    pub output: &'a Path,
    pub params: Params,
    /// Memory budget, forced tile size; `spill_dir` None = next to the output.
    pub options: Options,
    pub quiet: bool,
    pub report: Option<&'a Path>,
    pub write_segment: bool,
    pub write_normal: bool,
    pub write_displacement: bool,
}

/// A rough count of the points in a file, without reading it: the LAS
/// header's count, else the file size over the smallest record (12 bytes
/// for binary PLY float xyz, 6 for text "0 0 0\n").
pub fn point_count_guess(path: &Path) -> Result<u64> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    Ok(match Format::from_path(path)? {
        Format::Las | Format::Laz => {
            let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
            let raw =
                ::las::raw::Header::read_from(std::io::BufReader::new(f)).map_err(|source| {
                    Error::Las {
                        path: path.to_path_buf(),
                        source,
                    }
                })?;
            match raw.large_file {
                Some(l) if l.number_of_point_records > 0 => l.number_of_point_records,
                _ => u64::from(raw.number_of_point_records),
            }
        }
        Format::Ply => len / 12,
        Format::Xyz => len / 6,
    })
}

/// Whether the in-memory path would exceed `memory` on this input. Its
/// peak is about `200 + 12 k` bytes per point (measured: 460 MB for 1 M
/// LAS points at k = 24), k = 32 when automatic.
pub fn needs_tiling(path: &Path, memory: u64, k: Option<usize>) -> Result<bool> {
    let n = point_count_guess(path)?;
    let per_point = 200 + 12 * k.unwrap_or(32) as u64;
    Ok(n.saturating_mul(per_point) > memory)
}

/// A binary PLY file, memory-mapped, as a [`PointSource`]: positions
/// decoded straight from the vertex records, the mapped pages released
/// behind the cursor ([`crate::io::ply::PlyMap`]).
pub struct PlyMap(crate::io::ply::PlyMap);

impl PlyMap {
    /// Maps `path` if it is a binary PLY; `None` for an ASCII one (which is
    /// streamed instead). Header and body layout errors are
    /// [`crate::io::read`]'s.
    pub fn open(path: &Path) -> Result<Option<PlyMap>> {
        Ok(crate::io::ply::PlyMap::open(path)?.map(PlyMap))
    }
}

impl PointSource for PlyMap {
    fn len(&self) -> u64 {
        self.0.len() as u64
    }

    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        self.0.for_each_position_chunk(CHUNK, f)
    }
}

/// Positions written once, in point order, to a file in the temp
/// directory (ordinary writes: a full disk is an error, not a fault on a
/// mapped page), then mapped read-only.
struct Positions {
    map: Option<memmap2::Mmap>,
    len: usize,
}

impl Positions {
    /// Writes what `fill` hands to its sink to `path`.
    fn write(
        path: &Path,
        fill: impl FnOnce(&mut dyn FnMut(&[Vec3]) -> Result<()>) -> Result<()>,
    ) -> Result<Positions> {
        use std::io::Write;
        // Readable too: it is mapped when complete.
        let f = super::spill::create_temp_file(path)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        let mut len = 0usize;
        let mut bytes = Vec::with_capacity(24 * CHUNK);
        fill(&mut |batch| {
            bytes.clear();
            for p in batch {
                for c in p {
                    bytes.extend_from_slice(&c.to_ne_bytes());
                }
            }
            len += batch.len();
            w.write_all(&bytes).map_err(|e| Error::io(path, e))
        })?;
        let f = w
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))?;
        let map = if len == 0 {
            None
        } else {
            // SAFETY: our own file in our private temp directory, complete
            // and no longer written.
            Some(unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(path, e))?)
        };
        let p = Positions { map, len };
        p.release();
        Ok(p)
    }

    fn as_slice(&self) -> &[Vec3] {
        match &self.map {
            // SAFETY: the file holds `len` positions as native-endian f64
            // triples (written above); the map is page aligned.
            Some(m) => unsafe { std::slice::from_raw_parts(m.as_ptr() as *const Vec3, self.len) },
            None => &[],
        }
    }

    /// Drops our mapping of the pages (they stay in the page cache).
    fn release(&self) {
        if let Some(m) = &self.map {
            // SAFETY: a read-only file map: dropped pages are read again
            // from the file if touched.
            let _ = unsafe { m.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
        }
    }
}

/// A LAZ input decoded once: its raw point records written to a file in
/// the temp directory and mapped; the engine's passes read the positions
/// from the records (the `las` crate's arithmetic, as for a LAS input) and
/// the output pass reads the records, so the file is decoded once.
struct CachedLaz {
    path: PathBuf,
    map: Option<memmap2::Mmap>,
    header: ::las::Header,
    n: u64,
    record_len: usize,
}

impl CachedLaz {
    fn decode(input: &Path, dir: &Path) -> Result<CachedLaz> {
        let path = dir.join("input-records");
        let f = super::spill::create_temp_file(&path)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        let (n, header) = stream::cache_las_records(input, &mut w, &path)?;
        let f = w
            .into_inner()
            .map_err(|e| Error::io(&path, e.into_error()))?;
        let record_len = header.point_format().len() as usize;
        let map = if n == 0 {
            None
        } else {
            // SAFETY: our own file in our private temp directory, complete
            // and no longer written.
            Some(unsafe { memmap2::Mmap::map(&f) }.map_err(|e| Error::io(&path, e))?)
        };
        if map.as_ref().map_or(0, |m| m.len()) as u64 != n * record_len as u64 {
            return Err(Error::malformed(
                input,
                format!("LAS header announces {n} points of {record_len} bytes; decoded a different amount"),
            ));
        }
        let c = CachedLaz {
            path,
            map,
            header,
            n,
            record_len,
        };
        c.release(0, usize::MAX);
        Ok(c)
    }

    fn release(&self, from: usize, to: usize) {
        if let Some(m) = &self.map {
            let a = from / 4096 * 4096;
            let to = to.min(m.len());
            if to > a {
                // SAFETY: a read-only file map: dropped pages are read
                // again from the file if touched.
                let _ = unsafe {
                    m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, a, to - a)
                };
            }
        }
    }
}

impl PointSource for CachedLaz {
    fn len(&self) -> u64 {
        self.n
    }
    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        let Some(m) = &self.map else { return Ok(()) };
        let step = CHUNK * self.record_len;
        let mut buf = Vec::with_capacity(CHUNK);
        let mut released = 0;
        for (c, recs) in m.chunks(step).enumerate() {
            stream::record_positions(&self.header, recs, &mut buf);
            f((c * CHUNK) as u64, &buf)?;
            let to = c * step + recs.len();
            if to - released >= 64 << 20 {
                self.release(released, to);
                released = to;
            }
        }
        self.release(released, usize::MAX);
        Ok(())
    }
}

/// An ASCII PLY or XYZ input parsed once (by the parser and checks of
/// [`crate::io::read`]); its positions kept in a file in the temp
/// directory for the engine's passes.
struct CachedText(Positions);

impl CachedText {
    fn parse(input: &Path, dir: &Path) -> Result<CachedText> {
        Ok(CachedText(Positions::write(
            &dir.join("input-positions"),
            |sink| stream::text_positions(input, &mut |_, batch| sink(batch)).map(|_| ()),
        )?))
    }
}

impl PointSource for CachedText {
    fn len(&self) -> u64 {
        self.0.len as u64
    }
    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        Slice(self.0.as_slice()).for_each_chunk(f)?;
        self.0.release();
        Ok(())
    }
}

/// Samples resident memory every 20 ms on a thread while alive: the
/// engine measures at its stage ends, and the read and write stages here
/// have peaks of their own.
struct Sampler {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<(u64, u64)>>,
}

impl Sampler {
    fn start() -> Sampler {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("rss-sampler".into())
            .spawn(move || {
                let (mut anon, mut file) = (0u64, 0u64);
                loop {
                    let (a, f, _) = engine::rss();
                    anon = anon.max(a);
                    file = file.max(f);
                    if flag.load(std::sync::atomic::Ordering::Relaxed) {
                        return (anon, file);
                    }
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
            })
            .ok();
        Sampler { stop, thread }
    }

    /// Peak (anonymous, file-backed) resident bytes seen so far.
    fn finish(mut self) -> (u64, u64) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or((0, 0))
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Runs the tiled engine from file to file; prints a summary unless quiet
/// and writes the report JSON when asked.
pub fn denoise_file(job: &FileJob<'_>, progress: &dyn crate::progress::Progress) -> Result<()> {
    let start = Instant::now();
    let sampler = Sampler::start();
    let in_format = Format::from_path(job.input)?;
    let out_format = Format::from_path(job.output)?;
    let mut options = job.options.clone();
    if options.spill_dir.is_none() {
        let dir = job
            .output
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        options.spill_dir = Some(dir);
    }
    let extras_wanted = job.write_segment || job.write_normal || job.write_displacement;
    // Source: mapped LAS or binary PLY; LAZ, ASCII PLY and XYZ streamed
    // once into a cache.
    let map = match in_format {
        Format::Las => Some(LasMap::open(job.input)?),
        _ => None,
    };
    let mut ply_map = match in_format {
        Format::Ply => PlyMap::open(job.input)?,
        _ => None,
    };
    let cache_dir = if map.is_none() && ply_map.is_none() {
        Some(super::spill::TempDir::new(
            options.spill_dir.as_deref().unwrap_or(Path::new(".")),
        )?)
    } else {
        None
    };
    let laz = match (&cache_dir, in_format) {
        (Some(d), Format::Laz) => Some(CachedLaz::decode(job.input, d.path())?),
        _ => None,
    };
    let text = match (&cache_dir, in_format) {
        (Some(d), Format::Ply | Format::Xyz) => Some(CachedText::parse(job.input, d.path())?),
        _ => None,
    };
    let cache_bytes = cache_dir.as_ref().map_or(0, |d| d.disk_usage());
    let read_seconds = start.elapsed().as_secs_f64();
    let source: &dyn PointSource = match (&map, &ply_map, &laz, &text) {
        (Some(m), _, _, _) => m,
        (_, Some(p), _, _) => p,
        (_, _, Some(c), _) => c,
        (_, _, _, Some(c)) => c,
        _ => unreachable!("one source per input format"),
    };
    let outcome: Outcome = engine::run(source, &job.params, &options, progress)?;
    if job.write_segment && outcome.labels.is_none() {
        return Err(Error::InvalidParameter {
            name: "write-segment",
            what: "needs --method meanshift and at least one pass (the other methods make no segments)"
                .into(),
        });
    }

    let t = Instant::now();
    let positions = outcome.positions.as_slice();
    let segment = if job.write_segment {
        outcome.labels.as_ref().map(|l| l.as_slice())
    } else {
        None
    };
    let normal = job.write_normal.then(|| outcome.normals.as_slice());
    let written_by;
    let patch = map
        .as_ref()
        .filter(|_| out_format == Format::Las && !extras_wanted);
    if let Some(m) = patch {
        written_by = "mmap patch";
        write_patched(m, job.output, positions)?;
    } else if stream::streams(in_format, out_format) {
        written_by = "streamed";
        // The mapped input's pages are not needed by the output pass.
        drop(ply_map.take());
        let fields = StreamFields {
            segment,
            normal,
            displacement: job.write_displacement,
        };
        let records = match &laz {
            Some(c) => LasRecords::Cached(&c.path),
            None => LasRecords::Decode,
        };
        stream::write_streamed(job.input, job.output, positions, &fields, records)?;
    } else {
        // Cross-format: the in-memory writer (see the module docs).
        written_by = "io::write (in memory)";
        let set = io::read(job.input)?;
        let displacement: Option<Vec<f64>> = job.write_displacement.then(|| {
            set.positions()
                .iter()
                .zip(positions)
                .map(|(a, b)| geom::norm(geom::sub(*b, *a)))
                .collect()
        });
        let extras = ExtraFields {
            segment,
            normal,
            displacement: displacement.as_deref(),
        };
        io::write(job.output, &set, positions, &extras)?;
    }
    let write_seconds = t.elapsed().as_secs_f64();
    let (anon, file, hwm) = engine::rss();
    let (sampled_anon, sampled_file) = sampler.finish();
    let (anon, file) = (anon.max(sampled_anon), file.max(sampled_file));
    let r = &outcome.report;
    let s = &outcome.settings;
    let wall = start.elapsed().as_secs_f64();
    if !job.quiet {
        let mb = |b: u64| b as f64 / (1 << 20) as f64;
        eprintln!(
            "msdenoise: {} points (out of core), method {:?}, k = {}, {} pass(es); {} tiles, {} regions, \
             halo overhead {:.1} %, {} points re-processed in {} fallback regions",
            r.points,
            s.params.method,
            s.k,
            s.iterations,
            r.tiles,
            r.regions,
            100.0 * r.halo_overhead,
            r.reprocessed_points,
            r.fallback_regions
        );
        eprintln!(
            "msdenoise: time: read {:.2} s, scan {:.2} s, bin {:.2} s, noise {:.2} s, regions {:.2} s, \
             passes {:?} s, labels {:.2} s, write {:.2} s; total {:.2} s ({:.0} points/s)",
            read_seconds,
            r.seconds_scan,
            r.seconds_bin,
            r.seconds_noise,
            r.seconds_regions,
            r.seconds_sweeps.iter().map(|x| (x * 100.0).round() / 100.0).collect::<Vec<_>>(),
            r.seconds_labels,
            write_seconds,
            wall,
            r.points as f64 / wall.max(1e-9)
        );
        eprintln!(
            "msdenoise: memory: peak RSS anon {:.0} MiB, file {:.0} MiB (VmHWM {:.0} MiB); temp disk peak {:.0} MiB",
            mb(r.peak_rss_anon_bytes.max(anon)),
            mb(r.peak_rss_file_bytes.max(file)),
            mb(r.vm_hwm_bytes.max(hwm)),
            mb(r.temp_bytes_peak)
        );
    }
    if let Some(path) = job.report {
        let json = serde_json::json!({
            "input": job.input,
            "output": job.output,
            "engine": "out-of-core",
            "output_written_by": written_by,
            "input_cache_bytes": cache_bytes,
            "seconds_read": read_seconds,
            "seconds_write": write_seconds,
            "seconds_wall": wall,
            "peak_rss_anon_bytes": r.peak_rss_anon_bytes.max(anon),
            "peak_rss_file_bytes": r.peak_rss_file_bytes.max(file),
            "threads": rayon::current_num_threads(),
            "memory_budget_bytes": options.memory,
            "settings": s,
            "ooc": r,
        });
        let text = serde_json::to_string_pretty(&json).map_err(|e| Error::io(path, e.into()))?;
        std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
    }
    drop(outcome);
    drop(laz);
    drop(text);
    drop(cache_dir);
    Ok(())
}

/// Parses a size such as `1G`, `512M`, `64k` or `1000000` (bytes; binary
/// multiples, optional `iB`/`B`).
pub fn parse_size(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let lower = t.to_ascii_lowercase();
    let body = lower
        .strip_suffix("ib")
        .or_else(|| lower.strip_suffix('b'))
        .unwrap_or(&lower);
    let (num, mult) = match body.chars().last() {
        Some('k') => (&body[..body.len() - 1], 1u64 << 10),
        Some('m') => (&body[..body.len() - 1], 1 << 20),
        Some('g') => (&body[..body.len() - 1], 1 << 30),
        Some('t') => (&body[..body.len() - 1], 1 << 40),
        _ => (body, 1),
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a size (examples: 1G, 512M, 100000000)"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s:?}: the size must be positive"));
    }
    Ok((v * mult as f64) as u64)
}
