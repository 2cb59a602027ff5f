//! Files in, file out, through the tiled engine: the CLI's out-of-core path.
//!
//! - Uncompressed LAS in: memory-mapped ([`super::las::LasMap`]); LAS out
//!   without new fields: the input copied and patched in place.
//! - LAZ in: streamed with the `las` crate once, its positions cached in a
//!   file-backed array in the temp directory for the later passes.
//! - Anything else (PLY, XYZ in; LAZ, PLY, XYZ out; new fields): through
//!   [`crate::io::read`] / [`crate::io::write`], which hold the whole set in
//!   memory — not yet bounded by the budget.

use super::engine::{self, Options, Outcome};
use super::las::{write_patched, LasMap};
use super::source::{PointSource, Slice};
use super::store::Store;
use crate::core::geom::{self, Vec3};
use crate::core::Params;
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

/// A LAZ file streamed once; its positions kept in a file-backed array.
struct Cached {
    store: Store<Vec3>,
}

impl Cached {
    fn laz(path: &Path, dir: &Path) -> Result<Cached> {
        // The header is read (and checked) by the streaming reader; the
        // count sizes the store.
        let n = crate::io::las::point_count(path)? as usize;
        let mut store = Store::<Vec3>::file(&dir.join("input-positions"), n)?;
        let out = store.as_mut_slice();
        let mut at = 0usize;
        crate::io::las::for_each_position_batch(path, &mut |batch| {
            let end = (at + batch.len()).min(n);
            out[at..end].copy_from_slice(&batch[..end - at]);
            at += batch.len();
            Ok(())
        })?;
        store.release(true);
        Ok(Cached { store })
    }
}

impl PointSource for Cached {
    fn len(&self) -> u64 {
        self.store.len() as u64
    }
    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        Slice(self.store.as_slice()).for_each_chunk(f)?;
        self.store.release(true);
        Ok(())
    }
}

/// Runs the tiled engine from file to file; prints a summary unless quiet
/// and writes the report JSON when asked.
pub fn denoise_file(job: &FileJob<'_>) -> Result<()> {
    let start = Instant::now();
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
    let progress = super::progress::Bars::new(job.quiet);
    // Source: mapped LAS, cached LAZ, or the set in memory.
    let mut set = None;
    let map = match in_format {
        Format::Las => Some(LasMap::open(job.input)?),
        _ => None,
    };
    // The temp dir of a cached LAZ lives as long as the run.
    let cache_dir = match in_format {
        Format::Laz => Some(super::spill::TempDir::new(
            options.spill_dir.as_deref().unwrap_or(Path::new(".")),
        )?),
        _ => None,
    };
    let cached = match (&cache_dir, in_format) {
        (Some(d), Format::Laz) => Some(Cached::laz(job.input, d.path())?),
        _ => None,
    };
    let read_seconds = start.elapsed().as_secs_f64();
    let outcome: Outcome = if let Some(m) = &map {
        engine::run(m, &job.params, &options, &progress)?
    } else if let Some(c) = &cached {
        engine::run(c, &job.params, &options, &progress)?
    } else {
        let s = io::read(job.input)?;
        let o = engine::run(&Slice(s.positions()), &job.params, &options, &progress)?;
        set = Some(s);
        o
    };
    if job.write_segment && outcome.labels.is_none() {
        return Err(Error::InvalidParameter {
            name: "write-segment",
            what: "needs --method meanshift and at least one pass (the other methods make no segments)"
                .into(),
        });
    }

    let t = Instant::now();
    let positions = outcome.positions.as_slice();
    let patched = map.is_some() && out_format == Format::Las && !extras_wanted;
    if patched {
        write_patched(map.as_ref().expect("checked"), job.output, positions)?;
    } else {
        if set.is_none() {
            set = Some(io::read(job.input)?);
        }
        let set = set.as_ref().expect("read above");
        let displacement: Option<Vec<f64>> = job.write_displacement.then(|| {
            set.positions()
                .iter()
                .zip(positions)
                .map(|(a, b)| geom::norm(geom::sub(*b, *a)))
                .collect()
        });
        let extras = ExtraFields {
            segment: if job.write_segment {
                outcome.labels.as_ref().map(|l| l.as_slice())
            } else {
                None
            },
            normal: job.write_normal.then(|| outcome.normals.as_slice()),
            displacement: displacement.as_deref(),
        };
        io::write(job.output, set, positions, &extras)?;
    }
    let write_seconds = t.elapsed().as_secs_f64();
    let (anon, file, hwm) = engine::rss();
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
            "output_written_by": if patched { "mmap patch" } else { "io::write (in memory)" },
            "seconds_read": read_seconds,
            "seconds_write": write_seconds,
            "seconds_wall": wall,
            "threads": rayon::current_num_threads(),
            "memory_budget_bytes": options.memory,
            "settings": s,
            "ooc": r,
        });
        let text = serde_json::to_string_pretty(&json).map_err(|e| Error::io(path, e.into()))?;
        std::fs::write(path, text).map_err(|e| Error::io(path, e))?;
    }
    drop(outcome);
    drop(cached);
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
