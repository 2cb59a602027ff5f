//! The input as the tiled engine reads it, without holding the set in
//! memory:
//! - uncompressed LAS: memory-mapped ([`LasMap`]);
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

use crate::core::geom::Vec3;
use crate::io::stream;
use crate::io::Format;
use crate::ooc::las::LasMap;
use crate::ooc::source::{PointSource, Slice, CHUNK};
use crate::ooc::spill::{self, TempDir};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// An input file opened for the tiled engine.
pub enum FileSource {
    /// Uncompressed LAS, mapped.
    Las(LasMap),
    /// Binary PLY, mapped.
    Ply(PlyMap),
    /// LAZ decoded once into the temp directory `dir`.
    Laz { laz: Box<CachedLaz>, dir: TempDir },
    /// ASCII PLY or XYZ parsed once into the temp directory `dir`.
    Text { text: CachedText, dir: TempDir },
}

impl FileSource {
    /// Opens `path`; LAZ and text inputs are decoded into a temp directory
    /// made inside `tmp` (the current directory when `None`).
    pub fn open(path: &Path, tmp: Option<&Path>) -> Result<FileSource> {
        let cache_dir = || TempDir::new(tmp.unwrap_or(Path::new(".")));
        Ok(match Format::from_path(path)? {
            Format::Las => FileSource::Las(LasMap::open(path)?),
            Format::Laz => {
                let dir = cache_dir()?;
                let laz = Box::new(CachedLaz::decode(path, dir.path())?);
                FileSource::Laz { laz, dir }
            }
            Format::Ply => match PlyMap::open(path)? {
                Some(map) => FileSource::Ply(map),
                None => {
                    let dir = cache_dir()?;
                    let text = CachedText::parse(path, dir.path())?;
                    FileSource::Text { text, dir }
                }
            },
            Format::Xyz => {
                let dir = cache_dir()?;
                let text = CachedText::parse(path, dir.path())?;
                FileSource::Text { text, dir }
            }
        })
    }

    /// The positions, as the engine reads them.
    pub fn points(&self) -> &dyn PointSource {
        match self {
            FileSource::Las(m) => m,
            FileSource::Ply(p) => p,
            FileSource::Laz { laz, .. } => laz.as_ref(),
            FileSource::Text { text, .. } => text,
        }
    }

    /// Streams the class fields of every point, in order: `f(start,
    /// classes)`. `Ok(false)` when the input has none (XYZ, or a PLY
    /// without a class property): the same rule as [`crate::io::classes_of`].
    pub fn for_each_class_chunk(
        &self,
        path: &Path,
        f: &mut dyn FnMut(u64, &[crate::io::PointClass]) -> Result<()>,
    ) -> Result<bool> {
        match self {
            FileSource::Las(map) => map.for_each_class_chunk(CHUNK, f).map(|()| true),
            FileSource::Laz { laz, .. } => laz.for_each_class_chunk(f).map(|()| true),
            FileSource::Ply(_) => crate::io::for_each_ply_class_chunk(path, f),
            FileSource::Text { .. } => match Format::from_path(path)? {
                Format::Ply => crate::io::for_each_ply_class_chunk(path, f),
                _ => Ok(false),
            },
        }
    }

    /// Bytes the decoded input takes in the temp directory.
    pub fn cache_bytes(&self) -> u64 {
        match self {
            FileSource::Laz { dir, .. } | FileSource::Text { dir, .. } => dir.disk_usage(),
            _ => 0,
        }
    }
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
pub struct Positions {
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
        let f = spill::create_temp_file(path)?;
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
pub struct CachedLaz {
    /// The decoded records' file.
    pub path: PathBuf,
    map: Option<memmap2::Mmap>,
    header: ::las::Header,
    n: u64,
    record_len: usize,
}

impl CachedLaz {
    fn decode(input: &Path, dir: &Path) -> Result<CachedLaz> {
        let path = dir.join("input-records");
        let f = spill::create_temp_file(&path)?;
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

impl CachedLaz {
    /// The class fields of the decoded records, in chunks.
    fn for_each_class_chunk(
        &self,
        f: &mut dyn FnMut(u64, &[crate::io::PointClass]) -> Result<()>,
    ) -> Result<()> {
        let Some(m) = &self.map else { return Ok(()) };
        let format = self.header.point_format().to_u8().unwrap_or(0);
        let step = CHUNK * self.record_len;
        let mut buf = Vec::with_capacity(CHUNK);
        for (c, recs) in m.chunks(step).enumerate() {
            crate::io::las::record_classes(format, self.record_len, recs, &mut buf);
            f((c * CHUNK) as u64, &buf)?;
        }
        self.release(0, usize::MAX);
        Ok(())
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
pub struct CachedText(Positions);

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
