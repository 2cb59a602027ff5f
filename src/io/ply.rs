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
//! column over fixed strides from the file read into memory in one go.

use super::column::{decode_strided, get_num, put_num, Col, ColView, ColumnData, Num, ScalarType};
use super::{unfit_value, write_err, NewFields};
use crate::{Error, Result};
use rayon::prelude::*;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

/// A PLY body encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

impl Encoding {
    fn name(self) -> &'static str {
        match self {
            Encoding::Ascii => "ascii",
            Encoding::BinaryLe => "binary_little_endian",
            Encoding::BinaryBe => "binary_big_endian",
        }
    }
}

/// A header line that is kept in order.
#[derive(Clone, Debug)]
pub(crate) enum HeaderItem {
    Comment(String),
    ObjInfo(String),
    Element(usize),
}

/// A property declaration, with the type spellings of the input.
#[derive(Clone, Debug)]
pub(crate) struct PropDef {
    name: String,
    kind: PropKind,
}

#[derive(Clone, Debug)]
enum PropKind {
    Scalar(ScalarType, String),
    List {
        count: ScalarType,
        count_name: String,
        item: ScalarType,
        item_name: String,
    },
}

/// An element declaration plus, for elements other than `vertex`, its body.
#[derive(Clone, Debug)]
pub(crate) struct Element {
    name: String,
    count: usize,
    props: Vec<PropDef>,
    body: Vec<u8>,
}

/// The decoded values of one vertex property.
#[derive(Clone, Debug)]
enum VCol {
    Pos(usize),
    Scalar(ColumnData),
    List {
        /// `starts[i]..starts[i + 1]` are the items of vertex `i`.
        starts: Vec<usize>,
        items: ColumnData,
    },
}

/// Everything of a PLY file except the vertex positions.
#[derive(Clone, Debug)]
pub(crate) struct PlyData {
    encoding: Encoding,
    version: String,
    header: Vec<HeaderItem>,
    elements: Vec<Element>,
    vertex: usize,
    /// One per property of the vertex element, in order.
    vcols: Vec<VCol>,
}

impl PlyData {
    fn vprops(&self) -> &[PropDef] {
        &self.elements[self.vertex].props
    }

    fn find(&self, name: &str) -> Option<usize> {
        self.vprops().iter().position(|p| p.name == name)
    }

    pub(crate) fn has_scalar(&self, name: &str) -> bool {
        self.find(name).is_some()
    }

    pub(crate) fn scalar(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.find(name)?;
        match &self.vcols[i] {
            VCol::Scalar(c) => Some(c.view().to_f64_vec()),
            _ => None,
        }
    }

    pub(crate) fn scalar_names(&self) -> Vec<String> {
        self.vprops()
            .iter()
            .zip(&self.vcols)
            .filter(|(_, c)| matches!(c, VCol::Scalar(_)))
            .map(|(p, _)| p.name.clone())
            .collect()
    }

    /// Replaces a property's values, in its own type. `None` if the vertex
    /// element has no property `name`.
    pub(crate) fn set_scalar(&mut self, name: &str, values: &[f64]) -> Option<Result<(), String>> {
        let i = self.find(name)?;
        let ty = self.vprops()[i].kind.clone();
        Some(match &mut self.vcols[i] {
            VCol::Scalar(c) => {
                let t = c.scalar_type();
                match ColumnData::convert_from(t, ColView::F64(values)) {
                    Ok(new) => {
                        *c = new;
                        Ok(())
                    }
                    Err(k) => Err(format!(
                        "value {} of point {k} cannot be stored exactly as the PLY property's type {}",
                        values[k],
                        t.ply_name()
                    )),
                }
            }
            _ => Err(format!(
                "the PLY vertex property is not a scalar ({:?}) and cannot be replaced",
                ty
            )),
        })
    }

    /// Scalar vertex properties as columns.
    pub(crate) fn export(&self) -> Vec<(String, Col<'_>)> {
        self.vprops()
            .iter()
            .zip(&self.vcols)
            .filter_map(|(p, c)| match c {
                VCol::Scalar(c) => Some((p.name.clone(), Col::Borrowed(c.view()))),
                _ => None,
            })
            .collect()
    }
}

fn malformed(path: &Path, what: impl Into<String>) -> Error {
    Error::malformed(path, what)
}

/// Parses the header; returns the data (bodies empty) and the body offset.
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(PlyData, usize)> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut encoding = None;
    let mut version = String::new();
    let mut header = Vec::new();
    let mut elements: Vec<Element> = Vec::new();
    let mut ended = false;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |k| pos + k);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        line_no += 1;
        let line = String::from_utf8_lossy(raw);
        let line = line.trim_end_matches('\r');
        if line_no == 1 {
            if line.trim() != "ply" {
                return Err(malformed(
                    path,
                    "not a PLY file: expected 'ply' as the first line",
                ));
            }
            continue;
        }
        let mut toks = line.split_ascii_whitespace();
        let keyword = match toks.next() {
            Some(k) => k,
            None => continue,
        };
        let toks: Vec<&str> = toks.collect();
        let bad = |expected: &str| {
            malformed(
                path,
                format!("PLY header line {line_no}: expected '{expected}', found '{line}'"),
            )
        };
        match keyword {
            "format" => {
                if toks.len() != 2 {
                    return Err(bad(
                        "format ascii|binary_little_endian|binary_big_endian <version>",
                    ));
                }
                encoding = Some(match toks[0] {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinaryLe,
                    "binary_big_endian" => Encoding::BinaryBe,
                    _ => {
                        return Err(bad(
                            "format ascii|binary_little_endian|binary_big_endian <version>",
                        ))
                    }
                });
                version = toks[1].to_string();
            }
            "comment" | "obj_info" => {
                let rest = line.trim_start()[keyword.len()..].to_string();
                let rest = rest.strip_prefix([' ', '\t']).unwrap_or(&rest).to_string();
                header.push(if keyword == "comment" {
                    HeaderItem::Comment(rest)
                } else {
                    HeaderItem::ObjInfo(rest)
                });
            }
            "element" => {
                if toks.len() != 2 {
                    return Err(bad("element <name> <count>"));
                }
                let count: usize = toks[1]
                    .parse()
                    .map_err(|_| bad("element <name> <count> with a non-negative integer count"))?;
                header.push(HeaderItem::Element(elements.len()));
                elements.push(Element {
                    name: toks[0].to_string(),
                    count,
                    props: Vec::new(),
                    body: Vec::new(),
                });
            }
            "property" => {
                let type_of = |s: &str| {
                    ScalarType::from_ply_name(s).ok_or_else(|| {
                        malformed(
                            path,
                            format!(
                                "PLY header line {line_no}: expected a type (char, uchar, short, \
                                 ushort, int, uint, float, double, int8, uint8, int16, uint16, \
                                 int32, uint32, float32, float64), found '{s}'"
                            ),
                        )
                    })
                };
                let kind_name = if toks.first() == Some(&"list") {
                    if toks.len() != 4 {
                        return Err(bad("property list <count type> <item type> <name>"));
                    }
                    let count = type_of(toks[1])?;
                    if count.is_float() {
                        return Err(bad("property list <integer count type> <item type> <name>"));
                    }
                    (
                        PropKind::List {
                            count,
                            count_name: toks[1].to_string(),
                            item: type_of(toks[2])?,
                            item_name: toks[2].to_string(),
                        },
                        toks[3],
                    )
                } else {
                    if toks.len() != 2 {
                        return Err(bad("property <type> <name>"));
                    }
                    (
                        PropKind::Scalar(type_of(toks[0])?, toks[0].to_string()),
                        toks[1],
                    )
                };
                let el = elements.last_mut().ok_or_else(|| {
                    malformed(
                        path,
                        format!(
                            "PLY header line {line_no}: expected 'element <name> <count>' before \
                             the first property"
                        ),
                    )
                })?;
                el.props.push(PropDef {
                    name: kind_name.1.to_string(),
                    kind: kind_name.0,
                });
            }
            "end_header" => {
                ended = true;
                break;
            }
            _ => {
                return Err(bad(
                    "format, comment, obj_info, element, property or end_header",
                ))
            }
        }
    }
    if !ended {
        return Err(malformed(
            path,
            "PLY header: expected 'end_header' before the end of the file",
        ));
    }
    let encoding = encoding.ok_or_else(|| {
        malformed(
            path,
            "PLY header: expected a 'format ascii|binary_little_endian|binary_big_endian 1.0' line",
        )
    })?;
    let vertex = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| malformed(path, "PLY header: expected an 'element vertex <count>'"))?;
    let mut vcols = Vec::new();
    let n = elements[vertex].count;
    for p in &elements[vertex].props {
        let axis = match p.name.as_str() {
            "x" => Some(0),
            "y" => Some(1),
            "z" => Some(2),
            _ => None,
        };
        vcols.push(match (&p.kind, axis) {
            (PropKind::Scalar(t, _), Some(a)) => {
                if !t.is_float() {
                    return Err(Error::Unsupported {
                        path: path.to_path_buf(),
                        what: format!(
                            "vertex property '{}' has type {}; only float and double coordinates \
                             are supported",
                            p.name,
                            t.ply_name()
                        ),
                    });
                }
                VCol::Pos(a)
            }
            (PropKind::List { .. }, Some(_)) => {
                return Err(malformed(
                    path,
                    format!("PLY header: vertex property '{}' must be a scalar", p.name),
                ))
            }
            (PropKind::Scalar(t, _), None) => {
                VCol::Scalar(ColumnData::with_capacity(*t, n.min(1 << 24)))
            }
            (PropKind::List { item, .. }, None) => VCol::List {
                starts: vec![0],
                items: ColumnData::with_capacity(*item, 0),
            },
        });
    }
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        if !vcols.iter().any(|c| matches!(c, VCol::Pos(b) if *b == a)) {
            return Err(malformed(
                path,
                format!("PLY header: expected a 'property float|double {name}' in element vertex"),
            ));
        }
    }
    Ok((
        PlyData {
            encoding,
            version,
            header,
            elements,
            vertex,
            vcols,
        },
        pos,
    ))
}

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
        Encoding::Ascii => read_ascii(path, bytes, body, &mut data)?,
        Encoding::BinaryLe | Encoding::BinaryBe => read_binary(path, bytes, body, &mut data)?,
    };
    Ok((positions, data))
}

/// Records per parallel task of the positions' decoding.
const DECODE_CHUNK: usize = 16_384;

fn truncated(path: &Path, element: &str, need: usize, at: usize, have: usize) -> Error {
    malformed(
        path,
        format!(
            "PLY body truncated: element '{element}' needs {need} more bytes at offset {at}, but \
             the file ends at {have}"
        ),
    )
}

fn fixed_stride(props: &[PropDef]) -> Option<usize> {
    props
        .iter()
        .map(|p| match p.kind {
            PropKind::Scalar(t, _) => Some(t.size()),
            PropKind::List { .. } => None,
        })
        .sum()
}

fn read_binary(
    path: &Path,
    bytes: &[u8],
    mut pos: usize,
    data: &mut PlyData,
) -> Result<Vec<[f64; 3]>> {
    let be = data.encoding == Encoding::BinaryBe;
    let mut positions = Vec::new();
    for ei in 0..data.elements.len() {
        let el = &data.elements[ei];
        let n = el.count;
        if let Some(stride) = fixed_stride(&el.props) {
            let len = n
                .checked_mul(stride)
                .filter(|&l| l <= bytes.len() - pos)
                .ok_or_else(|| {
                    truncated(path, &el.name, n.saturating_mul(stride), pos, bytes.len())
                })?;
            let block = &bytes[pos..pos + len];
            if ei == data.vertex {
                positions = vec![[0.0f64; 3]; n];
                // Each property's type and offset in the record.
                let fields: Vec<(ScalarType, usize)> = el
                    .props
                    .iter()
                    .scan(0, |off, p| {
                        let PropKind::Scalar(t, _) = p.kind else {
                            unreachable!("fixed stride implies scalars")
                        };
                        *off += t.size();
                        Some((t, *off - t.size()))
                    })
                    .collect();
                let axes: Vec<(usize, ScalarType, usize)> = (data.vcols.iter().zip(&fields))
                    .filter_map(|(col, &(t, off))| match col {
                        VCol::Pos(a) => Some((*a, t, off)),
                        _ => None,
                    })
                    .collect();
                // The positions by blocks of records and every other
                // property by column, in parallel: each pass over the body
                // reads all of it (a record is longer than a cache line).
                rayon::join(
                    || {
                        positions
                            .par_chunks_mut(DECODE_CHUNK)
                            .zip(block.par_chunks(DECODE_CHUNK * stride))
                            .for_each(|(p, b)| {
                                for &(a, t, off) in &axes {
                                    decode_axis(b, stride, off, t, be, a, p);
                                }
                            })
                    },
                    || {
                        data.vcols
                            .par_iter_mut()
                            .zip(&fields)
                            .for_each(|(col, &(t, off))| {
                                if let VCol::Scalar(c) = col {
                                    *c = decode_strided(block, n, stride, off, t, be);
                                }
                            })
                    },
                );
            } else {
                data.elements[ei].body = block.to_vec();
            }
            pos += len;
        } else if ei == data.vertex {
            positions = Vec::with_capacity(n.min(1 << 24));
            let props = data.elements[ei].props.clone();
            for _ in 0..n {
                let mut p = [0.0f64; 3];
                for (prop, col) in props.iter().zip(data.vcols.iter_mut()) {
                    match (&prop.kind, col) {
                        (PropKind::Scalar(t, _), VCol::Pos(a)) => {
                            p[*a] = take(path, bytes, &mut pos, *t, be, &prop.name)?.to_f64();
                        }
                        (PropKind::Scalar(t, _), VCol::Scalar(c)) => {
                            c.push_num(take(path, bytes, &mut pos, *t, be, &prop.name)?);
                        }
                        (PropKind::List { count, item, .. }, VCol::List { starts, items }) => {
                            let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                            for _ in 0..k {
                                items.push_num(take(path, bytes, &mut pos, *item, be, &prop.name)?);
                            }
                            starts.push(items.len());
                        }
                        _ => unreachable!("vertex columns match their declarations"),
                    }
                }
                positions.push(p);
            }
        } else {
            let start = pos;
            let el = &data.elements[ei];
            for _ in 0..n {
                for prop in &el.props {
                    match prop.kind {
                        PropKind::Scalar(t, _) => skip(path, bytes, &mut pos, t.size(), &el.name)?,
                        PropKind::List { count, item, .. } => {
                            let k = list_len(path, bytes, &mut pos, count, be, &el.name)?;
                            let len = k.saturating_mul(item.size());
                            skip(path, bytes, &mut pos, len, &el.name)?;
                        }
                    }
                }
            }
            data.elements[ei].body = bytes[start..pos].to_vec();
        }
    }
    Ok(positions)
}

fn decode_axis(
    block: &[u8],
    stride: usize,
    off: usize,
    t: ScalarType,
    be: bool,
    axis: usize,
    positions: &mut [[f64; 3]],
) {
    let recs = block.chunks_exact(stride);
    match (t, be) {
        (ScalarType::F32, false) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                p[axis] = f32::from_le_bytes([r[off], r[off + 1], r[off + 2], r[off + 3]]) as f64;
            }
        }
        (ScalarType::F32, true) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                p[axis] = f32::from_be_bytes([r[off], r[off + 1], r[off + 2], r[off + 3]]) as f64;
            }
        }
        (_, false) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                let mut b = [0u8; 8];
                b.copy_from_slice(&r[off..off + 8]);
                p[axis] = f64::from_le_bytes(b);
            }
        }
        (_, true) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                let mut b = [0u8; 8];
                b.copy_from_slice(&r[off..off + 8]);
                p[axis] = f64::from_be_bytes(b);
            }
        }
    }
}

fn skip(path: &Path, bytes: &[u8], pos: &mut usize, len: usize, element: &str) -> Result<()> {
    if len > bytes.len() - *pos {
        return Err(truncated(path, element, len, *pos, bytes.len()));
    }
    *pos += len;
    Ok(())
}

fn take(
    path: &Path,
    bytes: &[u8],
    pos: &mut usize,
    t: ScalarType,
    be: bool,
    what: &str,
) -> Result<Num> {
    let s = t.size();
    if s > bytes.len() - *pos {
        return Err(truncated(path, what, s, *pos, bytes.len()));
    }
    let v = get_num(&bytes[*pos..*pos + s], t, be);
    *pos += s;
    Ok(v)
}

fn list_len(
    path: &Path,
    bytes: &[u8],
    pos: &mut usize,
    t: ScalarType,
    be: bool,
    what: &str,
) -> Result<usize> {
    let at = *pos;
    let n = take(path, bytes, pos, t, be, what)?;
    n.to_int()
        .and_then(|i| usize::try_from(i).ok())
        .ok_or_else(|| {
            malformed(
                path,
                format!("PLY body: negative list length {n} at offset {at}"),
            )
        })
}

/// Whitespace-separated tokens over lines, tracking the line number.
struct Tokens<'a> {
    lines: std::str::Split<'a, char>,
    cur: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self) -> Option<&'a str> {
        loop {
            if let Some(t) = self.cur.next() {
                return Some(t);
            }
            let l = self.lines.next()?;
            self.line += 1;
            self.cur = l.split_ascii_whitespace();
        }
    }
}

fn read_ascii(path: &Path, bytes: &[u8], body: usize, data: &mut PlyData) -> Result<Vec<[f64; 3]>> {
    let header_lines = bytes[..body].iter().filter(|&&b| b == b'\n').count();
    let text = std::str::from_utf8(&bytes[body..]).map_err(|e| {
        let line = header_lines
            + 1
            + bytes[body..body + e.valid_up_to()]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
        malformed(
            path,
            format!("line {line}: PLY ascii body is not valid text (UTF-8)"),
        )
    })?;
    let mut toks = Tokens {
        lines: text.split('\n'),
        cur: "".split_ascii_whitespace(),
        line: header_lines,
    };
    let mut positions = Vec::new();
    for ei in 0..data.elements.len() {
        let el = data.elements[ei].clone_decl();
        let mut next = |prop: &str, inst: usize| {
            toks.next()
                .ok_or_else(|| {
                    malformed(
                        path,
                        format!(
                        "line {}: expected a value for property '{prop}' of element '{}' number \
                         {inst}, found the end of the file",
                        toks.line, el.name
                    ),
                    )
                })
                .map(|t| (t, toks.line))
        };
        let bad = |tok: &str, line: usize, t: ScalarType, prop: &str| {
            malformed(
                path,
                format!(
                    "line {line}: '{tok}' is not a valid {} (property '{prop}' of element '{}')",
                    t.ply_name(),
                    el.name
                ),
            )
        };
        if ei == data.vertex {
            positions = Vec::with_capacity(el.count.min(1 << 24));
            for i in 0..el.count {
                let mut p = [0.0f64; 3];
                for (prop, col) in el.props.iter().zip(data.vcols.iter_mut()) {
                    match (&prop.kind, col) {
                        (PropKind::Scalar(t, _), VCol::Pos(a)) => {
                            let (tok, line) = next(&prop.name, i)?;
                            // By the declared type: a `float` is an f32, as in binary files.
                            let v = if *t == ScalarType::F32 {
                                tok.parse::<f32>().map(f64::from)
                            } else {
                                tok.parse::<f64>()
                            };
                            p[*a] = v.map_err(|_| bad(tok, line, *t, &prop.name))?;
                        }
                        (PropKind::Scalar(t, _), VCol::Scalar(c)) => {
                            let (tok, line) = next(&prop.name, i)?;
                            if !c.push_text(tok) {
                                return Err(bad(tok, line, *t, &prop.name));
                            }
                        }
                        (PropKind::List { count, item, .. }, VCol::List { starts, items }) => {
                            let (tok, line) = next(&prop.name, i)?;
                            let k: usize = tok
                                .parse()
                                .map_err(|_| bad(tok, line, *count, &prop.name))?;
                            for _ in 0..k {
                                let (tok, line) = next(&prop.name, i)?;
                                if !items.push_text(tok) {
                                    return Err(bad(tok, line, *item, &prop.name));
                                }
                            }
                            starts.push(items.len());
                        }
                        _ => unreachable!("vertex columns match their declarations"),
                    }
                }
                positions.push(p);
            }
        } else {
            let mut out = String::new();
            for i in 0..el.count {
                let mut first = true;
                let mut put = |tok: &str, out: &mut String| {
                    if !first {
                        out.push(' ');
                    }
                    first = false;
                    out.push_str(tok);
                };
                for prop in &el.props {
                    match &prop.kind {
                        PropKind::Scalar(..) => {
                            let (tok, _) = next(&prop.name, i)?;
                            put(tok, &mut out);
                        }
                        PropKind::List { count, .. } => {
                            let (tok, line) = next(&prop.name, i)?;
                            let k: usize = tok
                                .parse()
                                .map_err(|_| bad(tok, line, *count, &prop.name))?;
                            put(tok, &mut out);
                            for _ in 0..k {
                                let (tok, _) = next(&prop.name, i)?;
                                put(tok, &mut out);
                            }
                        }
                    }
                }
                out.push('\n');
            }
            data.elements[ei].body = out.into_bytes();
        }
    }
    Ok(positions)
}

impl Element {
    /// The declaration without the body.
    fn clone_decl(&self) -> Element {
        Element {
            name: self.name.clone(),
            count: self.count,
            props: self.props.clone(),
            body: Vec::new(),
        }
    }
}

/// One vertex property to write.
struct OutProp<'a> {
    name: String,
    kind: OutKind<'a>,
}

enum OutKind<'a> {
    Pos(usize, ScalarType, String),
    Scalar(ScalarType, String, ColView<'a>),
    List {
        count: ScalarType,
        count_name: String,
        item: ScalarType,
        item_name: String,
        starts: &'a [usize],
        items: ColView<'a>,
    },
}

/// The type an appended column is written with: its own, but 64-bit
/// integers that fit in 32 bits are written as `int`/`uint` (PLY has no
/// standard 64-bit types).
fn appended_type(v: ColView<'_>) -> ScalarType {
    match v {
        ColView::U64(s) if s.iter().all(|&x| x <= u32::MAX as u64) => ScalarType::U32,
        ColView::I64(s) if s.iter().all(|&x| i32::try_from(x).is_ok()) => ScalarType::I32,
        _ => v.scalar_type(),
    }
}

fn appended<'a>(name: &str, col: &'a Col<'a>, t: Option<ScalarType>) -> OutProp<'a> {
    let v = col.view();
    let t = t.unwrap_or_else(|| appended_type(v));
    OutProp {
        name: name.to_string(),
        kind: OutKind::Scalar(t, t.ply_name().to_string(), v),
    }
}

/// The vertex properties of a same-format write: the input's (positions
/// new, replaced fields from `nf.overrides`), then `nf.appended`, typed by
/// `types` when given (a streamed write types them over all points), else
/// by their values.
fn same_props<'a>(
    path: &Path,
    vprops: &'a [PropDef],
    vcols: &'a [VCol],
    nf: &'a NewFields<'a>,
    types: Option<&[ScalarType]>,
) -> Result<Vec<OutProp<'a>>> {
    let mut props = Vec::new();
    for (p, c) in vprops.iter().zip(vcols) {
        let over = nf.overrides.iter().find(|(n, _)| *n == p.name);
        let kind = match (&p.kind, c) {
            (PropKind::Scalar(t, tn), VCol::Pos(a)) => OutKind::Pos(*a, *t, tn.clone()),
            (PropKind::Scalar(t, tn), VCol::Scalar(c)) => OutKind::Scalar(
                *t,
                tn.clone(),
                over.map_or_else(|| c.view(), |(_, o)| o.view()),
            ),
            (
                PropKind::List {
                    count,
                    count_name,
                    item,
                    item_name,
                },
                VCol::List { starts, items },
            ) => {
                if over.is_some() {
                    return Err(Error::InvalidParameter {
                        name: "extras",
                        what: format!(
                            "{}: vertex property '{}' is a list and cannot be replaced",
                            path.display(),
                            p.name
                        ),
                    });
                }
                OutKind::List {
                    count: *count,
                    count_name: count_name.clone(),
                    item: *item,
                    item_name: item_name.clone(),
                    starts,
                    items: items.view(),
                }
            }
            _ => unreachable!("vertex columns match their declarations"),
        };
        props.push(OutProp {
            name: p.name.clone(),
            kind,
        });
    }
    for (k, (name, col)) in nf.appended.iter().enumerate() {
        props.push(appended(name, col, types.and_then(|t| t.get(k).copied())));
    }
    Ok(props)
}

/// Writes a PLY read from a PLY file back with new positions.
pub(crate) fn write_same(
    file: File,
    path: &Path,
    data: &PlyData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
) -> Result<File> {
    let props = same_props(path, data.vprops(), &data.vcols, nf, None)?;
    write_ply(
        file,
        path,
        data.encoding,
        &data.version,
        &data.header,
        &data.elements,
        data.vertex,
        &props,
        positions,
    )
}

/// Writes a PLY from another format's set: binary little endian, double
/// coordinates, every field as a property of its type.
pub(crate) fn write_cross(
    file: File,
    path: &Path,
    positions: &[[f64; 3]],
    fields: &[(String, Col<'_>)],
) -> Result<File> {
    let mut props = Vec::new();
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        props.push(OutProp {
            name: name.to_string(),
            kind: OutKind::Pos(a, ScalarType::F64, "double".into()),
        });
    }
    for (name, col) in fields {
        props.push(appended(name, col, None));
    }
    let elements = [Element {
        name: "vertex".into(),
        count: positions.len(),
        props: Vec::new(),
        body: Vec::new(),
    }];
    write_ply(
        file,
        path,
        Encoding::BinaryLe,
        "1.0",
        &[HeaderItem::Element(0)],
        &elements,
        0,
        &props,
        positions,
    )
}

/// The header text of a write: `n` vertices with properties `props`.
fn header_text(
    encoding: Encoding,
    version: &str,
    header: &[HeaderItem],
    elements: &[Element],
    vertex: usize,
    props: &[OutProp<'_>],
    n: usize,
) -> String {
    let mut h = format!("ply\nformat {} {}\n", encoding.name(), version);
    for item in header {
        match item {
            HeaderItem::Comment(c) if c.is_empty() => h.push_str("comment\n"),
            HeaderItem::Comment(c) => h.push_str(&format!("comment {c}\n")),
            HeaderItem::ObjInfo(c) => h.push_str(&format!("obj_info {c}\n")),
            HeaderItem::Element(i) if *i == vertex => {
                h.push_str(&format!("element vertex {n}\n"));
                for p in props {
                    match &p.kind {
                        OutKind::Pos(_, _, tn) | OutKind::Scalar(_, tn, _) => {
                            h.push_str(&format!("property {tn} {}\n", p.name))
                        }
                        OutKind::List {
                            count_name,
                            item_name,
                            ..
                        } => h.push_str(&format!(
                            "property list {count_name} {item_name} {}\n",
                            p.name
                        )),
                    }
                }
            }
            HeaderItem::Element(i) => {
                let el = &elements[*i];
                h.push_str(&format!("element {} {}\n", el.name, el.count));
                for p in &el.props {
                    match &p.kind {
                        PropKind::Scalar(_, tn) => {
                            h.push_str(&format!("property {tn} {}\n", p.name))
                        }
                        PropKind::List {
                            count_name,
                            item_name,
                            ..
                        } => h.push_str(&format!(
                            "property list {count_name} {item_name} {}\n",
                            p.name
                        )),
                    }
                }
            }
        }
    }
    h.push_str("end_header\n");
    h
}

/// Writes vertices (`positions` and the columns of `props`, rows from 0);
/// `base` is the index of the first, for error messages.
fn write_vertices(
    out: &mut impl Write,
    path: &Path,
    encoding: Encoding,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    base: usize,
) -> Result<()> {
    match encoding {
        Encoding::Ascii => write_vertices_ascii(out, path, props, positions, base),
        _ => write_vertices_binary(
            out,
            path,
            props,
            positions,
            encoding == Encoding::BinaryBe,
            base,
        ),
    }
}

#[allow(clippy::too_many_arguments)]
fn write_ply(
    file: File,
    path: &Path,
    encoding: Encoding,
    version: &str,
    header: &[HeaderItem],
    elements: &[Element],
    vertex: usize,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
) -> Result<File> {
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let h = header_text(
        encoding,
        version,
        header,
        elements,
        vertex,
        props,
        positions.len(),
    );
    out.write_all(h.as_bytes()).map_err(write_err(path))?;
    for item in header {
        if let HeaderItem::Element(i) = item {
            if *i == vertex {
                write_vertices(&mut out, path, encoding, props, positions, 0)?;
            } else {
                out.write_all(&elements[*i].body).map_err(write_err(path))?;
            }
        }
    }
    out.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
}

const CHUNK: usize = 1 << 16;

fn write_vertices_binary(
    out: &mut impl Write,
    path: &Path,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    be: bool,
    base: usize,
) -> Result<()> {
    let n = positions.len();
    let stride: Option<usize> = props
        .iter()
        .map(|p| match &p.kind {
            OutKind::Pos(_, t, _) | OutKind::Scalar(t, _, _) => Some(t.size()),
            OutKind::List { .. } => None,
        })
        .sum();
    if let Some(stride) = stride {
        let mut buf = vec![0u8; CHUNK.min(n.max(1)) * stride];
        let mut start = 0;
        while start < n {
            let m = CHUNK.min(n - start);
            let block = &mut buf[..m * stride];
            // Runs of records encoded in parallel; the error is the first
            // value that does not fit, in (row, property) order.
            let unfit = block
                .par_chunks_mut(ENCODE_RUN * stride)
                .enumerate()
                .filter_map(|(r, run)| {
                    let first = start + r * ENCODE_RUN;
                    let rows = first..first + run.len() / stride;
                    encode_records(props, positions, rows, run, stride, be)
                })
                .min();
            if let Some((i, pi)) = unfit {
                let p = &props[pi];
                let OutKind::Scalar(t, _, v) = &p.kind else {
                    unreachable!("only scalar columns can hold values that do not fit")
                };
                return Err(unfit_scalar(path, &p.name, *t, v, i, base));
            }
            out.write_all(block).map_err(write_err(path))?;
            start += m;
        }
        return Ok(());
    }
    // Slow path: a vertex list property.
    let mut buf = Vec::with_capacity(1 << 20);
    for (i, pos) in positions.iter().enumerate() {
        for p in props {
            match &p.kind {
                OutKind::Pos(a, t, _) => {
                    push(&mut buf, *t, Num::F(pos[*a]), be);
                }
                OutKind::Scalar(t, _, v) => {
                    if !push(&mut buf, *t, v.num(i), be) {
                        return Err(unfit_scalar(path, &p.name, *t, v, i, base));
                    }
                }
                OutKind::List {
                    count,
                    item,
                    starts,
                    items,
                    ..
                } => {
                    let (s, e) = (starts[i], starts[i + 1]);
                    if !push(&mut buf, *count, Num::I((e - s) as i128), be) {
                        return Err(unfit_value(
                            path,
                            &p.name,
                            base + i,
                            (e - s) as f64,
                            count.ply_name(),
                        ));
                    }
                    for k in s..e {
                        push(&mut buf, *item, items.num(k), be);
                    }
                }
            }
        }
        if buf.len() >= 1 << 20 {
            out.write_all(&buf).map_err(write_err(path))?;
            buf.clear();
        }
    }
    out.write_all(&buf).map_err(write_err(path))
}

/// The error for row `i` of the column `v` of property `name`, whose value
/// does not fit type `t` (the row is point `base + i` of the file).
fn unfit_scalar(
    path: &Path,
    name: &str,
    t: ScalarType,
    v: &ColView<'_>,
    i: usize,
    base: usize,
) -> Error {
    unfit_value(path, name, base + i, v.num(i).to_f64(), t.ply_name())
}

/// Records per parallel task of [`write_vertices_binary`].
const ENCODE_RUN: usize = 4096;

/// Encodes the fixed-size records of the vertices `rows` into `run`; the
/// first value that does not fit its type, as (row, property index).
fn encode_records(
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    rows: std::ops::Range<usize>,
    run: &mut [u8],
    stride: usize,
    be: bool,
) -> Option<(usize, usize)> {
    let mut off = 0;
    let mut unfit = None;
    for (pi, p) in props.iter().enumerate() {
        match &p.kind {
            OutKind::Pos(a, t, _) => {
                encode_axis(&positions[rows.clone()], *a, *t, be, run, stride, off);
                off += t.size();
            }
            OutKind::Scalar(t, _, v) => {
                if let Err(i) = v.encode_strided(*t, rows.clone(), run, stride, off, be) {
                    unfit = Some(unfit.map_or((i, pi), |u: (usize, usize)| u.min((i, pi))));
                }
                off += t.size();
            }
            OutKind::List { .. } => unreachable!("fixed stride implies scalars"),
        }
    }
    unfit
}

fn push(buf: &mut Vec<u8>, t: ScalarType, n: Num, be: bool) -> bool {
    let at = buf.len();
    buf.resize(at + t.size(), 0);
    put_num(&mut buf[at..], t, n, be)
}

fn encode_axis(
    pos: &[[f64; 3]],
    axis: usize,
    t: ScalarType,
    be: bool,
    block: &mut [u8],
    stride: usize,
    off: usize,
) {
    let recs = block.chunks_exact_mut(stride);
    match (t, be) {
        (ScalarType::F32, false) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 4].copy_from_slice(&(p[axis] as f32).to_le_bytes());
            }
        }
        (ScalarType::F32, true) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 4].copy_from_slice(&(p[axis] as f32).to_be_bytes());
            }
        }
        (_, false) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 8].copy_from_slice(&p[axis].to_le_bytes());
            }
        }
        (_, true) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 8].copy_from_slice(&p[axis].to_be_bytes());
            }
        }
    }
}

/// Formats `n` as type `t`; `false` if it does not fit exactly.
fn fmt_as(t: ScalarType, n: Num, out: &mut String) -> bool {
    use super::column::{fmt_f32, fmt_f64};
    match t {
        ScalarType::F32 => fmt_f32(n.to_f64() as f32, out),
        ScalarType::F64 => fmt_f64(n.to_f64(), out),
        _ => {
            let mut scratch = [0u8; 8];
            if !put_num(&mut scratch[..t.size()], t, n, false) {
                return false;
            }
            out.push_str(&get_num(&scratch[..t.size()], t, false).to_string());
        }
    }
    true
}

fn write_vertices_ascii(
    out: &mut impl Write,
    path: &Path,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    base: usize,
) -> Result<()> {
    let mut s = String::with_capacity(1 << 20);
    for (i, pos) in positions.iter().enumerate() {
        for (k, p) in props.iter().enumerate() {
            if k > 0 {
                s.push(' ');
            }
            match &p.kind {
                OutKind::Pos(a, t, _) => {
                    fmt_as(*t, Num::F(pos[*a]), &mut s);
                }
                OutKind::Scalar(t, _, v) => {
                    if v.scalar_type() == *t {
                        v.fmt_value(i, &mut s);
                    } else if !fmt_as(*t, v.num(i), &mut s) {
                        return Err(unfit_value(
                            path,
                            &p.name,
                            base + i,
                            v.num(i).to_f64(),
                            t.ply_name(),
                        ));
                    }
                }
                OutKind::List {
                    starts,
                    items,
                    item,
                    ..
                } => {
                    let (a, e) = (starts[i], starts[i + 1]);
                    s.push_str(&(e - a).to_string());
                    for k in a..e {
                        s.push(' ');
                        fmt_as(*item, items.num(k), &mut s);
                    }
                }
            }
        }
        s.push('\n');
        if s.len() >= 1 << 20 {
            out.write_all(s.as_bytes()).map_err(write_err(path))?;
            s.clear();
        }
    }
    out.write_all(s.as_bytes()).map_err(write_err(path))
}

// ---------------------------------------------------------------------------
// Streaming: binary PLY memory-mapped, ASCII PLY read line by line (the
// out-of-core engine's input and output pass; see `crate::io::stream`).

/// A binary PLY file, memory-mapped: positions are decoded straight from
/// the vertex records (fixed-stride records by offset, without decoding
/// the other properties), chunk by chunk, with the same arithmetic as
/// [`read`]. Pages behind the cursor are released (`madvise(DONTNEED)`):
/// they belong to the page cache, and a scan of a large file should not
/// leave all of it mapped into the process.
pub(crate) struct PlyMap {
    path: std::path::PathBuf,
    map: memmap2::Mmap,
    data: PlyData,
    /// Byte range of each element's body.
    ranges: Vec<(usize, usize)>,
    /// The vertex record length, when it has no list property.
    stride: Option<usize>,
    be: bool,
}

/// Bytes of records processed between releases of mapped pages.
const RELEASE_BYTES: usize = 64 << 20;

/// The byte ranges of the elements of a binary body, with the errors of
/// [`read_binary`] for a truncated or damaged one (the same checks, in the
/// same order).
fn binary_layout(
    path: &Path,
    bytes: &[u8],
    mut pos: usize,
    data: &PlyData,
) -> Result<Vec<(usize, usize)>> {
    let be = data.encoding == Encoding::BinaryBe;
    let mut ranges = Vec::with_capacity(data.elements.len());
    // As a run of `take`s of `size` bytes would fail: at the first that
    // does not fit.
    let skip_items = |pos: &mut usize, k: usize, size: usize, what: &str| -> Result<()> {
        let room = bytes.len() - *pos;
        match k.checked_mul(size).filter(|&l| l <= room) {
            Some(l) => {
                *pos += l;
                Ok(())
            }
            None => {
                *pos += room / size * size;
                Err(truncated(path, what, size, *pos, bytes.len()))
            }
        }
    };
    for (ei, el) in data.elements.iter().enumerate() {
        let n = el.count;
        let start = pos;
        if let Some(stride) = fixed_stride(&el.props) {
            let len = n
                .checked_mul(stride)
                .filter(|&l| l <= bytes.len() - pos)
                .ok_or_else(|| {
                    truncated(path, &el.name, n.saturating_mul(stride), pos, bytes.len())
                })?;
            pos += len;
        } else if ei == data.vertex {
            for _ in 0..n {
                for prop in &el.props {
                    match &prop.kind {
                        PropKind::Scalar(t, _) => skip_items(&mut pos, 1, t.size(), &prop.name)?,
                        PropKind::List { count, item, .. } => {
                            let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                            skip_items(&mut pos, k, item.size(), &prop.name)?;
                        }
                    }
                }
            }
        } else {
            for _ in 0..n {
                for prop in &el.props {
                    match prop.kind {
                        PropKind::Scalar(t, _) => skip(path, bytes, &mut pos, t.size(), &el.name)?,
                        PropKind::List { count, item, .. } => {
                            let k = list_len(path, bytes, &mut pos, count, be, &el.name)?;
                            let len = k.saturating_mul(item.size());
                            skip(path, bytes, &mut pos, len, &el.name)?;
                        }
                    }
                }
            }
        }
        ranges.push((start, pos));
    }
    Ok(ranges)
}

/// Empty columns of the vertex properties, for `m` rows.
fn empty_vcols(data: &PlyData, m: usize) -> Vec<VCol> {
    data.vprops()
        .iter()
        .zip(&data.vcols)
        .map(|(p, c)| match (c, &p.kind) {
            (VCol::Pos(a), _) => VCol::Pos(*a),
            (_, PropKind::Scalar(t, _)) => VCol::Scalar(ColumnData::with_capacity(*t, m)),
            (_, PropKind::List { item, .. }) => VCol::List {
                starts: vec![0],
                items: ColumnData::with_capacity(*item, 0),
            },
        })
        .collect()
}

impl PlyMap {
    /// Maps `path` if it is a binary PLY (`None` for ASCII), checking the
    /// header and the body's layout as [`read`] does.
    pub(crate) fn open(path: &Path) -> Result<Option<PlyMap>> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: a read-only map of a file we do not write; a concurrent
        // truncation by another process would be the user's doing.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        let _ = map.advise(memmap2::Advice::Sequential);
        let (data, body) = parse_header(path, &map)?;
        if data.encoding == Encoding::Ascii {
            return Ok(None);
        }
        let ranges = binary_layout(path, &map, body, &data)?;
        let stride = fixed_stride(data.vprops());
        let be = data.encoding == Encoding::BinaryBe;
        let m = PlyMap {
            path: path.to_path_buf(),
            map,
            data,
            ranges,
            stride,
            be,
        };
        m.release(0, m.map.len());
        Ok(Some(m))
    }

    /// Number of vertices.
    pub(crate) fn len(&self) -> usize {
        self.data.elements[self.data.vertex].count
    }

    fn release(&self, from: usize, to: usize) {
        let a = from / 4096 * 4096;
        if to > a {
            // SAFETY: a read-only file map: dropped pages are read again
            // from the file if touched.
            let _ = unsafe {
                self.map.unchecked_advise_range(
                    memmap2::UncheckedAdvice::DontNeed,
                    a,
                    to.min(self.map.len()) - a,
                )
            };
        }
    }

    /// Decodes the `m` vertices whose records start at byte `at`: their
    /// positions into `positions`, and when `cols` is given every other
    /// property into it (as [`read_binary`] decodes them). Returns the
    /// byte after the last record.
    fn decode(
        &self,
        at: usize,
        m: usize,
        positions: &mut Vec<[f64; 3]>,
        mut cols: Option<&mut Vec<VCol>>,
    ) -> Result<usize> {
        let (path, bytes, be) = (&self.path, &self.map[..], self.be);
        let props = self.data.vprops();
        positions.clear();
        if let Some(c) = cols.as_deref_mut() {
            *c = empty_vcols(&self.data, m);
        }
        if let Some(stride) = self.stride {
            let block = &bytes[at..at + m * stride];
            positions.resize(m, [0.0; 3]);
            let mut off = 0;
            for (k, p) in props.iter().enumerate() {
                let PropKind::Scalar(t, _) = p.kind else {
                    unreachable!("fixed stride implies scalars")
                };
                match (&self.data.vcols[k], cols.as_deref_mut()) {
                    (VCol::Pos(a), _) => decode_axis(block, stride, off, t, be, *a, positions),
                    (_, Some(c)) => {
                        c[k] = VCol::Scalar(decode_strided(block, m, stride, off, t, be))
                    }
                    _ => {}
                }
                off += t.size();
            }
            return Ok(at + m * stride);
        }
        let mut pos = at;
        for _ in 0..m {
            let mut p = [0.0f64; 3];
            for (k, prop) in props.iter().enumerate() {
                let col = cols.as_deref_mut().map(|c| &mut c[k]);
                match (&prop.kind, &self.data.vcols[k], col) {
                    (PropKind::Scalar(t, _), VCol::Pos(a), _) => {
                        p[*a] = take(path, bytes, &mut pos, *t, be, &prop.name)?.to_f64();
                    }
                    (PropKind::Scalar(t, _), _, Some(VCol::Scalar(c))) => {
                        c.push_num(take(path, bytes, &mut pos, *t, be, &prop.name)?);
                    }
                    (PropKind::Scalar(t, _), _, _) => {
                        skip(path, bytes, &mut pos, t.size(), &prop.name)?;
                    }
                    (PropKind::List { count, item, .. }, _, Some(VCol::List { starts, items })) => {
                        let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                        for _ in 0..k {
                            items.push_num(take(path, bytes, &mut pos, *item, be, &prop.name)?);
                        }
                        starts.push(items.len());
                    }
                    (PropKind::List { count, item, .. }, _, _) => {
                        let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                        skip(
                            path,
                            bytes,
                            &mut pos,
                            k.saturating_mul(item.size()),
                            &prop.name,
                        )?;
                    }
                }
            }
            positions.push(p);
        }
        Ok(pos)
    }

    /// Calls `f(start, positions)` for consecutive chunks of `chunk`
    /// vertices, in order.
    pub(crate) fn for_each_position_chunk(
        &self,
        chunk: usize,
        f: &mut super::stream::PositionSink<'_>,
    ) -> Result<()> {
        let n = self.len();
        let (mut at, end) = self.ranges[self.data.vertex];
        let mut released = at;
        let mut buf = Vec::with_capacity(chunk);
        let mut start = 0;
        while start < n {
            let m = chunk.min(n - start);
            at = self.decode(at, m, &mut buf, None)?;
            f(start as u64, &buf)?;
            start += m;
            if at - released >= RELEASE_BYTES {
                self.release(released, at);
                released = at;
            }
        }
        self.release(released, end);
        Ok(())
    }
}

use super::stream::ChunkFields;

/// Writes a PLY read from the PLY file `input` with positions `positions`
/// and the new fields of `fields`, streaming: the same bytes as
/// [`write_same`] after [`read`].
pub(crate) fn write_streamed<'a>(
    input: &Path,
    output: &Path,
    file: File,
    positions: &[[f64; 3]],
    fields: &dyn ChunkFields<'a>,
) -> Result<File> {
    let mut out = BufWriter::with_capacity(1 << 20, file);
    if let Some(map) = PlyMap::open(input)? {
        let data = &map.data;
        let n = map.len();
        if positions.len() != n {
            return Err(Error::InvalidParameter {
                name: "positions",
                what: format!("{} positions for {n} points", positions.len()),
            });
        }
        let native = |name: &str| data.has_scalar(name);
        let shape = fields.shape(&native)?;
        let types: Vec<ScalarType> = shape
            .appended
            .iter()
            .map(|(_, c)| appended_type(c.view()))
            .collect();
        let cols0 = empty_vcols(data, 0);
        let props = same_props(output, data.vprops(), &cols0, &shape, Some(&types))?;
        let h = header_text(
            data.encoding,
            &data.version,
            &data.header,
            &data.elements,
            data.vertex,
            &props,
            n,
        );
        out.write_all(h.as_bytes()).map_err(write_err(output))?;
        for (ei, &(start, end)) in map.ranges.iter().enumerate() {
            if ei != data.vertex {
                out.write_all(&map.map[start..end])
                    .map_err(write_err(output))?;
                map.release(start, end);
                continue;
            }
            let mut at = start;
            let mut released = at;
            let mut old = Vec::new();
            let mut cols = Vec::new();
            let mut i = 0;
            while i < n {
                let m = fields.chunk_points().min(n - i);
                at = map.decode(at, m, &mut old, Some(&mut cols))?;
                let nf = fields.chunk(i..i + m, &old, &native)?;
                let props = same_props(output, data.vprops(), &cols, &nf, Some(&types))?;
                write_vertices(
                    &mut out,
                    output,
                    data.encoding,
                    &props,
                    &positions[i..i + m],
                    i,
                )?;
                i += m;
                if at - released >= RELEASE_BYTES {
                    map.release(released, at);
                    released = at;
                }
            }
            map.release(released, end);
        }
    } else {
        ascii_streamed(input, output, &mut out, positions, fields)?;
    }
    out.into_inner()
        .map_err(|e| Error::io(output, e.into_error()))
}

/// The header of a PLY file read up to `end_header` (or 64 MiB, or the
/// end), parsed; and a reader at the start of the body.
fn stream_header(path: &Path) -> Result<(PlyData, usize, BufReader<File>)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut head = Vec::new();
    loop {
        let at = head.len();
        let k = r
            .read_until(b'\n', &mut head)
            .map_err(|e| Error::io(path, e))?;
        let line = String::from_utf8_lossy(&head[at..]);
        if k == 0 || line.trim_end().split_ascii_whitespace().next() == Some("end_header") {
            break;
        }
        if head.len() > 64 << 20 {
            break;
        }
    }
    let (data, body) = parse_header(path, &head)?;
    // `parse_header` stops after the end_header line: what it read is
    // exactly what was taken from the reader.
    debug_assert_eq!(body, head.len());
    let header_lines = head[..body].iter().filter(|&&b| b == b'\n').count();
    Ok((data, header_lines, r))
}

/// Tokens of a text body read line by line, split as [`Tokens`] splits a
/// whole text (`split('\n')` lines, counted, ASCII whitespace inside).
struct LineTokens<R: BufRead> {
    r: R,
    buf: Vec<u8>,
    spans: Vec<(usize, usize)>,
    next: usize,
    line: usize,
    /// A piece is still to come (`split` yields one after the last `\n`).
    more: bool,
}

impl<R: BufRead> LineTokens<R> {
    fn new(r: R, header_lines: usize) -> Self {
        LineTokens {
            r,
            buf: Vec::new(),
            spans: Vec::new(),
            next: 0,
            line: header_lines,
            more: true,
        }
    }

    /// Reads the next line; `Ok(false)` at the end. An invalid UTF-8 line
    /// is `Err(Some(line))`, a read error `Err(None)` with the error kept.
    fn fetch(&mut self, path: &Path) -> Result<bool, LineError> {
        if !self.more {
            return Ok(false);
        }
        self.buf.clear();
        let k = self
            .r
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| LineError::Io(Error::io(path, e)))?;
        if k == 0 || self.buf.last() != Some(&b'\n') {
            self.more = false;
        } else {
            self.buf.pop();
        }
        self.line += 1;
        if std::str::from_utf8(&self.buf).is_err() {
            return Err(LineError::Utf8(self.line));
        }
        self.spans.clear();
        self.next = 0;
        let mut i = 0;
        let b = &self.buf;
        while i < b.len() {
            while i < b.len() && b[i].is_ascii_whitespace() {
                i += 1;
            }
            let s = i;
            while i < b.len() && !b[i].is_ascii_whitespace() {
                i += 1;
            }
            if i > s {
                self.spans.push((s, i));
            }
        }
        Ok(true)
    }

    /// The next token and its line; `None` at the end of the text.
    fn next_token(&mut self, path: &Path) -> Result<Option<Token>, LineError> {
        loop {
            if self.next < self.spans.len() {
                self.next += 1;
                return Ok(Some((self.spans[self.next - 1], self.line)));
            }
            if !self.fetch(path)? {
                return Ok(None);
            }
        }
    }

    fn text(&self, span: (usize, usize)) -> &str {
        // Checked UTF-8 in `fetch`; split at ASCII whitespace.
        std::str::from_utf8(&self.buf[span.0..span.1]).unwrap_or("")
    }

    /// The line of the first invalid UTF-8 line left, reading to the end.
    fn rest_utf8(&mut self, path: &Path) -> Result<Option<usize>> {
        loop {
            match self.fetch(path) {
                Ok(true) => {}
                Ok(false) => return Ok(None),
                Err(LineError::Utf8(l)) => return Ok(Some(l)),
                Err(LineError::Io(e)) => return Err(e),
                Err(LineError::Parse(e)) => return Err(e),
            }
        }
    }
}

/// A token's byte span in its line, and the line number.
type Token = ((usize, usize), usize);

/// Receives `(first vertex, positions, other properties)` per chunk.
type VertexSink<'a> = dyn FnMut(usize, &[[f64; 3]], &[VCol]) -> Result<()> + 'a;

enum LineError {
    Utf8(usize),
    Io(Error),
    Parse(Error),
}

impl From<Error> for LineError {
    fn from(e: Error) -> Self {
        LineError::Parse(e)
    }
}

/// The error [`read_ascii`] gives for an invalid UTF-8 body line.
fn utf8_error(path: &Path, line: usize) -> Error {
    malformed(
        path,
        format!("line {line}: PLY ascii body is not valid text (UTF-8)"),
    )
}

/// Parses an ASCII PLY body element by element as [`read_ascii`] does:
/// vertices in chunks of `chunk` to `on_vertices(start, positions,
/// columns)` (`keep_cols`: decode the other properties too), the other
/// elements as normalised token lines to `other` when given. The errors are
/// [`read_ascii`]'s: a UTF-8 error anywhere in the body comes first (the
/// rest is read to find one).
fn ascii_body<R: BufRead>(
    path: &Path,
    data: &PlyData,
    toks: &mut LineTokens<R>,
    keep_cols: bool,
    chunk: usize,
    on_vertices: &mut VertexSink<'_>,
    mut other: Option<(&mut dyn Write, &Path)>,
) -> Result<()> {
    let r = ascii_elements(path, data, toks, keep_cols, chunk, on_vertices, &mut other);
    let first = match r {
        Ok(()) => None,
        Err(LineError::Utf8(l)) => return Err(utf8_error(path, l)),
        Err(LineError::Io(e)) => return Err(e),
        Err(LineError::Parse(e)) => Some(e),
    };
    if let Some(l) = toks.rest_utf8(path)? {
        return Err(utf8_error(path, l));
    }
    first.map_or(Ok(()), Err)
}

fn ascii_elements<R: BufRead>(
    path: &Path,
    data: &PlyData,
    toks: &mut LineTokens<R>,
    keep_cols: bool,
    chunk: usize,
    on_vertices: &mut VertexSink<'_>,
    other: &mut Option<(&mut dyn Write, &Path)>,
) -> Result<(), LineError> {
    for (ei, el) in data.elements.iter().enumerate() {
        let next = |toks: &mut LineTokens<R>, prop: &str, inst: usize| {
            toks.next_token(path)?.ok_or_else(|| {
                LineError::Parse(malformed(
                    path,
                    format!(
                        "line {}: expected a value for property '{prop}' of element '{}' number \
                         {inst}, found the end of the file",
                        toks.line, el.name
                    ),
                ))
            })
        };
        let bad = |tok: &str, line: usize, t: ScalarType, prop: &str| {
            LineError::Parse(malformed(
                path,
                format!(
                    "line {line}: '{tok}' is not a valid {} (property '{prop}' of element '{}')",
                    t.ply_name(),
                    el.name
                ),
            ))
        };
        if ei == data.vertex {
            let mut positions = Vec::with_capacity(chunk.min(el.count));
            let mut start = 0;
            while start < el.count {
                let m = chunk.min(el.count - start);
                positions.clear();
                let mut cols = empty_vcols(data, if keep_cols { m } else { 0 });
                for i in start..start + m {
                    let mut p = [0.0f64; 3];
                    for (prop, col) in el.props.iter().zip(cols.iter_mut()) {
                        match (&prop.kind, col) {
                            (PropKind::Scalar(t, _), VCol::Pos(a)) => {
                                let (s, line) = next(toks, &prop.name, i)?;
                                let tok = toks.text(s);
                                // By the declared type: a `float` is an f32, as in binary files.
                                let v = if *t == ScalarType::F32 {
                                    tok.parse::<f32>().map(f64::from)
                                } else {
                                    tok.parse::<f64>()
                                };
                                p[*a] = v.map_err(|_| bad(tok, line, *t, &prop.name))?;
                            }
                            (PropKind::Scalar(t, _), VCol::Scalar(c)) => {
                                let (s, line) = next(toks, &prop.name, i)?;
                                let tok = toks.text(s);
                                let ok = if keep_cols {
                                    c.push_text(tok)
                                } else {
                                    let mut probe = ColumnData::with_capacity(*t, 0);
                                    probe.push_text(tok)
                                };
                                if !ok {
                                    return Err(bad(tok, line, *t, &prop.name));
                                }
                            }
                            (PropKind::List { count, item, .. }, VCol::List { starts, items }) => {
                                let (s, line) = next(toks, &prop.name, i)?;
                                let tok = toks.text(s);
                                let k: usize = tok
                                    .parse()
                                    .map_err(|_| bad(tok, line, *count, &prop.name))?;
                                for _ in 0..k {
                                    let (s, line) = next(toks, &prop.name, i)?;
                                    let tok = toks.text(s);
                                    let ok = if keep_cols {
                                        items.push_text(tok)
                                    } else {
                                        let mut probe = ColumnData::with_capacity(*item, 0);
                                        probe.push_text(tok)
                                    };
                                    if !ok {
                                        return Err(bad(tok, line, *item, &prop.name));
                                    }
                                }
                                starts.push(items.len());
                            }
                            _ => unreachable!("vertex columns match their declarations"),
                        }
                    }
                    positions.push(p);
                }
                on_vertices(start, &positions, &cols)?;
                start += m;
            }
        } else {
            let mut out = String::new();
            for i in 0..el.count {
                let mut first = true;
                let mut put = |tok: &str, out: &mut String| {
                    if !first {
                        out.push(' ');
                    }
                    first = false;
                    out.push_str(tok);
                };
                for prop in &el.props {
                    match &prop.kind {
                        PropKind::Scalar(..) => {
                            let (s, _) = next(toks, &prop.name, i)?;
                            put(toks.text(s), &mut out);
                        }
                        PropKind::List { count, .. } => {
                            let (s, line) = next(toks, &prop.name, i)?;
                            let tok = toks.text(s);
                            let k: usize = tok
                                .parse()
                                .map_err(|_| bad(tok, line, *count, &prop.name))?;
                            put(tok, &mut out);
                            for _ in 0..k {
                                let (s, _) = next(toks, &prop.name, i)?;
                                put(toks.text(s), &mut out);
                            }
                        }
                    }
                }
                out.push('\n');
                if out.len() >= 1 << 20 {
                    if let Some((w, to)) = other.as_mut() {
                        w.write_all(out.as_bytes())
                            .map_err(|e| LineError::Io(Error::io(*to, e)))?;
                    }
                    out.clear();
                }
            }
            if let Some((w, to)) = other.as_mut() {
                w.write_all(out.as_bytes())
                    .map_err(|e| LineError::Io(Error::io(*to, e)))?;
            }
        }
    }
    Ok(())
}

/// Streams the positions of an ASCII PLY file in chunks, parsed and
/// checked as [`read`] parses and checks them; `f(n, positions)` with `n`
/// the vertex count. Returns the count.
pub(crate) fn ascii_positions(
    path: &Path,
    chunk: usize,
    f: &mut super::stream::PositionSink<'_>,
) -> Result<u64> {
    let (data, header_lines, r) = stream_header(path)?;
    if data.encoding != Encoding::Ascii {
        return Err(Error::InvalidParameter {
            name: "path",
            what: format!("{} is a binary PLY (map it)", path.display()),
        });
    }
    let n = data.elements[data.vertex].count as u64;
    let mut toks = LineTokens::new(r, header_lines);
    ascii_body(
        path,
        &data,
        &mut toks,
        false,
        chunk,
        &mut |_, pos, _| f(n, pos),
        None,
    )?;
    Ok(n)
}

fn ascii_streamed<'a>(
    input: &Path,
    output: &Path,
    out: &mut BufWriter<File>,
    positions: &[[f64; 3]],
    fields: &dyn ChunkFields<'a>,
) -> Result<()> {
    let (data, header_lines, r) = stream_header(input)?;
    let n = data.elements[data.vertex].count;
    if positions.len() != n {
        return Err(Error::InvalidParameter {
            name: "positions",
            what: format!("{} positions for {n} points", positions.len()),
        });
    }
    let native = |name: &str| data.has_scalar(name);
    let shape = fields.shape(&native)?;
    let types: Vec<ScalarType> = shape
        .appended
        .iter()
        .map(|(_, c)| appended_type(c.view()))
        .collect();
    let cols0 = empty_vcols(&data, 0);
    let props = same_props(output, data.vprops(), &cols0, &shape, Some(&types))?;
    let h = header_text(
        data.encoding,
        &data.version,
        &data.header,
        &data.elements,
        data.vertex,
        &props,
        n,
    );
    out.write_all(h.as_bytes()).map_err(write_err(output))?;
    let mut toks = LineTokens::new(r, header_lines);
    // Vertices and the other elements go to the same output, in order.
    let out = std::cell::RefCell::new(out);
    let mut on_vertices = |i: usize, old: &[[f64; 3]], cols: &[VCol]| -> Result<()> {
        let m = old.len();
        let nf = fields.chunk(i..i + m, old, &native)?;
        let props = same_props(output, data.vprops(), cols, &nf, Some(&types))?;
        write_vertices(
            &mut **out.borrow_mut(),
            output,
            data.encoding,
            &props,
            &positions[i..i + m],
            i,
        )
    };
    let mut sink = OutSink(&out);
    ascii_body(
        input,
        &data,
        &mut toks,
        true,
        fields.chunk_points(),
        &mut on_vertices,
        Some((&mut sink, output)),
    )
}

/// Writes to a shared output.
struct OutSink<'r, 'w>(&'r std::cell::RefCell<&'w mut BufWriter<File>>);

impl Write for OutSink<'_, '_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.borrow_mut().flush()
    }
}
