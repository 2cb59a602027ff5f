//! The PLY header: its parse ([`parse_header`]; [`read_header`] for a
//! file read line by line), the declarations it holds ([`Encoding`],
//! [`Element`], [`PropDef`]) and [`PlyData`]: everything of a file but the
//! vertex positions, the vertex properties decoded into columns ([`VCol`]).

use crate::io::column::{Col, ColView, ColumnData, ScalarType};
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

/// A PLY body encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

impl Encoding {
    pub(super) fn name(self) -> &'static str {
        match self {
            Encoding::Ascii => "ascii",
            Encoding::BinaryLe => "binary_little_endian",
            Encoding::BinaryBe => "binary_big_endian",
        }
    }
}

/// A header line that is kept in order.
#[derive(Clone, Debug)]
pub(super) enum HeaderItem {
    Comment(String),
    ObjInfo(String),
    Element(usize),
}

/// A property declaration, with the type spellings of the input.
#[derive(Clone, Debug)]
pub(super) struct PropDef {
    pub(super) name: String,
    pub(super) kind: PropKind,
}

#[derive(Clone, Debug)]
pub(super) enum PropKind {
    Scalar(ScalarType, String),
    List {
        count: ScalarType,
        count_name: String,
        item: ScalarType,
        item_name: String,
    },
}

impl PropKind {
    /// The type as declared: `float`, `list uchar int`, ...
    pub(super) fn spelling(&self) -> String {
        match self {
            PropKind::Scalar(_, name) => name.clone(),
            PropKind::List {
                count_name,
                item_name,
                ..
            } => format!("list {count_name} {item_name}"),
        }
    }
}

/// An element declaration plus, for elements other than `vertex`, its body.
#[derive(Clone, Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: usize,
    pub(super) props: Vec<PropDef>,
    pub(super) body: Vec<u8>,
}

/// The decoded values of one vertex property.
#[derive(Clone, Debug)]
pub(super) enum VCol {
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
    pub(super) encoding: Encoding,
    pub(super) version: String,
    pub(super) header: Vec<HeaderItem>,
    pub(super) elements: Vec<Element>,
    pub(super) vertex: usize,
    /// One per property of the vertex element, in order.
    pub(super) vcols: Vec<VCol>,
}

impl PlyData {
    pub(super) fn vprops(&self) -> &[PropDef] {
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

pub(super) fn malformed(path: &Path, what: impl Into<String>) -> Error {
    Error::malformed(path, what)
}

/// Parses the header; returns the data (bodies empty) and the body offset.
pub(super) fn parse_header(path: &Path, bytes: &[u8]) -> Result<(PlyData, usize)> {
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
            // Empty: the body's readers lay out their own columns
            // (`empty_vcols`), and a header read only for its counts or
            // names must not reserve memory (16 M rows a column were 128 MiB
            // each of address space, which `prlimit --data` counts: a
            // 20 M-point PLY of nine doubles aborted under a 1.25 GiB limit).
            (PropKind::Scalar(t, _), None) => VCol::Scalar(ColumnData::with_capacity(*t, 0)),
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

/// The header of a PLY file read up to `end_header` (or 64 MiB, or the
/// end), parsed; the number of header lines; and a reader at the start of
/// the body (for the streamed passes, which read the file line by line).
pub(super) fn read_header(path: &Path) -> Result<(PlyData, usize, BufReader<File>)> {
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

/// The record length of an element without list properties.
pub(super) fn fixed_stride(props: &[PropDef]) -> Option<usize> {
    props
        .iter()
        .map(|p| match p.kind {
            PropKind::Scalar(t, _) => Some(t.size()),
            PropKind::List { .. } => None,
        })
        .sum()
}

/// Empty columns of the vertex properties, for `m` rows.
pub(super) fn empty_vcols(data: &PlyData, m: usize) -> Vec<VCol> {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A header read for its counts or names holds no room for the body:
    /// the columns of a 20 M-vertex file with six more doubles were 768 MiB
    /// of address space, which `prlimit --data` counts (the run aborted).
    #[test]
    fn a_header_reserves_nothing_for_the_body() {
        let head = "ply\nformat binary_little_endian 1.0\nelement vertex 20000000\n\
                    property double x\nproperty double y\nproperty double z\n\
                    property double gt_x\nproperty double gt_y\nproperty double gt_z\n\
                    property float intensity\nproperty uchar label\nend_header\n";
        let (data, body) = parse_header(Path::new("big.ply"), head.as_bytes()).unwrap();
        assert_eq!(body, head.len());
        let scalars: Vec<&ColumnData> = data
            .vcols
            .iter()
            .filter_map(|c| match c {
                VCol::Scalar(c) => Some(c),
                _ => None,
            })
            .collect();
        assert_eq!(scalars.len(), 5);
        for c in scalars {
            assert_eq!(c.capacity(), 0);
        }
    }
}
