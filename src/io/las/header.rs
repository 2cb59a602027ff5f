//! The file under the raw header: opening a LAS/LAZ file with its raw
//! header ([`open_raw`]), reads at an offset that name what a cut-off file
//! lacks ([`read_at`]), little-endian fields of raw bytes, the point count,
//! and the `las` crate's errors as [`Error::Las`].

use crate::{Error, Result};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

pub(super) fn las_err(path: &Path) -> impl Fn(::las::Error) -> Error + '_ {
    move |source| Error::Las {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads `buf.len()` bytes at `off`; a read past the end of the file is an
/// [`Error::Malformed`] naming `what`.
pub(super) fn read_at(
    path: &Path,
    file: &mut File,
    off: u64,
    buf: &mut [u8],
    what: &str,
) -> Result<()> {
    file.seek(SeekFrom::Start(off))
        .map_err(|e| Error::io(path, e))?;
    file.read_exact(buf).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            Error::malformed(
                path,
                format!(
                    "{what} at offset {off} ({} bytes) is cut off by the end of the file",
                    buf.len()
                ),
            )
        } else {
            Error::io(path, e)
        }
    })
}

pub(super) fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}

pub(super) fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

pub(super) fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

/// The point count of a raw header (the LAS 1.4 field when the legacy one
/// is 0, as the `las` crate does).
pub(super) fn raw_point_count(raw: &::las::raw::Header) -> u64 {
    let legacy = u64::from(raw.number_of_point_records);
    match raw.large_file {
        Some(lf) if legacy == 0 => lf.number_of_point_records,
        _ => legacy,
    }
}

/// Opens `path` and reads its raw header: the file (positioned somewhere
/// after the header), its length, the header.
/// The legacy point counts of a LAS header (the total and by return, bytes
/// 107–130): what a same-format output keeps, whatever the `las` crate
/// would compute (it fills them for point formats 6–10 too, where a
/// LAS 1.4 writer may leave them zero), so that every writer gives the
/// input's header but for the bounds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct LegacyCounts {
    pub total: u32,
    pub by_return: [u32; 5],
}

impl LegacyCounts {
    /// Byte offset of the fields in every LAS version's header.
    const AT: u64 = 107;

    /// The counts in `path`'s header.
    pub(crate) fn of(path: &Path) -> Result<LegacyCounts> {
        let (_, _, raw) = open_raw(path)?;
        Ok(LegacyCounts {
            total: raw.number_of_point_records,
            by_return: raw.number_of_points_by_return,
        })
    }

    /// Writes the counts into the header of the written file `file`.
    pub(crate) fn write_into(&self, file: &File, path: &Path) -> Result<()> {
        use std::os::unix::fs::FileExt;
        let mut b = Vec::with_capacity(24);
        b.extend_from_slice(&self.total.to_le_bytes());
        for c in self.by_return {
            b.extend_from_slice(&c.to_le_bytes());
        }
        file.write_all_at(&b, Self::AT)
            .map_err(|e| Error::io(path, e))
    }
}

pub(super) fn open_raw(path: &Path) -> Result<(File, u64, ::las::raw::Header)> {
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let raw = ::las::raw::Header::read_from(BufReader::new(&mut file)).map_err(las_err(path))?;
    Ok((file, file_len, raw))
}
