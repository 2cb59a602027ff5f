//! What the `las` and `laz` crates trust, checked before they see a file
//! ([`validate`]): the point data against the file length, every EVLR, and
//! for LAZ the laszip VLR's items, the chunk size, the chunk table and, for
//! layered LAZ, every chunk's layer sizes ([`validate_chunks`] also lists
//! those chunks, for the parallel decoder).

use super::header::{raw_point_count, read_at, u16_at, u32_at, u64_at};
use crate::{Error, Result};
use std::fs::File;
use std::path::Path;

const LASZIP_USER: &[u8] = b"laszip encoded";

const LASZIP_RECORD: u16 = 22204;

/// The largest decompressed fixed-size LAZ chunk accepted when the chunk
/// size exceeds the point count.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Checks what the `las` and `laz` crates trust before they allocate or
/// index by it: the point data against the file length, every EVLR, and for
/// LAZ the laszip VLR, the chunk table and (layered formats 6–10) the layer
/// sizes of every chunk. Returns, for LAZ, the offset where the compressed
/// point data ends (the chunk table): decoding is not allowed to read past
/// it.
pub(super) fn validate(
    path: &Path,
    file: &mut File,
    file_len: u64,
    raw: &::las::raw::Header,
) -> Result<Option<u64>> {
    validate_chunks(path, file, file_len, raw, None)
}

/// [`validate`], also listing the chunks of a layered LAZ file (formats
/// 6–10) in `chunks`: (offset, bytes, points) of each, as walked.
pub(super) fn validate_chunks(
    path: &Path,
    file: &mut File,
    file_len: u64,
    raw: &::las::raw::Header,
    mut chunks_out: Option<&mut Vec<(u64, u64, u64)>>,
) -> Result<Option<u64>> {
    let bad = |what: String| Error::malformed(path, what);
    let n = raw_point_count(raw);
    let rec_len = u64::from(raw.point_data_record_length);
    let off = u64::from(raw.offset_to_point_data);
    let compressed = raw.point_data_record_format & 0x80 != 0;
    let Some(end) = n.checked_mul(rec_len).and_then(|b| b.checked_add(off)) else {
        return Err(bad(format!(
            "header promises {n} points of {rec_len} bytes at offset {off}: more bytes than a \
             file can hold"
        )));
    };
    if off > file_len {
        return Err(bad(format!(
            "the point data offset {off} is beyond the end of the file ({file_len} bytes)"
        )));
    }
    if !compressed && end > file_len {
        return Err(bad(format!(
            "header promises {n} points of {rec_len} bytes at offset {off}, but the file has only \
             {file_len} bytes"
        )));
    }
    // EVLRs: the `las` crate allocates the announced length of each.
    if let Some(e) = raw.evlr {
        let mut pos = e.start_of_first_evlr;
        for i in 0..e.number_of_evlrs.max(1) {
            if pos.checked_add(60).is_none_or(|h| h > file_len) {
                return Err(bad(format!(
                    "EVLR {i} starts at offset {pos}, beyond the end of the file ({file_len} bytes)"
                )));
            }
            let mut h = [0u8; 60];
            read_at(path, file, pos, &mut h, &format!("EVLR {i} header"))?;
            let len = u64_at(&h, 20);
            match pos.checked_add(60).and_then(|p| p.checked_add(len)) {
                Some(e) if e <= file_len => pos = e,
                _ => {
                    return Err(bad(format!(
                        "EVLR {i} at offset {pos} announces {len} bytes of data, but the file has \
                         only {file_len} bytes"
                    )))
                }
            }
        }
    }
    if !compressed {
        return Ok(None);
    }
    // The laszip VLR.
    let mut pos = u64::from(raw.header_size);
    let mut laszip = None;
    for i in 0..raw.number_of_variable_length_records {
        if pos.checked_add(54).is_none_or(|h| h > file_len) {
            return Err(bad(format!(
                "VLR {i} starts at offset {pos}, beyond the end of the file ({file_len} bytes)"
            )));
        }
        let mut h = [0u8; 54];
        read_at(path, file, pos, &mut h, &format!("VLR {i} header"))?;
        let len = u64::from(u16_at(&h, 20));
        let user_end = h[2..18].iter().position(|&b| b == 0).unwrap_or(16);
        if &h[2..2 + user_end] == LASZIP_USER && u16_at(&h, 18) == LASZIP_RECORD {
            let mut d = vec![0u8; len as usize];
            read_at(path, file, pos + 54, &mut d, "the laszip VLR")?;
            laszip = Some(d);
        }
        pos += 54 + len;
    }
    // Without it the `las` crate reports the missing VLR.
    let Some(v) = laszip else { return Ok(None) };
    if v.len() < 34 {
        return Err(bad(format!(
            "the laszip VLR has {} bytes, fewer than the 34 it needs",
            v.len()
        )));
    }
    let compressor = u16_at(&v, 0);
    let chunk_size = u32_at(&v, 12);
    let num_items = usize::from(u16_at(&v, 32));
    if v.len() < 34 + 6 * num_items {
        return Err(bad(format!(
            "the laszip VLR lists {num_items} items but has room for {}",
            (v.len() - 34) / 6
        )));
    }
    if num_items == 0 {
        return Err(bad("the laszip VLR lists no point items".to_string()));
    }
    let layered = compressor == 3;
    let mut items_size = 0u64;
    let mut layers = 0u64;
    for i in 0..num_items {
        let (ty, size) = (u16_at(&v, 34 + 6 * i), u16_at(&v, 36 + 6 * i));
        // (fixed size, layer count in layered chunks)
        let (fixed, n_layers) = match ty {
            0 | 14 => (None, u64::from(size)),
            6 => (Some(20), 0),
            7 => (Some(8), 0),
            8 => (Some(6), 0),
            9 => (Some(29), 0),
            10 => (Some(30), 9),
            11 => (Some(6), 1),
            12 => (Some(8), 2),
            13 => (Some(29), 1),
            _ => return Err(bad(format!("laszip VLR item {i}: unknown item type {ty}"))),
        };
        if size == 0 || fixed.is_some_and(|f| f != size) {
            return Err(bad(format!(
                "laszip VLR item {i} (type {ty}) has an invalid size of {size} bytes"
            )));
        }
        if layered != (ty >= 10) {
            return Err(bad(format!(
                "laszip VLR item {i} (type {ty}) does not fit the compressor ({compressor})"
            )));
        }
        items_size += u64::from(size);
        layers += n_layers;
    }
    if items_size != rec_len {
        return Err(bad(format!(
            "the laszip VLR items describe {items_size}-byte points, but the header's point \
             records are {rec_len} bytes"
        )));
    }
    match compressor {
        // Point-wise LAZ has no chunks in LASzip, but the laz crate reads a
        // chunk table for every compressor: check it the same way.
        1..=3 => {}
        c => return Err(bad(format!("unsupported LAZ compressor {c}"))),
    }
    if chunk_size == 0 {
        return Err(bad(
            "the laszip VLR has a chunk size of 0 points".to_string()
        ));
    }
    let variable = chunk_size == u32::MAX;
    // A chunk size beyond the file's points and a gigabyte of decompressed
    // data is no writer's: decoders (the parallel one) allocate a chunk.
    let chunk_bytes = u64::from(chunk_size) * items_size;
    if !variable && u64::from(chunk_size) > n && chunk_bytes > MAX_CHUNK_BYTES {
        return Err(bad(format!(
            "implausible LAZ chunk size of {chunk_size} points ({chunk_bytes} bytes decompressed) \
             for a file of {n} points"
        )));
    }
    // The chunk table: its offset is the first 8 bytes of the point data
    // (or, if that was not written, the last 8 bytes of the file).
    let mut b8 = [0u8; 8];
    read_at(path, file, off, &mut b8, "the LAZ chunk table offset")?;
    let mut table = i64::from_le_bytes(b8);
    if table <= off as i64 {
        if file_len >= 8 {
            read_at(
                path,
                file,
                file_len - 8,
                &mut b8,
                "the LAZ chunk table offset",
            )?;
        }
        table = i64::from_le_bytes(b8);
        if table <= off as i64 {
            return Err(bad("the LAZ file has no chunk table".to_string()));
        }
    }
    let table = table as u64;
    if table.checked_add(8).is_none_or(|e| e > file_len) || table < off + 8 {
        return Err(bad(format!(
            "the LAZ chunk table offset {table} is outside the file ({file_len} bytes): the file \
             is truncated or damaged"
        )));
    }
    let mut t = [0u8; 8];
    read_at(path, file, table, &mut t, "the LAZ chunk table")?;
    let chunks = u64::from(u32_at(&t, 4));
    let data = table - (off + 8);
    if chunks.saturating_mul(items_size) > data {
        return Err(bad(format!(
            "the LAZ chunk table announces {chunks} chunks, but the {data} bytes of compressed \
             point data hold at most {}",
            data / items_size
        )));
    }
    if n > 0 && chunks == 0 {
        return Err(bad(format!(
            "header promises {n} points, but the LAZ chunk table lists no chunks"
        )));
    }
    if !variable && chunks.saturating_mul(u64::from(chunk_size)) < n {
        return Err(bad(format!(
            "header promises {n} points, but the LAZ chunk table lists {chunks} chunk(s) of \
             {chunk_size} points: at most {}",
            chunks * u64::from(chunk_size)
        )));
    }
    if layered {
        // Layered chunks delimit themselves: the first point raw, a point
        // count, one size per layer, the layers. The decoder allocates each
        // layer's size: check they are all in the data.
        let head = items_size + 4 + 4 * layers;
        let mut h = vec![0u8; head as usize];
        let mut pos = off + 8;
        let mut total = 0u64;
        for k in 0..chunks {
            if pos + head > table {
                return Err(bad(format!(
                    "LAZ chunk {k} of {chunks} at offset {pos} is cut off: the compressed point \
                     data ends at offset {table} (truncated or damaged chunk)"
                )));
            }
            read_at(path, file, pos, &mut h, &format!("LAZ chunk {k}"))?;
            total += u64::from(u32_at(&h, items_size as usize));
            let sizes: u64 = (0..layers as usize)
                .map(|l| u64::from(u32_at(&h, items_size as usize + 4 + 4 * l)))
                .sum();
            if sizes > table - pos - head {
                return Err(bad(format!(
                    "LAZ chunk {k} of {chunks} at offset {pos} announces {sizes} bytes of layers, \
                     but only {} bytes of compressed point data are left (truncated or damaged \
                     chunk)",
                    table - pos - head
                )));
            }
            if let Some(c) = chunks_out.as_deref_mut() {
                c.push((
                    pos,
                    head + sizes,
                    u64::from(u32_at(&h, items_size as usize)),
                ));
            }
            pos += head + sizes;
        }
        if total < n {
            return Err(bad(format!(
                "header promises {n} points, but the {chunks} LAZ chunks hold only {total}"
            )));
        }
    }
    Ok(Some(table))
}
