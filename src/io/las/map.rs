//! Uncompressed LAS, memory-mapped: X, Y, Z read straight from the records
//! (an `i32` each at offsets 0, 4, 8, times scale plus offset — the same
//! arithmetic as the `las` crate, so the positions are the ones
//! [`crate::io::read`] gives), and the output written as a copy of the input
//! with X, Y, Z and the header bounds patched in place, so every other byte
//! — attributes, VLRs, EVLRs, padding — is the input's.
//!
//! Pages of the maps are released (`madvise(DONTNEED)`) behind the cursor:
//! they are the page cache's, and a scan of a 10 GB file should not leave
//! 10 GB of it mapped into the process.
//!
//! The tiled engine's input and output for uncompressed LAS
//! (`crate::ooc::las` makes [`LasMap`] a point source).

use super::coords::{positions_of, to_raw};
use super::header::open_raw;
use crate::io::interface::IndexedPositionSink;
use crate::{Error, Result};
use ::las::{Transform, Vector};
use memmap2::{Advice, Mmap, MmapMut, UncheckedAdvice};
use rayon::prelude::*;
use std::fs::OpenOptions;
use std::path::{Path, PathBuf};

/// Byte offset of the header's max X, min X, max Y, min Y, max Z, min Z.
const BOUNDS_AT: usize = 179;

/// Bytes of records processed between releases of mapped pages.
const RELEASE_BYTES: usize = 64 << 20;

/// An uncompressed LAS file, mapped.
pub struct LasMap {
    path: PathBuf,
    map: Mmap,
    offset: usize,
    record_len: usize,
    /// Point data record format (0–10).
    format: u8,
    n: u64,
    transforms: Vector<Transform>,
}

impl LasMap {
    /// Maps `path`; LAZ is [`Error::Unsupported`] here (it is streamed).
    pub fn open(path: &Path) -> Result<LasMap> {
        let (file, len, raw) = open_raw(path)?;
        if raw.point_data_record_format & 0xC0 != 0 {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                what: "compressed (LAZ) point data cannot be memory-mapped".into(),
            });
        }
        let n = match &raw.large_file {
            Some(l) if l.number_of_point_records > 0 => l.number_of_point_records,
            _ => u64::from(raw.number_of_point_records),
        };
        let record_len = usize::from(raw.point_data_record_length);
        if record_len < 12 {
            return Err(Error::malformed(
                path,
                format!("LAS point record length {record_len} is shorter than X, Y, Z"),
            ));
        }
        let offset = raw.offset_to_point_data as usize;
        let need = (offset as u64).saturating_add(n.saturating_mul(record_len as u64));
        if need > len {
            return Err(Error::malformed(
                path,
                format!(
                    "LAS file truncated: the header announces {n} points ({need} bytes) but the \
                     file has {len} bytes"
                ),
            ));
        }
        // SAFETY: read-only map of a file we do not write; a concurrent
        // truncation by another process would be the user's doing.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        let _ = map.advise(Advice::Sequential);
        Ok(LasMap {
            path: path.to_path_buf(),
            map,
            offset,
            record_len,
            format: raw.point_data_record_format & 0x3F,
            n,
            transforms: Vector {
                x: Transform {
                    scale: raw.x_scale_factor,
                    offset: raw.x_offset,
                },
                y: Transform {
                    scale: raw.y_scale_factor,
                    offset: raw.y_offset,
                },
                z: Transform {
                    scale: raw.z_scale_factor,
                    offset: raw.z_offset,
                },
            },
        })
    }

    /// The file mapped.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The number of points the header announces.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// Whether the file has no points.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    fn release(&self, from: usize, to: usize) {
        let page = 4096;
        let a = from / page * page;
        if to > a {
            // SAFETY: a read-only file map: dropped pages are read again
            // from the file if touched.
            let _ = unsafe {
                self.map
                    .unchecked_advise_range(UncheckedAdvice::DontNeed, a, to - a)
            };
        }
    }
}

impl LasMap {
    /// Calls `f(start, records)` for consecutive chunks of `chunk` records,
    /// in order, releasing the mapped pages behind.
    fn for_each_record_chunk(
        &self,
        chunk: usize,
        f: &mut dyn FnMut(u64, &[u8]) -> Result<()>,
    ) -> Result<()> {
        let mut released = self.offset;
        let mut start = 0u64;
        while start < self.n {
            let m = (chunk as u64).min(self.n - start) as usize;
            let from = self.offset + start as usize * self.record_len;
            let to = from + m * self.record_len;
            f(start, &self.map[from..to])?;
            start += m as u64;
            if to - released >= RELEASE_BYTES {
                self.release(released, to);
                released = to;
            }
        }
        self.release(released, self.map.len());
        Ok(())
    }

    /// Calls `f(start, positions)` for consecutive chunks of `chunk`
    /// points, in order.
    pub fn for_each_position_chunk(
        &self,
        chunk: usize,
        f: &mut IndexedPositionSink<'_>,
    ) -> Result<()> {
        let mut buf = Vec::with_capacity(chunk);
        self.for_each_record_chunk(chunk, &mut |start, bytes| {
            positions_of(bytes, self.record_len, &self.transforms, &mut buf);
            f(start, &buf)
        })
    }

    /// Calls `f(start, classes)` for consecutive chunks of `chunk` points:
    /// what the selection rules read ([`crate::io::PointClass`]).
    pub fn for_each_class_chunk(
        &self,
        chunk: usize,
        f: &mut dyn FnMut(u64, &[crate::io::PointClass]) -> Result<()>,
    ) -> Result<()> {
        let mut buf = Vec::with_capacity(chunk);
        self.for_each_record_chunk(chunk, &mut |start, bytes| {
            super::classes::record_classes(self.format, self.record_len, bytes, &mut buf);
            f(start, &buf)
        })
    }
}

/// Removes a temp file unless disarmed.
/// (The registration keeps the path in the Ctrl-C handler's list while alive.)
struct Remove(
    Option<PathBuf>,
    #[allow(dead_code)] crate::cleanup::Registered,
);
impl Drop for Remove {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Writes `output` as a copy of the mapped input with X, Y, Z replaced by
/// `positions` (by point index) and the header bounds recomputed. Written
/// to a temp name in the output's directory and renamed when complete.
pub fn write_patched(
    input: &LasMap,
    output: &Path,
    positions: &[[f64; 3]],
    classification: Option<&[u8]>,
) -> Result<()> {
    if classification.is_some_and(|c| c.len() as u64 != input.n) {
        return Err(Error::InvalidParameter {
            name: "classification",
            what: format!(
                "classes for {} of {} points",
                classification.map_or(0, <[u8]>::len),
                input.n
            ),
        });
    }
    let format = input.format;
    if let Some(c) = classification.and_then(|c| c.iter().find(|&&c| format < 6 && c > 31)) {
        return Err(Error::Unsupported {
            path: output.to_path_buf(),
            what: format!("class {c} does not fit point format {format} (classes 0-31); choose a class below 32"),
        });
    }
    if positions.len() as u64 != input.n {
        return Err(Error::InvalidParameter {
            name: "positions",
            what: format!("{} positions for {} points", positions.len(), input.n),
        });
    }
    let dir = output
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output.las".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let guard = Remove(Some(tmp.clone()), crate::cleanup::register(tmp.clone()));
    std::fs::copy(&input.path, &tmp).map_err(|e| Error::io(&tmp, e))?;
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&tmp)
        .map_err(|e| Error::io(&tmp, e))?;
    // SAFETY: a fresh private copy that only we write.
    let mut map = unsafe { MmapMut::map_mut(&file) }.map_err(|e| Error::io(&tmp, e))?;
    let t = [input.transforms.x, input.transforms.y, input.transforms.z];
    let (scale, add, rl) = (t.map(|t| t.scale), t.map(|t| t.offset), input.record_len);
    let group = (RELEASE_BYTES / rl).max(4096);
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut start = 0usize;
    let n = positions.len();
    while start < n {
        let m = group.min(n - start);
        let from = input.offset + start * rl;
        let records = &mut map[from..from + m * rl];
        let pts = &positions[start..start + m];
        let (glo, ghi) = records
            .par_chunks_mut(rl * 4096)
            .zip(pts.par_chunks(4096))
            .enumerate()
            .map(|(c, (recs, ps))| -> Result<([f64; 3], [f64; 3])> {
                let mut lo = [f64::INFINITY; 3];
                let mut hi = [f64::NEG_INFINITY; 3];
                for (j, (rec, p)) in recs.chunks_exact_mut(rl).zip(ps).enumerate() {
                    if let Some(cl) = classification {
                        super::classes::set_record_class(format, rec, cl[start + c * 4096 + j]);
                    }
                    for a in 0..3 {
                        let r = to_raw(p[a], &t[a]).ok_or_else(|| Error::Unsupported {
                            path: output.to_path_buf(),
                            what: format!(
                                "point {}: {} = {} cannot be represented with the header's scale \
                                 {} and offset {} (the scaled value does not fit in a 32-bit \
                                 integer); write to another format",
                                start + c * 4096 + j,
                                ["x", "y", "z"][a],
                                p[a],
                                scale[a],
                                add[a]
                            ),
                        })?;
                        rec[4 * a..4 * a + 4].copy_from_slice(&r.to_le_bytes());
                        let w = t[a].direct(r);
                        lo[a] = lo[a].min(w);
                        hi[a] = hi[a].max(w);
                    }
                }
                Ok((lo, hi))
            })
            .try_reduce(
                || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
                |a, b| {
                    Ok((
                        [0, 1, 2].map(|i| a.0[i].min(b.0[i])),
                        [0, 1, 2].map(|i| a.1[i].max(b.1[i])),
                    ))
                },
            )?;
        for a in 0..3 {
            lo[a] = lo[a].min(glo[a]);
            hi[a] = hi[a].max(ghi[a]);
        }
        map.flush_async_range(from, m * rl)
            .map_err(|e| Error::io(&tmp, e))?;
        // SAFETY: a shared file map: the dirty pages stay in the page cache
        // and go to the file; only this process's mapping of them goes.
        let a = from / 4096 * 4096;
        let _ =
            unsafe { map.unchecked_advise_range(UncheckedAdvice::DontNeed, a, from + m * rl - a) };
        start += m;
    }
    if n > 0 {
        // As the `las` crate writes them (`Bounds::adapt`): snapped outwards
        // to the grid of the scale, so the file matches the in-memory path's.
        let snap = |v: f64, a: usize, up: bool| {
            let q = (v - add[a]) / scale[a];
            let q = if up { q.ceil() } else { q.floor() };
            scale[a] * f64::from(q.clamp(i32::MIN as f64, i32::MAX as f64) as i32) + add[a]
        };
        let b = [
            snap(hi[0], 0, true),
            snap(lo[0], 0, false),
            snap(hi[1], 1, true),
            snap(lo[1], 1, false),
            snap(hi[2], 2, true),
            snap(lo[2], 2, false),
        ];
        for (i, v) in b.iter().enumerate() {
            let at = BOUNDS_AT + 8 * i;
            map[at..at + 8].copy_from_slice(&v.to_le_bytes());
        }
    }
    map.flush().map_err(|e| Error::io(&tmp, e))?;
    drop(map);
    file.sync_all().map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, output).map_err(|e| Error::io(output, e))?;
    let mut guard = guard;
    guard.0 = None;
    Ok(())
}
