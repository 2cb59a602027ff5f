//! PLY writers: same-format ([`write_same`]: the input's header, elements
//! and property types, the positions and fields new), cross-format
//! ([`write_cross`]: binary little endian, `double` coordinates) and
//! streamed ([`write_streamed`]: [`write_same`]'s bytes, a chunk of
//! vertices at a time, from the mapped binary body or the ASCII walker).

use super::ascii::{self, BodySink, LineTokens};
use super::binary;
use super::header::{empty_vcols, read_header, Element, Encoding, HeaderItem, PlyData, VCol};
use super::map::{PlyMap, RELEASE_BYTES};
use super::props::{appended, appended_type, same_props, OutKind, OutProp};
use crate::io::column::{Col, ScalarType};
use crate::io::interface::{write_err, ChunkFields, NewFields};
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes a PLY read from a PLY file back with new positions.
pub(crate) fn write_same(
    file: File,
    path: &Path,
    data: &PlyData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
) -> Result<File> {
    let props = same_props(path, data.vprops(), &data.vcols, nf, None)?;
    write_ply(file, path, data, &props, positions)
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
    // A header of just the vertex element, whose properties are `props`.
    let data = PlyData {
        encoding: Encoding::BinaryLe,
        version: "1.0".into(),
        header: vec![HeaderItem::Element(0)],
        elements: vec![Element {
            name: "vertex".into(),
            count: positions.len(),
            props: Vec::new(),
            body: Vec::new(),
        }],
        vertex: 0,
        vcols: Vec::new(),
    };
    write_ply(file, path, &data, &props, positions)
}

/// The header text of a write of `data`'s file: its header, but `n`
/// vertices with properties `props`.
fn header_text(data: &PlyData, props: &[OutProp<'_>], n: usize) -> String {
    let mut h = format!("ply\nformat {} {}\n", data.encoding.name(), data.version);
    for item in &data.header {
        match item {
            HeaderItem::Comment(c) if c.is_empty() => h.push_str("comment\n"),
            HeaderItem::Comment(c) => h.push_str(&format!("comment {c}\n")),
            HeaderItem::ObjInfo(c) => h.push_str(&format!("obj_info {c}\n")),
            HeaderItem::Element(i) if *i == data.vertex => {
                h.push_str(&format!("element vertex {n}\n"));
                for p in props {
                    h.push_str(&format!("property {} {}\n", p.kind.spelling(), p.name));
                }
            }
            HeaderItem::Element(i) => {
                let el = &data.elements[*i];
                h.push_str(&format!("element {} {}\n", el.name, el.count));
                for p in &el.props {
                    h.push_str(&format!("property {} {}\n", p.kind.spelling(), p.name));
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
        Encoding::Ascii => ascii::write_vertices(out, path, props, positions, base),
        _ => binary::write_vertices(
            out,
            path,
            props,
            positions,
            encoding == Encoding::BinaryBe,
            base,
        ),
    }
}

/// Writes the file of `data` (its header, its other elements' bodies) with
/// vertices `positions` and properties `props`.
fn write_ply(
    file: File,
    path: &Path,
    data: &PlyData,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
) -> Result<File> {
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let h = header_text(data, props, positions.len());
    out.write_all(h.as_bytes()).map_err(write_err(path))?;
    for item in &data.header {
        if let HeaderItem::Element(i) = item {
            if *i == data.vertex {
                write_vertices(&mut out, path, data.encoding, props, positions, 0)?;
            } else {
                out.write_all(&data.elements[*i].body)
                    .map_err(write_err(path))?;
            }
        }
    }
    out.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
}

/// Writes a PLY read from the PLY file `input` with positions `positions`
/// and the new fields of `fields`, streaming: the same bytes as
/// [`write_same`] after [`super::read`].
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
        let n = data.elements[data.vertex].count;
        let types = streamed_header(&mut out, output, data, positions, fields)?;
        let mut sink = Streamed {
            out: &mut out,
            output,
            data,
            positions,
            fields,
            types: &types,
        };
        for (ei, &(start, end)) in map.ranges.iter().enumerate() {
            if ei != data.vertex {
                sink.out
                    .write_all(&map.map[start..end])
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
                sink.vertices(i, &mut old, &mut cols)?;
                i += m;
                if at - released >= RELEASE_BYTES {
                    map.release(released, at);
                    released = at;
                }
            }
            map.release(released, end);
        }
    } else {
        let (data, header_lines, r) = read_header(input)?;
        let types = streamed_header(&mut out, output, &data, positions, fields)?;
        let mut toks = LineTokens::new(r, header_lines);
        let mut sink = Streamed {
            out: &mut out,
            output,
            data: &data,
            positions,
            fields,
            types: &types,
        };
        ascii::walk(
            input,
            &data,
            &mut toks,
            true,
            fields.chunk_points(),
            &mut sink,
        )?;
    }
    out.into_inner()
        .map_err(|e| Error::io(output, e.into_error()))
}

/// Checks the number of positions against the input's vertices and writes
/// the output's header; returns the types of the appended fields (typed
/// over all points, as [`write_same`] types them).
fn streamed_header<'a>(
    out: &mut BufWriter<File>,
    output: &Path,
    data: &PlyData,
    positions: &[[f64; 3]],
    fields: &dyn ChunkFields<'a>,
) -> Result<Vec<ScalarType>> {
    let n = data.elements[data.vertex].count;
    if positions.len() != n {
        return Err(Error::InvalidParameter {
            name: "positions",
            what: format!("{} positions for {n} points", positions.len()),
        });
    }
    let shape = fields.shape(&|name: &str| data.has_scalar(name))?;
    let types: Vec<ScalarType> = shape
        .appended
        .iter()
        .map(|(_, c)| appended_type(c.view()))
        .collect();
    let cols0 = empty_vcols(data, 0);
    let props = same_props(output, data.vprops(), &cols0, &shape, Some(&types))?;
    let h = header_text(data, &props, n);
    out.write_all(h.as_bytes()).map_err(write_err(output))?;
    Ok(types)
}

/// The streamed writer's sink: each chunk of vertices with its new
/// positions and fields, the other elements as they come, to the output
/// in file order.
struct Streamed<'s, 'a> {
    out: &'s mut BufWriter<File>,
    output: &'s Path,
    data: &'s PlyData,
    positions: &'s [[f64; 3]],
    fields: &'s dyn ChunkFields<'a>,
    types: &'s [ScalarType],
}

impl BodySink for Streamed<'_, '_> {
    fn vertices(&mut self, i: usize, old: &mut Vec<[f64; 3]>, cols: &mut Vec<VCol>) -> Result<()> {
        let m = old.len();
        let data = self.data;
        let nf = self
            .fields
            .chunk(i..i + m, old, &|name: &str| data.has_scalar(name))?;
        let props = same_props(self.output, data.vprops(), cols, &nf, Some(self.types))?;
        write_vertices(
            &mut *self.out,
            self.output,
            data.encoding,
            &props,
            &self.positions[i..i + m],
            i,
        )
    }

    fn element_text(&mut self, _: usize, text: &str) -> Result<()> {
        self.out
            .write_all(text.as_bytes())
            .map_err(write_err(self.output))
    }
}
