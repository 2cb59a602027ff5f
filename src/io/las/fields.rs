//! The fields of a LAS point record: the standard fields of each point
//! format ([`std_fields`], by name, offset and encoding), the fields the
//! `EXTRA_BYTES` VLR describes ([`parse_extra_dims`]), and the descriptors
//! of new extra-bytes fields ([`add_extra_fields`]).

use crate::io::column::{get_num, put_num, Num, ScalarType};
use crate::{Error, Result};
use ::las::{Builder, Header, Vlr};
use std::path::Path;

const EB_USER: &str = "LASF_Spec";

const EB_RECORD: u16 = 4;

const EB_DESC_LEN: usize = 192;

#[derive(Clone, Copy, Debug)]
pub(super) enum StdKind {
    Int(ScalarType),
    Bits { shift: u8, width: u8 },
    Angle(ScalarType, f64),
}

/// A standard LAS point field: name, byte offset in the record, encoding.
#[derive(Clone, Copy, Debug)]
pub(super) struct StdField {
    pub(super) name: &'static str,
    offset: usize,
    kind: StdKind,
}

impl StdField {
    pub(super) fn export_type(&self) -> ScalarType {
        match self.kind {
            StdKind::Int(t) => t,
            StdKind::Bits { .. } => ScalarType::U8,
            StdKind::Angle(..) => ScalarType::F32,
        }
    }

    pub(super) fn get(&self, rec: &[u8]) -> Num {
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
    pub(super) fn set(&self, rec: &mut [u8], v: Num) -> bool {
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

/// The standard fields of point format `format`.
pub(super) fn std_fields(format: u8) -> Vec<StdField> {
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
pub(super) struct ExtraDim {
    pub(super) name: String,
    /// Byte offset within the point record.
    offset: usize,
    size: usize,
    /// `None` for undocumented bytes and deprecated array types.
    pub(super) ty: Option<ScalarType>,
    scale: Option<f64>,
    add: Option<f64>,
}

impl ExtraDim {
    pub(super) fn get(&self, rec: &[u8]) -> Option<Num> {
        let t = self.ty?;
        let raw = get_num(&rec[self.offset..self.offset + t.size()], t, false);
        Some(if self.scale.is_some() || self.add.is_some() {
            Num::F(raw.to_f64() * self.scale.unwrap_or(1.0) + self.add.unwrap_or(0.0))
        } else {
            raw
        })
    }

    pub(super) fn set(&self, rec: &mut [u8], v: Num) -> bool {
        let Some(t) = self.ty else { return false };
        let v = if self.scale.is_some() || self.add.is_some() {
            let raw = (v.to_f64() - self.add.unwrap_or(0.0)) / self.scale.unwrap_or(1.0);
            Num::F(if t.is_float() { raw } else { raw.round() })
        } else {
            v
        };
        put_num(&mut rec[self.offset..self.offset + t.size()], t, v, false)
    }

    pub(super) fn export_type(&self) -> Option<ScalarType> {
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
pub(super) fn parse_extra_dims(header: &Header) -> Vec<ExtraDim> {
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

/// Appends extra-bytes descriptors for `fields` to the builder's
/// EXTRA_BYTES VLR (creating it), documenting `documented..existing` first;
/// returns the new fields' record offsets.
pub(super) fn add_extra_fields(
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

/// Whether a LAS file with header `h` has a field (standard or extra
/// bytes) called `name`: a new field of that name replaces its values.
pub(crate) fn header_has_field(h: &Header, name: &str) -> bool {
    let std = h.point_format().to_u8().map(std_fields).unwrap_or_default();
    std.iter().any(|f| f.name == name)
        || parse_extra_dims(h)
            .iter()
            .any(|d| d.name == name && d.ty.is_some())
}
