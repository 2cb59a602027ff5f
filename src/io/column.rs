//! Typed per-point columns shared by the PLY, XYZ and LAS code: the scalar
//! types the formats know, decoding from and encoding to fixed-stride binary
//! records, exact (checked) conversions between types, and text formatting.

use std::fmt::Write as _;

/// A scalar type of a per-point attribute. The union of PLY's scalar types
/// (plus the common `int64`/`uint64` extension) and LAS extra-bytes types 1–10.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ScalarType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl ScalarType {
    /// Size in bytes.
    pub(crate) fn size(self) -> usize {
        match self {
            ScalarType::I8 | ScalarType::U8 => 1,
            ScalarType::I16 | ScalarType::U16 => 2,
            ScalarType::I32 | ScalarType::U32 | ScalarType::F32 => 4,
            ScalarType::I64 | ScalarType::U64 | ScalarType::F64 => 8,
        }
    }

    pub(crate) fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }

    /// The canonical PLY spelling.
    pub(crate) fn ply_name(self) -> &'static str {
        match self {
            ScalarType::I8 => "char",
            ScalarType::U8 => "uchar",
            ScalarType::I16 => "short",
            ScalarType::U16 => "ushort",
            ScalarType::I32 => "int",
            ScalarType::U32 => "uint",
            ScalarType::I64 => "int64",
            ScalarType::U64 => "uint64",
            ScalarType::F32 => "float",
            ScalarType::F64 => "double",
        }
    }

    /// Parses any PLY spelling (`char`/`int8`, `uchar`/`uint8`, ...).
    pub(crate) fn from_ply_name(s: &str) -> Option<ScalarType> {
        Some(match s {
            "char" | "int8" => ScalarType::I8,
            "uchar" | "uint8" => ScalarType::U8,
            "short" | "int16" => ScalarType::I16,
            "ushort" | "uint16" => ScalarType::U16,
            "int" | "int32" => ScalarType::I32,
            "uint" | "uint32" => ScalarType::U32,
            "int64" | "long" => ScalarType::I64,
            "uint64" | "ulong" => ScalarType::U64,
            "float" | "float32" => ScalarType::F32,
            "double" | "float64" => ScalarType::F64,
            _ => return None,
        })
    }

    /// LAS 1.4 extra-bytes data type code (1 = uchar ... 10 = double).
    pub(crate) fn las_code(self) -> u8 {
        match self {
            ScalarType::U8 => 1,
            ScalarType::I8 => 2,
            ScalarType::U16 => 3,
            ScalarType::I16 => 4,
            ScalarType::U32 => 5,
            ScalarType::I32 => 6,
            ScalarType::U64 => 7,
            ScalarType::I64 => 8,
            ScalarType::F32 => 9,
            ScalarType::F64 => 10,
        }
    }

    pub(crate) fn from_las_code(code: u8) -> Option<ScalarType> {
        Some(match code {
            1 => ScalarType::U8,
            2 => ScalarType::I8,
            3 => ScalarType::U16,
            4 => ScalarType::I16,
            5 => ScalarType::U32,
            6 => ScalarType::I32,
            7 => ScalarType::U64,
            8 => ScalarType::I64,
            9 => ScalarType::F32,
            10 => ScalarType::F64,
            _ => return None,
        })
    }
}

/// One value, wide enough to hold every scalar type exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Num {
    I(i128),
    F(f64),
}

impl Num {
    pub(crate) fn to_f64(self) -> f64 {
        match self {
            Num::I(i) => i as f64,
            Num::F(f) => f,
        }
    }

    /// The value as an integer if it is exactly one.
    pub(crate) fn to_int(self) -> Option<i128> {
        match self {
            Num::I(i) => Some(i),
            Num::F(f) => {
                if f.is_finite() && f.fract() == 0.0 && f.abs() < 1.8e38 {
                    Some(f as i128)
                } else {
                    None
                }
            }
        }
    }
}

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Num::I(i) => write!(f, "{i}"),
            Num::F(x) => write!(f, "{x}"),
        }
    }
}

/// An owned typed column.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum ColumnData {
    I8(Vec<i8>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    U16(Vec<u16>),
    I32(Vec<i32>),
    U32(Vec<u32>),
    I64(Vec<i64>),
    U64(Vec<u64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// A borrowed typed column.
#[derive(Clone, Copy, Debug)]
pub(crate) enum ColView<'a> {
    I8(&'a [i8]),
    U8(&'a [u8]),
    I16(&'a [i16]),
    U16(&'a [u16]),
    I32(&'a [i32]),
    U32(&'a [u32]),
    I64(&'a [i64]),
    U64(&'a [u64]),
    F32(&'a [f32]),
    F64(&'a [f64]),
}

/// Either a borrowed or an owned column.
#[derive(Debug)]
pub(crate) enum Col<'a> {
    Borrowed(ColView<'a>),
    Owned(ColumnData),
}

impl Col<'_> {
    pub(crate) fn view(&self) -> ColView<'_> {
        match self {
            Col::Borrowed(v) => *v,
            Col::Owned(c) => c.view(),
        }
    }
}

macro_rules! each_variant {
    ($e:expr, $ty:ident, $v:ident => $body:expr) => {
        match $e {
            $ty::I8($v) => $body,
            $ty::U8($v) => $body,
            $ty::I16($v) => $body,
            $ty::U16($v) => $body,
            $ty::I32($v) => $body,
            $ty::U32($v) => $body,
            $ty::I64($v) => $body,
            $ty::U64($v) => $body,
            $ty::F32($v) => $body,
            $ty::F64($v) => $body,
        }
    };
}

impl ColumnData {
    pub(crate) fn with_capacity(t: ScalarType, n: usize) -> ColumnData {
        match t {
            ScalarType::I8 => ColumnData::I8(Vec::with_capacity(n)),
            ScalarType::U8 => ColumnData::U8(Vec::with_capacity(n)),
            ScalarType::I16 => ColumnData::I16(Vec::with_capacity(n)),
            ScalarType::U16 => ColumnData::U16(Vec::with_capacity(n)),
            ScalarType::I32 => ColumnData::I32(Vec::with_capacity(n)),
            ScalarType::U32 => ColumnData::U32(Vec::with_capacity(n)),
            ScalarType::I64 => ColumnData::I64(Vec::with_capacity(n)),
            ScalarType::U64 => ColumnData::U64(Vec::with_capacity(n)),
            ScalarType::F32 => ColumnData::F32(Vec::with_capacity(n)),
            ScalarType::F64 => ColumnData::F64(Vec::with_capacity(n)),
        }
    }

    pub(crate) fn view(&self) -> ColView<'_> {
        match self {
            ColumnData::I8(v) => ColView::I8(v),
            ColumnData::U8(v) => ColView::U8(v),
            ColumnData::I16(v) => ColView::I16(v),
            ColumnData::U16(v) => ColView::U16(v),
            ColumnData::I32(v) => ColView::I32(v),
            ColumnData::U32(v) => ColView::U32(v),
            ColumnData::I64(v) => ColView::I64(v),
            ColumnData::U64(v) => ColView::U64(v),
            ColumnData::F32(v) => ColView::F32(v),
            ColumnData::F64(v) => ColView::F64(v),
        }
    }

    pub(crate) fn scalar_type(&self) -> ScalarType {
        self.view().scalar_type()
    }

    pub(crate) fn len(&self) -> usize {
        each_variant!(self, ColumnData, v => v.len())
    }

    /// Values the column has room for (what it holds of memory).
    #[cfg(test)]
    pub(crate) fn capacity(&self) -> usize {
        each_variant!(self, ColumnData, v => v.capacity())
    }

    /// Appends one value; `false` if it is not exactly representable.
    pub(crate) fn push_num(&mut self, n: Num) -> bool {
        macro_rules! push_int {
            ($v:expr, $t:ty) => {
                match n.to_int().and_then(|i| <$t>::try_from(i).ok()) {
                    Some(x) => {
                        $v.push(x);
                        true
                    }
                    None => false,
                }
            };
        }
        match self {
            ColumnData::I8(v) => push_int!(v, i8),
            ColumnData::U8(v) => push_int!(v, u8),
            ColumnData::I16(v) => push_int!(v, i16),
            ColumnData::U16(v) => push_int!(v, u16),
            ColumnData::I32(v) => push_int!(v, i32),
            ColumnData::U32(v) => push_int!(v, u32),
            ColumnData::I64(v) => push_int!(v, i64),
            ColumnData::U64(v) => push_int!(v, u64),
            ColumnData::F32(v) => {
                v.push(n.to_f64() as f32);
                true
            }
            ColumnData::F64(v) => {
                v.push(n.to_f64());
                true
            }
        }
    }

    /// Appends a value parsed from text (PLY ascii); `false` on a bad token.
    pub(crate) fn push_text(&mut self, tok: &str) -> bool {
        macro_rules! push_parsed {
            ($v:expr, $t:ty) => {
                match tok.parse::<$t>() {
                    Ok(x) => {
                        $v.push(x);
                        true
                    }
                    Err(_) => match tok.parse::<f64>() {
                        Ok(f) => self.push_num(Num::F(f)),
                        Err(_) => false,
                    },
                }
            };
        }
        match self {
            ColumnData::I8(v) => push_parsed!(v, i8),
            ColumnData::U8(v) => push_parsed!(v, u8),
            ColumnData::I16(v) => push_parsed!(v, i16),
            ColumnData::U16(v) => push_parsed!(v, u16),
            ColumnData::I32(v) => push_parsed!(v, i32),
            ColumnData::U32(v) => push_parsed!(v, u32),
            ColumnData::I64(v) => push_parsed!(v, i64),
            ColumnData::U64(v) => push_parsed!(v, u64),
            ColumnData::F32(v) => match tok.parse::<f32>() {
                Ok(x) => {
                    v.push(x);
                    true
                }
                Err(_) => false,
            },
            ColumnData::F64(v) => match tok.parse::<f64>() {
                Ok(x) => {
                    v.push(x);
                    true
                }
                Err(_) => false,
            },
        }
    }

    /// Converts `values` into a column of type `t`, exactly; on failure
    /// returns the index of the first value that does not fit.
    pub(crate) fn convert_from(t: ScalarType, values: ColView<'_>) -> Result<ColumnData, usize> {
        if values.scalar_type() == t {
            return Ok(values.to_owned_column());
        }
        let mut out = ColumnData::with_capacity(t, values.len());
        for i in 0..values.len() {
            if !out.push_num(values.num(i)) {
                return Err(i);
            }
        }
        Ok(out)
    }
}

impl<'a> ColView<'a> {
    pub(crate) fn scalar_type(&self) -> ScalarType {
        match self {
            ColView::I8(_) => ScalarType::I8,
            ColView::U8(_) => ScalarType::U8,
            ColView::I16(_) => ScalarType::I16,
            ColView::U16(_) => ScalarType::U16,
            ColView::I32(_) => ScalarType::I32,
            ColView::U32(_) => ScalarType::U32,
            ColView::I64(_) => ScalarType::I64,
            ColView::U64(_) => ScalarType::U64,
            ColView::F32(_) => ScalarType::F32,
            ColView::F64(_) => ScalarType::F64,
        }
    }

    pub(crate) fn len(&self) -> usize {
        each_variant!(self, ColView, v => v.len())
    }

    pub(crate) fn num(&self, i: usize) -> Num {
        match self {
            ColView::I8(v) => Num::I(v[i] as i128),
            ColView::U8(v) => Num::I(v[i] as i128),
            ColView::I16(v) => Num::I(v[i] as i128),
            ColView::U16(v) => Num::I(v[i] as i128),
            ColView::I32(v) => Num::I(v[i] as i128),
            ColView::U32(v) => Num::I(v[i] as i128),
            ColView::I64(v) => Num::I(v[i] as i128),
            ColView::U64(v) => Num::I(v[i] as i128),
            ColView::F32(v) => Num::F(v[i] as f64),
            ColView::F64(v) => Num::F(v[i]),
        }
    }

    #[allow(clippy::unnecessary_cast)]
    pub(crate) fn to_f64_vec(self) -> Vec<f64> {
        each_variant!(self, ColView, v => v.iter().map(|&x| x as f64).collect())
    }

    pub(crate) fn to_owned_column(self) -> ColumnData {
        match self {
            ColView::I8(v) => ColumnData::I8(v.to_vec()),
            ColView::U8(v) => ColumnData::U8(v.to_vec()),
            ColView::I16(v) => ColumnData::I16(v.to_vec()),
            ColView::U16(v) => ColumnData::U16(v.to_vec()),
            ColView::I32(v) => ColumnData::I32(v.to_vec()),
            ColView::U32(v) => ColumnData::U32(v.to_vec()),
            ColView::I64(v) => ColumnData::I64(v.to_vec()),
            ColView::U64(v) => ColumnData::U64(v.to_vec()),
            ColView::F32(v) => ColumnData::F32(v.to_vec()),
            ColView::F64(v) => ColumnData::F64(v.to_vec()),
        }
    }

    /// Appends value `i` as text with full round-trip precision.
    pub(crate) fn fmt_value(&self, i: usize, out: &mut String) {
        match self {
            ColView::I8(v) => push_int(out, v[i] as i128),
            ColView::U8(v) => push_int(out, v[i] as i128),
            ColView::I16(v) => push_int(out, v[i] as i128),
            ColView::U16(v) => push_int(out, v[i] as i128),
            ColView::I32(v) => push_int(out, v[i] as i128),
            ColView::U32(v) => push_int(out, v[i] as i128),
            ColView::I64(v) => push_int(out, v[i] as i128),
            ColView::U64(v) => push_int(out, v[i] as i128),
            ColView::F32(v) => fmt_f32(v[i], out),
            ColView::F64(v) => fmt_f64(v[i], out),
        }
    }

    /// Writes rows `rows` of this column into `out` (which holds
    /// `rows.len()` records of `stride` bytes), at byte `offset` of each
    /// record, as type `target`. Exact conversion; on failure returns the
    /// row (absolute index) whose value does not fit.
    pub(crate) fn encode_strided(
        &self,
        target: ScalarType,
        rows: std::ops::Range<usize>,
        out: &mut [u8],
        stride: usize,
        offset: usize,
        big_endian: bool,
    ) -> Result<(), usize> {
        macro_rules! same {
            ($v:expr) => {{
                let src = &$v[rows.clone()];
                let size = target.size();
                if big_endian {
                    for (rec, x) in out.chunks_exact_mut(stride).zip(src) {
                        rec[offset..offset + size].copy_from_slice(&x.to_be_bytes());
                    }
                } else {
                    for (rec, x) in out.chunks_exact_mut(stride).zip(src) {
                        rec[offset..offset + size].copy_from_slice(&x.to_le_bytes());
                    }
                }
                return Ok(());
            }};
        }
        if self.scalar_type() == target {
            match self {
                ColView::I8(v) => same!(v),
                ColView::U8(v) => same!(v),
                ColView::I16(v) => same!(v),
                ColView::U16(v) => same!(v),
                ColView::I32(v) => same!(v),
                ColView::U32(v) => same!(v),
                ColView::I64(v) => same!(v),
                ColView::U64(v) => same!(v),
                ColView::F32(v) => same!(v),
                ColView::F64(v) => same!(v),
            }
        }
        let size = target.size();
        for (k, rec) in out.chunks_exact_mut(stride).take(rows.len()).enumerate() {
            let i = rows.start + k;
            if !put_num(
                &mut rec[offset..offset + size],
                target,
                self.num(i),
                big_endian,
            ) {
                return Err(i);
            }
        }
        Ok(())
    }
}

/// Writes `n` as type `t` into `dst` (exactly `t.size()` bytes). `false`
/// if `n` is not exactly representable in `t` (floats accept any value).
pub(crate) fn put_num(dst: &mut [u8], t: ScalarType, n: Num, big_endian: bool) -> bool {
    macro_rules! put_int {
        ($t:ty) => {
            match n.to_int().and_then(|i| <$t>::try_from(i).ok()) {
                Some(x) => {
                    dst.copy_from_slice(&if big_endian {
                        x.to_be_bytes()
                    } else {
                        x.to_le_bytes()
                    });
                    true
                }
                None => false,
            }
        };
    }
    match t {
        ScalarType::I8 => put_int!(i8),
        ScalarType::U8 => put_int!(u8),
        ScalarType::I16 => put_int!(i16),
        ScalarType::U16 => put_int!(u16),
        ScalarType::I32 => put_int!(i32),
        ScalarType::U32 => put_int!(u32),
        ScalarType::I64 => put_int!(i64),
        ScalarType::U64 => put_int!(u64),
        ScalarType::F32 => {
            let x = n.to_f64() as f32;
            dst.copy_from_slice(&if big_endian {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            });
            true
        }
        ScalarType::F64 => {
            let x = n.to_f64();
            dst.copy_from_slice(&if big_endian {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            });
            true
        }
    }
}

/// Reads a value of type `t` from `src` (exactly `t.size()` bytes).
pub(crate) fn get_num(src: &[u8], t: ScalarType, big_endian: bool) -> Num {
    macro_rules! get {
        ($t:ty) => {{
            let mut b = [0u8; std::mem::size_of::<$t>()];
            b.copy_from_slice(src);
            if big_endian {
                <$t>::from_be_bytes(b)
            } else {
                <$t>::from_le_bytes(b)
            }
        }};
    }
    match t {
        ScalarType::I8 => Num::I(get!(i8) as i128),
        ScalarType::U8 => Num::I(get!(u8) as i128),
        ScalarType::I16 => Num::I(get!(i16) as i128),
        ScalarType::U16 => Num::I(get!(u16) as i128),
        ScalarType::I32 => Num::I(get!(i32) as i128),
        ScalarType::U32 => Num::I(get!(u32) as i128),
        ScalarType::I64 => Num::I(get!(i64) as i128),
        ScalarType::U64 => Num::I(get!(u64) as i128),
        ScalarType::F32 => Num::F(get!(f32) as f64),
        ScalarType::F64 => Num::F(get!(f64)),
    }
}

/// Decodes `n` values of type `t` at byte `offset` of each `stride`-byte
/// record of `bytes` (which must hold at least `n * stride` bytes).
pub(crate) fn decode_strided(
    bytes: &[u8],
    n: usize,
    stride: usize,
    offset: usize,
    t: ScalarType,
    big_endian: bool,
) -> ColumnData {
    macro_rules! dec {
        ($variant:ident, $t:ty) => {{
            const S: usize = std::mem::size_of::<$t>();
            let recs = bytes[..n * stride].chunks_exact(stride);
            let v: Vec<$t> = if big_endian {
                recs.map(|r| {
                    let mut b = [0u8; S];
                    b.copy_from_slice(&r[offset..offset + S]);
                    <$t>::from_be_bytes(b)
                })
                .collect()
            } else {
                recs.map(|r| {
                    let mut b = [0u8; S];
                    b.copy_from_slice(&r[offset..offset + S]);
                    <$t>::from_le_bytes(b)
                })
                .collect()
            };
            ColumnData::$variant(v)
        }};
    }
    match t {
        ScalarType::I8 => dec!(I8, i8),
        ScalarType::U8 => dec!(U8, u8),
        ScalarType::I16 => dec!(I16, i16),
        ScalarType::U16 => dec!(U16, u16),
        ScalarType::I32 => dec!(I32, i32),
        ScalarType::U32 => dec!(U32, u32),
        ScalarType::I64 => dec!(I64, i64),
        ScalarType::U64 => dec!(U64, u64),
        ScalarType::F32 => dec!(F32, f32),
        ScalarType::F64 => dec!(F64, f64),
    }
}

fn push_int(out: &mut String, v: i128) {
    let _ = write!(out, "{v}");
}

/// Shortest text that parses back to exactly `v`; exponent notation for
/// very large or very small magnitudes.
pub(crate) fn fmt_f64(v: f64, out: &mut String) {
    let a = v.abs();
    if v != 0.0 && a.is_finite() && !(1e-5..1e16).contains(&a) {
        let _ = write!(out, "{v:e}");
    } else {
        let _ = write!(out, "{v}");
    }
}

/// Like [`fmt_f64`] for `f32`.
pub(crate) fn fmt_f32(v: f32, out: &mut String) {
    let a = v.abs();
    if v != 0.0 && a.is_finite() && !(1e-5..1e16).contains(&a) {
        let _ = write!(out, "{v:e}");
    } else {
        let _ = write!(out, "{v}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_text_round_trips() {
        for v in [0.1, 1.0 / 3.0, 1e-300, 6.02e23, -0.0, 123456.789, 1e16] {
            let mut s = String::new();
            fmt_f64(v, &mut s);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
    }

    #[test]
    fn exact_conversions() {
        let mut c = ColumnData::U8(vec![]);
        assert!(c.push_num(Num::F(255.0)));
        assert!(!c.push_num(Num::F(256.0)));
        assert!(!c.push_num(Num::F(1.5)));
        assert!(!c.push_num(Num::I(-1)));
        assert!(!c.push_num(Num::F(f64::NAN)));
        assert_eq!(c, ColumnData::U8(vec![255]));
    }
}
