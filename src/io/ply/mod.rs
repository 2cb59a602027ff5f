//! PLY (Stanford polygon file format) reading and writing, hand-written.
//!
//! Supported: `ascii`, `binary_little_endian` and `binary_big_endian`; any
//! number of elements; scalar types `char`/`int8`, `uchar`/`uint8`,
//! `short`/`int16`, `ushort`/`uint16`, `int`/`int32`, `uint`/`uint32`,
//! `float`/`float32`, `double`/`float64`, and the `int64`/`uint64`
//! extension; list properties anywhere.
//!
//! The `vertex` element must have scalar `x`, `y`, `z` of type `float` or
//! `double`. Every other vertex property is decoded into a typed column
//! ([`crate::io::PointSet::scalar`] reads scalar ones by name); other
//! elements are kept as raw bytes (binary) or normalised token lines (ascii)
//! and written back unchanged. Comments and `obj_info` lines are kept in
//! order.
//!
//! Binary vertex data with only scalar properties is decoded column by
//! column over fixed strides, in parallel, from the file mapped into
//! memory (read, when it cannot be mapped).
//!
//! One concern a file: [`header`] (the header's parse and [`PlyData`]),
//! [`ascii`] (the one ASCII body walker and its sinks, and ASCII vertex
//! formatting), [`binary`] (binary bodies: layout, decode, encode),
//! [`map`] ([`PlyMap`], a mapped binary file), [`props`] (the vertex
//! properties of an output), [`write`] (same-format, cross-format and
//! streamed writers). [`read`] is here: the header, then the body by its
//! encoding.

mod ascii;
mod binary;
mod header;
mod map;
mod props;
mod write;

pub(crate) use ascii::positions as ascii_positions;
pub(crate) use header::PlyData;
pub(crate) use map::PlyMap;
pub(crate) use write::{write_cross, write_same, write_streamed};

use crate::{Error, Result};
use header::{parse_header, Encoding};
use std::fs::File;
use std::path::Path;

/// Reads a PLY file.
pub(crate) fn read(path: &Path) -> Result<(Vec<[f64; 3]>, PlyData)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    // Mapped rather than read into a buffer: no copy and no fresh pages for
    // the whole file (5 of the 12 ms the read of a 7 MB cloud took). What
    // cannot be mapped (a pipe) is read.
    // SAFETY: a read-only map of a file we do not write; a concurrent
    // truncation by another process would be the user's doing.
    let map = unsafe { memmap2::Mmap::map(&file) };
    let mut owned = Vec::new();
    let bytes: &[u8] = match &map {
        Ok(m) => {
            let _ = m.advise(memmap2::Advice::Sequential);
            m
        }
        Err(_) => {
            // From the file already open: a pipe opened again would wait
            // for a writer that has gone.
            std::io::Read::read_to_end(&mut &file, &mut owned).map_err(|e| Error::io(path, e))?;
            &owned
        }
    };
    let (mut data, body) = parse_header(path, bytes)?;
    let positions = match data.encoding {
        Encoding::Ascii => {
            let header_lines = bytes[..body].iter().filter(|&&b| b == b'\n').count();
            ascii::read_body(path, &bytes[body..], header_lines, &mut data)?
        }
        Encoding::BinaryLe | Encoding::BinaryBe => binary::read_body(path, bytes, body, &mut data)?,
    };
    Ok((positions, data))
}

/// The names a class property goes by in PLY files (written from LAS by
/// PDAL and CloudCompare, or by hand), in the order they are looked for.
pub(crate) const CLASS_PROPERTIES: [&str; 4] = [
    "classification",
    "Classification",
    "class",
    "scalar_Classification",
];

/// Streams the first of the scalar vertex properties `names` the file has,
/// in chunks of `chunk` vertices: `f(start, values)`, from the mapped body
/// (binary) or the one ASCII walker. `Ok(None)` when it has none of them;
/// else the property's name.
pub(crate) fn for_each_property_chunk(
    path: &Path,
    names: &[&str],
    chunk: usize,
    f: &mut dyn FnMut(u64, &[f64]) -> Result<()>,
) -> Result<Option<String>> {
    let (data, _, _) = header::read_header(path)?;
    let Some((prop, name)) = names.iter().find_map(|n| {
        data.vprops()
            .iter()
            .position(|p| p.name == *n)
            .map(|i| (i, n))
    }) else {
        return Ok(None);
    };
    if !matches!(data.vcols.get(prop), Some(header::VCol::Scalar(_))) {
        return Ok(None);
    }
    match PlyMap::open(path)? {
        Some(map) => map.for_each_property_chunk(prop, chunk, f)?,
        None => ascii::property(path, prop, chunk, f)?,
    }
    Ok(Some(name.to_string()))
}

/// The vertex count the header declares (the body is not read).
pub(crate) fn vertex_count(path: &Path) -> Result<u64> {
    let (data, _, _) = header::read_header(path)?;
    Ok(data.elements[data.vertex].count as u64)
}
