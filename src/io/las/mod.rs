//! LAS / LAZ 1.0–1.4, point formats 0–10, through the `las` crate.
//!
//! Points are kept as the raw point records of the file (`las::PointData`),
//! so a write back changes exactly the X, Y, Z integers of each record and
//! nothing else; the header (version, point format, scale, offset, GUID,
//! dates, system identifier, ...), every VLR and EVLR and the padding are
//! kept. The `laszip encoded` VLR is dropped and re-created as needed, so
//! LAS → LAZ and LAZ → LAS work by the output extension.
//!
//! A new coordinate that does not fit in an `i32` with the header's scale
//! and offset is an [`Error::Unsupported`] naming the point and the
//! coordinate.
//!
//! Extra bytes: the `EXTRA_BYTES` VLR (`LASF_Spec`, record 4) is parsed
//! (types 1–10 are readable by name; a scale or offset in the descriptor is
//! applied). New fields are appended to every record and described by new
//! 192-byte descriptors (existing undocumented extra bytes get a type-0
//! descriptor first, so offsets stay right).
//!
//! Standard fields by name (see [`crate::io`] for the full list):
//! `intensity`, `return_number`, `number_of_returns`, `classification`,
//! flags, `scan_angle` (degrees), `user_data`, `point_source_id`,
//! `gps_time`, `red`/`green`/`blue`, `nir`, waveform fields.
//!
//! Not kept: the LAS 1.3 "waveform data packets internal" bit and start of
//! waveform data (the `las` crate does not write them).
//!
//! Corrupt files are an [`Error::Malformed`] naming the file and what is
//! wrong, never a panic, an abort or a huge allocation. Before the `las` and
//! `laz` crates see a file, `validate` checks what they would trust: point
//! data against the file length (with overflow-checked arithmetic), every
//! EVLR's length, the laszip VLR's items (known types, right sizes, summing
//! to the record length), the chunk size, the chunk table's offset and
//! chunk count, and, for layered LAZ (formats 6–10), the layer sizes of every
//! chunk (the decoder allocates them). LAZ points are then decoded
//! sequentially (the parallel decoder allocates by chunk-table entries,
//! which cannot be checked without decoding the table), in batches of 65536
//! (a lying point count allocates only what is decoded), and never past the
//! start of the chunk table. The decoder still panics on some damaged data
//! (assertions in `laz`): the panic is caught and reported as corrupt LAZ
//! data. So that the caught panic is not printed, a wrapper around the
//! previous panic hook is installed once, on the first LAZ read; it is
//! silent only for a thread inside the decode and passes every other panic
//! to the previous hook (safe with concurrent users, e.g. parallel tests).

use super::column::{get_num, put_num, Col, ColumnData, Num, ScalarType};
use super::interface::{unfit_value, NewFields};
use crate::{Error, Result};
use ::las::LazParallelism;
use ::las::{
    point::Format as PointFormat, Builder, Header, PointData, PointDataBuilder, Transform, Vector,
    Vlr,
};
use std::cell::Cell;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom};
use std::panic::AssertUnwindSafe;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Once};

const EB_USER: &str = "LASF_Spec";
const EB_RECORD: u16 = 4;
const EB_DESC_LEN: usize = 192;

#[derive(Clone, Copy, Debug)]
enum StdKind {
    Int(ScalarType),
    Bits { shift: u8, width: u8 },
    Angle(ScalarType, f64),
}

/// A standard LAS point field: name, byte offset in the record, encoding.
#[derive(Clone, Copy, Debug)]
struct StdField {
    name: &'static str,
    offset: usize,
    kind: StdKind,
}

impl StdField {
    fn export_type(&self) -> ScalarType {
        match self.kind {
            StdKind::Int(t) => t,
            StdKind::Bits { .. } => ScalarType::U8,
            StdKind::Angle(..) => ScalarType::F32,
        }
    }

    fn get(&self, rec: &[u8]) -> Num {
        let o = self.offset;
        match self.kind {
            StdKind::Int(t) => get_num(&rec[o..o + t.size()], t, false),
            StdKind::Bits { shift, width } => {
                Num::I(((rec[o] >> shift) & ((1u8 << width) - 1)) as i128)
            }
            StdKind::Angle(t, unit) => {
                Num::F(get_num(&rec[o..o + t.size()], t, false).to_f64() * unit)
            }
        }
    }

    /// `false` if `v` is not exactly representable.
    fn set(&self, rec: &mut [u8], v: Num) -> bool {
        let o = self.offset;
        match self.kind {
            StdKind::Int(t) => put_num(&mut rec[o..o + t.size()], t, v, false),
            StdKind::Bits { shift, width } => {
                let mask = (1u8 << width) - 1;
                match v.to_int() {
                    Some(i) if (0..=mask as i128).contains(&i) => {
                        rec[o] = (rec[o] & !(mask << shift)) | ((i as u8) << shift);
                        true
                    }
                    _ => false,
                }
            }
            StdKind::Angle(t, unit) => {
                let f = v.to_f64();
                let raw = (f / unit).round();
                if !raw.is_finite() || (raw * unit - f).abs() > unit * 0.01 {
                    return false;
                }
                put_num(&mut rec[o..o + t.size()], t, Num::F(raw), false)
            }
        }
    }
}

fn std_fields(format: u8) -> Vec<StdField> {
    use ScalarType::*;
    let int = |name, offset, t| StdField {
        name,
        offset,
        kind: StdKind::Int(t),
    };
    let bits = |name, offset, shift, width| StdField {
        name,
        offset,
        kind: StdKind::Bits { shift, width },
    };
    let mut f = vec![int("intensity", 12, U16)];
    let mut off;
    if format < 6 {
        f.extend([
            bits("return_number", 14, 0, 3),
            bits("number_of_returns", 14, 3, 3),
            bits("scan_direction_flag", 14, 6, 1),
            bits("edge_of_flight_line", 14, 7, 1),
            bits("classification", 15, 0, 5),
            bits("synthetic", 15, 5, 1),
            bits("key_point", 15, 6, 1),
            bits("withheld", 15, 7, 1),
            StdField {
                name: "scan_angle",
                offset: 16,
                kind: StdKind::Angle(I8, 1.0),
            },
            int("user_data", 17, U8),
            int("point_source_id", 18, U16),
        ]);
        off = 20;
        if matches!(format, 1 | 3 | 4 | 5) {
            f.push(int("gps_time", off, F64));
            off += 8;
        }
        if matches!(format, 2 | 3 | 5) {
            f.extend([
                int("red", off, U16),
                int("green", off + 2, U16),
                int("blue", off + 4, U16),
            ]);
            off += 6;
        }
    } else {
        f.extend([
            bits("return_number", 14, 0, 4),
            bits("number_of_returns", 14, 4, 4),
            bits("synthetic", 15, 0, 1),
            bits("key_point", 15, 1, 1),
            bits("withheld", 15, 2, 1),
            bits("overlap", 15, 3, 1),
            bits("scanner_channel", 15, 4, 2),
            bits("scan_direction_flag", 15, 6, 1),
            bits("edge_of_flight_line", 15, 7, 1),
            int("classification", 16, U8),
            int("user_data", 17, U8),
            StdField {
                name: "scan_angle",
                offset: 18,
                kind: StdKind::Angle(I16, 0.006),
            },
            int("point_source_id", 20, U16),
            int("gps_time", 22, F64),
        ]);
        off = 30;
        if matches!(format, 7 | 8 | 10) {
            f.extend([
                int("red", 30, U16),
                int("green", 32, U16),
                int("blue", 34, U16),
            ]);
            off = 36;
        }
        if matches!(format, 8 | 10) {
            f.push(int("nir", 36, U16));
            off = 38;
        }
    }
    if matches!(format, 4 | 5 | 9 | 10) {
        f.extend([
            int("wave_packet_descriptor_index", off, U8),
            int("byte_offset_to_waveform_data", off + 1, U64),
            int("waveform_packet_size", off + 9, U32),
            int("return_point_waveform_location", off + 13, F32),
            int("x_t", off + 17, F32),
            int("y_t", off + 21, F32),
            int("z_t", off + 25, F32),
        ]);
    }
    f
}

/// One field described by the EXTRA_BYTES VLR.
#[derive(Clone, Debug)]
struct ExtraDim {
    name: String,
    /// Byte offset within the point record.
    offset: usize,
    size: usize,
    /// `None` for undocumented bytes and deprecated array types.
    ty: Option<ScalarType>,
    scale: Option<f64>,
    add: Option<f64>,
}

impl ExtraDim {
    fn get(&self, rec: &[u8]) -> Option<Num> {
        let t = self.ty?;
        let raw = get_num(&rec[self.offset..self.offset + t.size()], t, false);
        Some(if self.scale.is_some() || self.add.is_some() {
            Num::F(raw.to_f64() * self.scale.unwrap_or(1.0) + self.add.unwrap_or(0.0))
        } else {
            raw
        })
    }

    fn set(&self, rec: &mut [u8], v: Num) -> bool {
        let Some(t) = self.ty else { return false };
        let v = if self.scale.is_some() || self.add.is_some() {
            let raw = (v.to_f64() - self.add.unwrap_or(0.0)) / self.scale.unwrap_or(1.0);
            Num::F(if t.is_float() { raw } else { raw.round() })
        } else {
            v
        };
        put_num(&mut rec[self.offset..self.offset + t.size()], t, v, false)
    }

    fn export_type(&self) -> Option<ScalarType> {
        let t = self.ty?;
        Some(if self.scale.is_some() || self.add.is_some() {
            ScalarType::F64
        } else {
            t
        })
    }
}

fn is_eb_vlr(v: &Vlr) -> bool {
    v.user_id == EB_USER && v.record_id == EB_RECORD
}

/// Parses the EXTRA_BYTES descriptors that fit in the records' extra bytes.
fn parse_extra_dims(header: &Header) -> Vec<ExtraDim> {
    let fmt = header.point_format();
    let total = fmt.extra_bytes as usize;
    let base = fmt.len() as usize - total;
    let Some(vlr) = header.all_vlrs().find(|v| is_eb_vlr(v)) else {
        return Vec::new();
    };
    let mut dims = Vec::new();
    let mut off = 0usize;
    for d in vlr.data.chunks_exact(EB_DESC_LEN) {
        let (code, options) = (d[2], d[3]);
        let (size, ty) = match code {
            0 => (options as usize, None),
            1..=10 => {
                let t = ScalarType::from_las_code(code).unwrap_or(ScalarType::U8);
                (t.size(), Some(t))
            }
            11..=30 => {
                let k = if code <= 20 { 2 } else { 3 };
                let base_code = code - if code <= 20 { 10 } else { 20 };
                let t = ScalarType::from_las_code(base_code).unwrap_or(ScalarType::U8);
                (k * t.size(), None)
            }
            _ => break,
        };
        if off + size > total {
            break;
        }
        let name_bytes = &d[4..36];
        let end = name_bytes.iter().position(|&b| b == 0).unwrap_or(32);
        let name = String::from_utf8_lossy(&name_bytes[..end])
            .trim_end()
            .to_string();
        let f64_at = |o: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&d[o..o + 8]);
            f64::from_le_bytes(b)
        };
        dims.push(ExtraDim {
            name,
            offset: base + off,
            size,
            ty,
            scale: (options & 8 != 0).then(|| f64_at(112)),
            add: (options & 16 != 0).then(|| f64_at(136)),
        });
        off += size;
    }
    dims
}

/// A 192-byte extra-bytes descriptor.
fn descriptor(name: &str, code: u8, options: u8) -> [u8; EB_DESC_LEN] {
    let mut d = [0u8; EB_DESC_LEN];
    d[2] = code;
    d[3] = options;
    let n = name.len().min(32);
    d[4..4 + n].copy_from_slice(&name.as_bytes()[..n]);
    let desc = b"msdenoise";
    d[160..160 + desc.len()].copy_from_slice(desc);
    d
}

/// Everything of a LAS/LAZ file except the positions.
#[derive(Clone)]
pub(crate) struct LasData {
    header: Header,
    points: PointData,
    std: Vec<StdField>,
    dims: Vec<ExtraDim>,
}

impl LasData {
    pub(crate) fn is_compressed(&self) -> bool {
        self.header.point_format().is_compressed
    }

    fn records(&self) -> std::slice::ChunksExact<'_, u8> {
        self.points
            .raw_bytes()
            .chunks_exact(self.points.record_len())
    }

    fn dim(&self, name: &str) -> Option<&ExtraDim> {
        self.dims.iter().find(|d| d.name == name && d.ty.is_some())
    }

    fn std_field(&self, name: &str) -> Option<StdField> {
        self.std.iter().find(|f| f.name == name).copied()
    }

    pub(crate) fn has_field(&self, name: &str) -> bool {
        self.dim(name).is_some() || self.std_field(name).is_some()
    }

    pub(crate) fn scalar(&self, name: &str) -> Option<Vec<f64>> {
        if let Some(d) = self.dim(name) {
            return self.records().map(|r| d.get(r).map(Num::to_f64)).collect();
        }
        let f = self.std_field(name)?;
        Some(self.records().map(|r| f.get(r).to_f64()).collect())
    }

    pub(crate) fn scalar_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.std.iter().map(|f| f.name.to_string()).collect();
        for d in &self.dims {
            if d.ty.is_some() && !names.contains(&d.name) {
                names.push(d.name.clone());
            }
        }
        names
    }

    pub(crate) fn set_scalar(&mut self, name: &str, values: &[f64]) -> Option<Result<(), String>> {
        let len = self.points.record_len();
        let n = self.points.len();
        enum Target {
            Dim(ExtraDim),
            Std(StdField),
        }
        let target = match self.dim(name) {
            Some(d) => Target::Dim(d.clone()),
            None => Target::Std(self.std_field(name)?),
        };
        // Check every value before changing anything.
        let mut scratch = self.points.raw_bytes().get(..len).map(<[u8]>::to_vec);
        for (i, &v) in values.iter().enumerate() {
            let Some(rec) = scratch.as_deref_mut() else {
                break;
            };
            let ok = match &target {
                Target::Dim(d) => d.set(rec, Num::F(v)),
                Target::Std(f) => f.set(rec, Num::F(v)),
            };
            if !ok {
                return Some(Err(format!(
                    "value {v} of point {i} cannot be stored exactly in the LAS field"
                )));
            }
        }
        scratch.take();
        let bytes = self.points.resize_for(n);
        for (rec, &v) in bytes.chunks_exact_mut(len).zip(values) {
            match &target {
                Target::Dim(d) => d.set(rec, Num::F(v)),
                Target::Std(f) => f.set(rec, Num::F(v)),
            };
        }
        Some(Ok(()))
    }

    /// Standard fields and typed extra-bytes fields as columns.
    pub(crate) fn export(&self) -> Vec<(String, ColumnData)> {
        let n = self.points.len();
        let mut out: Vec<(String, ColumnData)> = Vec::new();
        for f in &self.std {
            let mut c = ColumnData::with_capacity(f.export_type(), n);
            for r in self.records() {
                c.push_num(f.get(r));
            }
            out.push((f.name.to_string(), c));
        }
        for d in &self.dims {
            let Some(t) = d.export_type() else { continue };
            let mut c = ColumnData::with_capacity(t, n);
            for r in self.records() {
                if let Some(v) = d.get(r) {
                    c.push_num(v);
                }
            }
            if let Some(slot) = out.iter_mut().find(|(nm, _)| *nm == d.name) {
                slot.1 = c;
            } else {
                out.push((d.name.clone(), c));
            }
        }
        out
    }
}

fn las_err(path: &Path) -> impl Fn(::las::Error) -> Error + '_ {
    move |source| Error::Las {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads `buf.len()` bytes at `off`; a read past the end of the file is an
/// [`Error::Malformed`] naming `what`.
fn read_at(path: &Path, file: &mut File, off: u64, buf: &mut [u8], what: &str) -> Result<()> {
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

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

/// The point count of a raw header (the LAS 1.4 field when the legacy one
/// is 0, as the `las` crate does).
fn raw_point_count(raw: &::las::raw::Header) -> u64 {
    let legacy = u64::from(raw.number_of_point_records);
    match raw.large_file {
        Some(lf) if legacy == 0 => lf.number_of_point_records,
        _ => legacy,
    }
}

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
fn validate(
    path: &Path,
    file: &mut File,
    file_len: u64,
    raw: &::las::raw::Header,
) -> Result<Option<u64>> {
    validate_chunks(path, file, file_len, raw, None)
}

/// [`validate`], also listing the chunks of a layered LAZ file (formats
/// 6–10) in `chunks`: (offset, bytes, points) of each, as walked.
fn validate_chunks(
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
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let mut buf = BufReader::new(file);
        let raw = ::las::raw::Header::read_from(&mut buf).map_err(las_err(path))?;
        let mut file = buf.into_inner();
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
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let raw = ::las::raw::Header::read_from(BufReader::new(&mut file)).map_err(las_err(path))?;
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
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let raw = ::las::raw::Header::read_from(BufReader::new(&mut file)).map_err(las_err(path))?;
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

/// The positions of raw records, as the `las` crate computes them
/// (`Transform::direct`: scale times the integer plus offset).
pub(crate) fn record_positions(h: &Header, records: &[u8], out: &mut Vec<[f64; 3]>) {
    let len = h.point_format().len() as usize;
    let t = h.transforms();
    out.clear();
    out.extend(records.chunks_exact(len).map(|r| {
        let at = |o: usize| i32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
        [t.x.direct(at(0)), t.y.direct(at(4)), t.z.direct(at(8))]
    }));
}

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
    };
    Ok((positions, data))
}

/// Converts a coordinate to the raw integer of `t`, if it fits.
fn to_raw(v: f64, t: &Transform) -> Option<i32> {
    let r = ((v - t.offset) / t.scale).round();
    (r.is_finite() && r >= i32::MIN as f64 && r <= i32::MAX as f64).then_some(r as i32)
}

/// Checks that every position fits the transforms.
fn check_positions(path: &Path, positions: &[[f64; 3]], t: &Vector<Transform>) -> Result<()> {
    for (i, p) in positions.iter().enumerate() {
        for (a, (name, tr)) in [("x", &t.x), ("y", &t.y), ("z", &t.z)]
            .into_iter()
            .enumerate()
        {
            if to_raw(p[a], tr).is_none() {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: format!(
                        "point {i}: {name} = {} cannot be represented with the header's scale {} \
                         and offset {} (the scaled value does not fit in a 32-bit integer); \
                         write to another format or move the points less",
                        p[a], tr.scale, tr.offset
                    ),
                });
            }
        }
    }
    Ok(())
}

fn put_xyz(rec: &mut [u8], p: &[f64; 3], t: &Vector<Transform>) {
    // Checked by `check_positions`.
    let r = [
        to_raw(p[0], &t.x).unwrap_or(0),
        to_raw(p[1], &t.y).unwrap_or(0),
        to_raw(p[2], &t.z).unwrap_or(0),
    ];
    rec[0..4].copy_from_slice(&r[0].to_le_bytes());
    rec[4..8].copy_from_slice(&r[1].to_le_bytes());
    rec[8..12].copy_from_slice(&r[2].to_le_bytes());
}

/// Appends extra-bytes descriptors for `fields` to the builder's
/// EXTRA_BYTES VLR (creating it), documenting `documented..existing` first;
/// returns the new fields' record offsets.
fn add_extra_fields(
    path: &Path,
    b: &mut Builder,
    dims: &[ExtraDim],
    fields: &[(String, ScalarType)],
) -> Result<Vec<usize>> {
    let existing = b.point_format.extra_bytes as usize;
    let base = b.point_format.len() as usize - existing;
    let documented: usize = dims.iter().map(|d| d.size).sum();
    let mut data: Vec<u8> = b
        .vlrs
        .iter()
        .chain(&b.evlrs)
        .find(|v| is_eb_vlr(v))
        .map(|v| v.data[..(dims.len() * EB_DESC_LEN).min(v.data.len())].to_vec())
        .unwrap_or_default();
    let mut gap = existing - documented.min(existing);
    let mut at = documented;
    while gap > 0 {
        let k = gap.min(255);
        data.extend_from_slice(&descriptor(&format!("unknown_{at}"), 0, k as u8));
        gap -= k;
        at += k;
    }
    let mut offsets = Vec::new();
    let mut total = existing;
    for (name, t) in fields {
        if name.len() > 32 {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                what: format!(
                    "field name '{name}' is longer than the 32 bytes LAS extra bytes allow"
                ),
            });
        }
        data.extend_from_slice(&descriptor(name, t.las_code(), 0));
        offsets.push(base + total);
        total += t.size();
    }
    if base + total > u16::MAX as usize {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            what: format!("point records of {} bytes (LAS allows 65535)", base + total),
        });
    }
    b.point_format.extra_bytes = total as u16;
    let vlr = Vlr {
        user_id: EB_USER.to_string(),
        record_id: EB_RECORD,
        description: "Extra Bytes Record".to_string(),
        data,
    };
    if let Some(slot) = b.vlrs.iter_mut().find(|v| is_eb_vlr(v)) {
        *slot = vlr;
    } else if let Some(slot) = b.evlrs.iter_mut().find(|v| is_eb_vlr(v)) {
        *slot = vlr;
    } else {
        b.vlrs.push(vlr);
    }
    Ok(offsets)
}

const CHUNK: usize = 1 << 18;

/// A `las::Writer` fed with raw records. `las::Writer` panics in `Drop` if
/// closing fails, so an unfinished one is closed here, and leaked if that
/// fails too.
struct RecordWriter {
    writer: Option<::las::Writer<BufWriter<File>>>,
    format: PointFormat,
    transforms: Vector<Transform>,
}

impl RecordWriter {
    fn new(file: File, path: &Path, header: Header) -> Result<RecordWriter> {
        let format = *header.point_format();
        let transforms = *header.transforms();
        let writer = ::las::Writer::new(BufWriter::with_capacity(1 << 20, file), header)
            .map_err(las_err(path))?;
        Ok(RecordWriter {
            writer: Some(writer),
            format,
            transforms,
        })
    }

    /// Appends whole records (`buf` holds a multiple of the record length).
    fn write(&mut self, path: &Path, buf: Vec<u8>) -> Result<()> {
        let pd = PointDataBuilder::new()
            .with_format(self.format)
            .with_transforms(self.transforms)
            .build_from_bytes(buf)
            .map_err(las_err(path))?;
        match &mut self.writer {
            Some(w) => w.write_points(&pd).map_err(las_err(path)),
            None => Err(Error::io(
                path,
                std::io::Error::other("LAS writer already closed"),
            )),
        }
    }

    /// Closes the file (header counts and bounds, EVLRs) and hands it back.
    fn finish(mut self, path: &Path) -> Result<File> {
        let Some(mut w) = self.writer.take() else {
            return Err(Error::io(
                path,
                std::io::Error::other("LAS writer already closed"),
            ));
        };
        if let Err(e) = w.close() {
            std::mem::forget(w);
            return Err(las_err(path)(e));
        }
        let inner = w.into_inner().map_err(las_err(path))?;
        inner
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))
    }
}

impl Drop for RecordWriter {
    fn drop(&mut self) {
        if let Some(mut w) = self.writer.take() {
            if w.close().is_err() {
                std::mem::forget(w);
            }
        }
    }
}

/// Writes records produced by `fill(rows, records)` to a new LAS/LAZ file.
fn write_records(
    file: File,
    path: &Path,
    header: Header,
    n: usize,
    mut fill: impl FnMut(std::ops::Range<usize>, &mut [u8]) -> Result<()>,
) -> Result<File> {
    let len = header.point_format().len() as usize;
    let mut w = RecordWriter::new(file, path, header)?;
    let mut start = 0;
    while start < n {
        let m = CHUNK.min(n - start);
        let mut buf = vec![0u8; m * len];
        fill(start..start + m, &mut buf)?;
        w.write(path, buf)?;
        start += m;
    }
    w.finish(path)
}

/// What a same-format write changes in the records: the output header's
/// layout, the new fields' offsets, and where replaced fields live.
struct SameLayout {
    t: Vector<Transform>,
    old_len: usize,
    new_len: usize,
    new_offsets: Vec<usize>,
    new_types: Vec<(String, ScalarType)>,
    std: Vec<StdField>,
    dims: Vec<ExtraDim>,
}

/// The output header of a same-format write of a file with header
/// `input` (laszip VLR dropped, compression by the output, extra-bytes
/// descriptors for the appended fields `new_types`).
fn same_layout(
    path: &Path,
    input: &Header,
    new_types: Vec<(String, ScalarType)>,
    compress: bool,
) -> Result<(Header, SameLayout)> {
    let format_id = input.point_format().to_u8().map_err(las_err(path))?;
    let std = std_fields(format_id);
    let dims = parse_extra_dims(input);
    let mut b = Builder::from(input.clone());
    b.vlrs.retain(|v| !::las::laz::is_laszip_vlr(v));
    b.evlrs.retain(|v| !::las::laz::is_laszip_vlr(v));
    b.point_format.is_compressed = compress;
    let new_offsets = if new_types.is_empty() {
        Vec::new()
    } else {
        add_extra_fields(path, &mut b, &dims, &new_types)?
    };
    let header = b.into_header().map_err(las_err(path))?;
    let layout = SameLayout {
        t: *header.transforms(),
        old_len: input.point_format().len() as usize,
        new_len: header.point_format().len() as usize,
        new_offsets,
        new_types,
        std,
        dims,
    };
    Ok((header, layout))
}

impl SameLayout {
    /// Fills the output records `buf` of the points `rows` from their input
    /// records `src` and new `positions` (both for `rows` only); the
    /// columns of `nf` are indexed from `col_base` (0 for whole columns,
    /// `rows.start` for columns of just these rows).
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &self,
        path: &Path,
        src: &[u8],
        positions: &[[f64; 3]],
        nf: &NewFields<'_>,
        rows: std::ops::Range<usize>,
        col_base: usize,
        buf: &mut [u8],
    ) -> Result<()> {
        enum Target<'a> {
            Dim(&'a ExtraDim),
            Std(StdField),
        }
        let overrides: Vec<(&str, Target<'_>, &Col<'_>)> = nf
            .overrides
            .iter()
            .filter_map(|(name, col)| {
                let target = match self.dims.iter().find(|d| d.name == *name && d.ty.is_some()) {
                    Some(d) => Target::Dim(d),
                    None => Target::Std(*self.std.iter().find(|f| f.name == name.as_str())?),
                };
                Some((name.as_str(), target, col))
            })
            .collect();
        let (old_len, new_len) = (self.old_len, self.new_len);
        for (k, rec) in buf.chunks_exact_mut(new_len).enumerate() {
            let i = rows.start + k;
            rec[..old_len].copy_from_slice(&src[k * old_len..(k + 1) * old_len]);
            put_xyz(rec, &positions[k], &self.t);
            for (name, target, col) in &overrides {
                let v = col.view().num(i - col_base);
                let ok = match target {
                    Target::Dim(d) => d.set(rec, v),
                    Target::Std(f) => f.set(rec, v),
                };
                if !ok {
                    return Err(unfit_value(
                        path,
                        name,
                        i,
                        v.to_f64(),
                        "the LAS field's type",
                    ));
                }
            }
        }
        let local = rows.start - col_base..rows.end - col_base;
        for ((name, col), (off, (_, ty))) in nf
            .appended
            .iter()
            .zip(self.new_offsets.iter().zip(&self.new_types))
        {
            let v = col.view();
            v.encode_strided(*ty, local.clone(), buf, new_len, *off, false)
                .map_err(|i| {
                    unfit_value(path, name, i + col_base, v.num(i).to_f64(), "extra bytes")
                })?;
        }
        Ok(())
    }
}

fn appended_types(nf: &NewFields<'_>) -> Vec<(String, ScalarType)> {
    nf.appended
        .iter()
        .map(|(n, c)| (n.clone(), c.view().scalar_type()))
        .collect()
}

/// Writes a LAS/LAZ read from a LAS/LAZ file back with new positions.
pub(crate) fn write_same(
    file: File,
    path: &Path,
    data: &LasData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
    compress: bool,
) -> Result<File> {
    let (header, lay) = same_layout(path, &data.header, appended_types(nf), compress)?;
    check_positions(path, positions, &lay.t)?;
    let old_len = lay.old_len;
    let src = data.points.raw_bytes();
    write_records(file, path, header, positions.len(), |rows, buf| {
        lay.fill(
            path,
            &src[rows.start * old_len..rows.end * old_len],
            &positions[rows.clone()],
            nf,
            rows,
            0,
            buf,
        )
    })
}

/// A same-format LAS/LAZ write fed with the input's records chunk by chunk,
/// in point order (the out-of-core writer): the same bytes as
/// [`write_same`] on the whole set.
pub(crate) struct SameWriter {
    lay: SameLayout,
    w: RecordWriter,
    done: usize,
}

impl SameWriter {
    /// Starts the output: `input` is the input's header (every EVLR),
    /// `shape` new fields with the names and types (any length) of those
    /// every chunk will bring, `positions` all new positions (checked
    /// against the output's scale and offset before anything is written,
    /// as [`write_same`] does).
    pub(crate) fn new(
        file: File,
        path: &Path,
        input: &Header,
        shape: &NewFields<'_>,
        positions: &[[f64; 3]],
        compress: bool,
    ) -> Result<SameWriter> {
        let (header, lay) = same_layout(path, input, appended_types(shape), compress)?;
        check_positions(path, positions, &lay.t)?;
        Ok(SameWriter {
            w: RecordWriter::new(file, path, header)?,
            lay,
            done: 0,
        })
    }

    /// Writes the next points: their input records, new positions, and
    /// new-field columns of just these points.
    pub(crate) fn write_chunk(
        &mut self,
        path: &Path,
        src: &[u8],
        positions: &[[f64; 3]],
        nf: &NewFields<'_>,
    ) -> Result<()> {
        let m = positions.len();
        if src.len() != m * self.lay.old_len {
            return Err(Error::InvalidParameter {
                name: "records",
                what: format!("{} bytes of records for {m} points", src.len()),
            });
        }
        let mut buf = vec![0u8; m * self.lay.new_len];
        let rows = self.done..self.done + m;
        self.lay
            .fill(path, src, positions, nf, rows, self.done, &mut buf)?;
        self.w.write(path, buf)?;
        self.done += m;
        Ok(())
    }

    /// Closes the output.
    pub(crate) fn finish(self, path: &Path) -> Result<File> {
        self.w.finish(path)
    }
}

/// Whether a LAS file with header `h` has a field (standard or extra
/// bytes) called `name`: a new field of that name replaces its values.
pub(crate) fn header_has_field(h: &Header, name: &str) -> bool {
    let std = h.point_format().to_u8().map(std_fields).unwrap_or_default();
    std.iter().any(|f| f.name == name)
        || parse_extra_dims(h)
            .iter()
            .any(|d| d.name == name && d.ty.is_some())
}

/// Scale and offset for one axis: a power of ten such that the half-extent
/// spans at most 1e9 steps, offset at the centre.
fn transform_for(min: f64, max: f64) -> Transform {
    let half = (max - min) / 2.0;
    let centre = min + half;
    let exp = (half.max(1e-300) / 1e9).log10().ceil().max(-9.0);
    let scale = 10f64.powi(exp as i32);
    Transform {
        scale,
        offset: (centre / scale).round() * scale,
    }
}

/// Writes a LAS/LAZ from another format's set.
pub(crate) fn write_cross(
    file: File,
    path: &Path,
    positions: &[[f64; 3]],
    fields: &[(String, Col<'_>)],
    compress: bool,
) -> Result<File> {
    let n = positions.len();
    let field = |name: &str| {
        fields
            .iter()
            .find(|(f, _)| f == name)
            .map(|(_, c)| c.view())
    };
    let max_of = |name: &str| {
        field(name).map_or(0.0, |v| {
            (0..v.len()).map(|i| v.num(i).to_f64()).fold(0.0, f64::max)
        })
    };
    let has_rgb = ["red", "green", "blue"].iter().all(|c| field(c).is_some());
    let has_nir = has_rgb && field("nir").is_some();
    let has_gps = field("gps_time").is_some();
    let extended = has_nir
        || field("overlap").is_some()
        || field("scanner_channel").is_some()
        || max_of("return_number") > 7.0
        || max_of("number_of_returns") > 7.0
        || max_of("classification") > 31.0;
    let format_id: u8 = if extended {
        match (has_rgb, has_nir) {
            (true, true) => 8,
            (true, false) => 7,
            _ => 6,
        }
    } else {
        u8::from(has_gps) + 2 * u8::from(has_rgb)
    };
    let std = std_fields(format_id);
    let colour = |name: &str| matches!(name, "red" | "green" | "blue" | "nir");
    let value = |name: &str, c: &Col<'_>, i: usize| {
        let v = c.view();
        match (colour(name), v) {
            (true, super::column::ColView::U8(s)) => Num::I(s[i] as i128 * 257),
            _ => v.num(i),
        }
    };
    // Standard fields where every value fits, extra bytes for the rest.
    let base_len = PointFormat::new(format_id).map_err(las_err(path))?.len() as usize;
    let mut scratch = vec![0u8; base_len];
    let mut std_map: Vec<(StdField, &str, &Col<'_>)> = Vec::new();
    let mut extra: Vec<(String, ScalarType, &Col<'_>)> = Vec::new();
    for (name, col) in fields {
        let target = std.iter().find(|f| f.name == name.as_str()).copied();
        let fits = target.is_some_and(|f| (0..n).all(|i| f.set(&mut scratch, value(name, col, i))));
        match target {
            Some(f) if fits => std_map.push((f, name, col)),
            _ => extra.push((name.clone(), col.view().scalar_type(), col)),
        }
    }
    let mut b = Builder::from((1, if extended { 4 } else { 2 }));
    b.point_format = PointFormat::new(format_id).map_err(las_err(path))?;
    b.point_format.is_compressed = compress;
    b.generating_software = "msdenoise".to_string();
    b.system_identifier = "msdenoise".to_string();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (i, p) in positions.iter().enumerate() {
        for a in 0..3 {
            if !p[a].is_finite() {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: format!("point {i}: coordinate {} is not finite", p[a]),
                });
            }
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if n > 0 {
        b.transforms = Vector {
            x: transform_for(lo[0], hi[0]),
            y: transform_for(lo[1], hi[1]),
            z: transform_for(lo[2], hi[2]),
        };
    }
    let types: Vec<(String, ScalarType)> = extra.iter().map(|(n, t, _)| (n.clone(), *t)).collect();
    let offsets = if types.is_empty() {
        Vec::new()
    } else {
        add_extra_fields(path, &mut b, &[], &types)?
    };
    let header = b.into_header().map_err(las_err(path))?;
    let t = *header.transforms();
    check_positions(path, positions, &t)?;
    let len = header.point_format().len() as usize;
    write_records(file, path, header, n, |rows, buf| {
        for (k, rec) in buf.chunks_exact_mut(len).enumerate() {
            let i = rows.start + k;
            put_xyz(rec, &positions[i], &t);
            for (f, name, col) in &std_map {
                f.set(rec, value(name, col, i));
            }
        }
        for ((name, ty, col), off) in extra.iter().zip(&offsets) {
            let v = col.view();
            v.encode_strided(*ty, rows.clone(), buf, len, *off, false)
                .map_err(|i| unfit_value(path, name, i, v.num(i).to_f64(), "extra bytes"))?;
        }
        Ok(())
    })
}

impl std::fmt::Debug for LasData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LasData")
            .field("format", self.header.point_format())
            .field("points", &self.points.len())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
