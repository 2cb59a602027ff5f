//! ASCII PLY bodies: one walker ([`walk`]) parses a body token by token,
//! element by element, and hands what it parsed to a [`BodySink`] (in the
//! manner of PDAL's streamable readers: one parser, the consumer behind a
//! trait). [`read_body`] (the whole body into a [`PlyData`], for
//! [`super::read`]), [`positions`] (the out-of-core scan) and the streamed
//! writer ([`super::write`]) are its sinks, so all three parse, check and
//! report errors alike. [`write_vertices`] formats vertices as text.
//!
//! The body is read line by line ([`LineTokens`], over the mapped file or
//! a reader): lines as `split('\n')` gives them, tokens split at ASCII
//! whitespace. A line that is not UTF-8 is an error wherever it is, and
//! comes before any other error of the body (the rest is read to find
//! one).

use super::header::{empty_vcols, malformed, read_header, Encoding, PlyData, PropKind, VCol};
use super::props::{OutKind, OutProp};
use crate::io::column::{fmt_f32, fmt_f64, get_num, put_num, ColumnData, Num, ScalarType};
use crate::io::interface::{unfit_value, write_err, PositionSink};
use crate::{Error, Result};
use std::io::{BufRead, Write};
use std::path::Path;

/// Tokens of a text body read line by line (`split('\n')` lines, counted
/// from the header's, ASCII whitespace inside).
pub(super) struct LineTokens<R: BufRead> {
    r: R,
    buf: Vec<u8>,
    spans: Vec<(usize, usize)>,
    next: usize,
    line: usize,
    /// A piece is still to come (`split` yields one after the last `\n`).
    more: bool,
}

impl<R: BufRead> LineTokens<R> {
    pub(super) fn new(r: R, header_lines: usize) -> Self {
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
    /// is [`LineError::Utf8`], a read error [`LineError::Fatal`].
    fn fetch(&mut self, path: &Path) -> Result<bool, LineError> {
        if !self.more {
            return Ok(false);
        }
        self.buf.clear();
        let k = self
            .r
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| LineError::Fatal(Error::io(path, e)))?;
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
                Err(LineError::Fatal(e) | LineError::Content(e)) => return Err(e),
            }
        }
    }
}

/// A token's byte span in its line, and the line number.
type Token = ((usize, usize), usize);

/// Why a walk stopped.
enum LineError {
    /// Line `.0` is not valid UTF-8.
    Utf8(usize),
    /// Reading the input or writing to the sink's output failed: reported
    /// at once.
    Fatal(Error),
    /// The body is wrong (or the sink refused a chunk of vertices):
    /// reported unless a line later in the body is not UTF-8.
    Content(Error),
}

/// The error for an invalid UTF-8 body line.
fn utf8_error(path: &Path, line: usize) -> Error {
    malformed(
        path,
        format!("line {line}: PLY ascii body is not valid text (UTF-8)"),
    )
}

/// What a [`walk`] parses goes to a sink.
pub(super) trait BodySink {
    /// The vertices `start..start + positions.len()`: their positions and,
    /// when the walk keeps columns, their other properties in `cols` (else
    /// empty columns: the values were only checked). The sink may take
    /// both; the walker starts the next chunk afresh. An error ends the
    /// walk, reported as the body's own errors are.
    fn vertices(
        &mut self,
        start: usize,
        positions: &mut Vec<[f64; 3]>,
        cols: &mut Vec<VCol>,
    ) -> Result<()>;

    /// The next piece of element `ei`'s normalised token lines (one line
    /// per instance, tokens separated by one space); never the vertex
    /// element. An error (a failed write) ends the walk at once.
    fn element_text(&mut self, ei: usize, text: &str) -> Result<()>;
}

/// Parses the ASCII body of `data`'s file from `toks`, element by element:
/// the vertices in chunks of `chunk` (`keep_cols`: with their other
/// properties decoded, else only checked), the other elements as
/// normalised token lines, all to `sink`. A UTF-8 error anywhere in the
/// body comes before any other error (the rest is read to find one).
pub(super) fn walk<R: BufRead>(
    path: &Path,
    data: &PlyData,
    toks: &mut LineTokens<R>,
    keep_cols: bool,
    chunk: usize,
    sink: &mut dyn BodySink,
) -> Result<()> {
    let first = match walk_elements(path, data, toks, keep_cols, chunk, sink) {
        Ok(()) => None,
        Err(LineError::Utf8(l)) => return Err(utf8_error(path, l)),
        Err(LineError::Fatal(e)) => return Err(e),
        Err(LineError::Content(e)) => Some(e),
    };
    if let Some(l) = toks.rest_utf8(path)? {
        return Err(utf8_error(path, l));
    }
    first.map_or(Ok(()), Err)
}

/// Rows reserved ahead for a chunk at most: the counts are the header's
/// word, not yet checked against the body.
const MAX_RESERVE: usize = 1 << 24;

fn walk_elements<R: BufRead>(
    path: &Path,
    data: &PlyData,
    toks: &mut LineTokens<R>,
    keep_cols: bool,
    chunk: usize,
    sink: &mut dyn BodySink,
) -> Result<(), LineError> {
    for (ei, el) in data.elements.iter().enumerate() {
        let next = |toks: &mut LineTokens<R>, prop: &str, inst: usize| {
            toks.next_token(path)?.ok_or_else(|| {
                LineError::Content(malformed(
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
            LineError::Content(malformed(
                path,
                format!(
                    "line {line}: '{tok}' is not a valid {} (property '{prop}' of element '{}')",
                    t.ply_name(),
                    el.name
                ),
            ))
        };
        // A value of type `t` into `col`, or (`keep_cols` false) only checked.
        let push = |col: &mut ColumnData, t: ScalarType, tok: &str| {
            if keep_cols {
                col.push_text(tok)
            } else {
                ColumnData::with_capacity(t, 0).push_text(tok)
            }
        };
        if ei == data.vertex {
            let mut start = 0;
            while start < el.count {
                let m = chunk.min(el.count - start);
                let mut positions = Vec::with_capacity(m.min(MAX_RESERVE));
                let mut cols = empty_vcols(data, if keep_cols { m.min(MAX_RESERVE) } else { 0 });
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
                                if !push(c, *t, tok) {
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
                                    if !push(items, *item, tok) {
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
                sink.vertices(start, &mut positions, &mut cols)
                    .map_err(LineError::Content)?;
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
                    sink.element_text(ei, &out).map_err(LineError::Fatal)?;
                    out.clear();
                }
            }
            sink.element_text(ei, &out).map_err(LineError::Fatal)?;
        }
    }
    Ok(())
}

/// [`super::read`]'s ASCII half: parses the body `body` (after
/// `header_lines` lines of header) into `data` (the other vertex
/// properties, the other elements' token lines); returns the positions.
pub(super) fn read_body(
    path: &Path,
    body: &[u8],
    header_lines: usize,
    data: &mut PlyData,
) -> Result<Vec<[f64; 3]>> {
    /// The whole body: the vertices in one chunk.
    struct Whole {
        positions: Vec<[f64; 3]>,
        cols: Option<Vec<VCol>>,
        bodies: Vec<Vec<u8>>,
    }
    impl BodySink for Whole {
        fn vertices(
            &mut self,
            _: usize,
            positions: &mut Vec<[f64; 3]>,
            cols: &mut Vec<VCol>,
        ) -> Result<()> {
            self.positions = std::mem::take(positions);
            self.cols = Some(std::mem::take(cols));
            Ok(())
        }
        fn element_text(&mut self, ei: usize, text: &str) -> Result<()> {
            self.bodies[ei].extend_from_slice(text.as_bytes());
            Ok(())
        }
    }
    let mut whole = Whole {
        positions: Vec::new(),
        cols: None,
        bodies: vec![Vec::new(); data.elements.len()],
    };
    let mut toks = LineTokens::new(body, header_lines);
    walk(path, data, &mut toks, true, usize::MAX, &mut whole)?;
    if let Some(cols) = whole.cols {
        data.vcols = cols;
    }
    for (el, body) in data.elements.iter_mut().zip(whole.bodies) {
        el.body = body;
    }
    Ok(whole.positions)
}

/// Streams the positions of an ASCII PLY file in chunks, parsed and
/// checked as [`super::read`] parses and checks them; `f(n, positions)`
/// with `n` the vertex count. Returns the count.
pub(crate) fn positions(path: &Path, chunk: usize, f: &mut PositionSink<'_>) -> Result<u64> {
    /// Hands the positions on; the rest is only checked.
    struct Positions<'f, 'g> {
        n: u64,
        f: &'f mut PositionSink<'g>,
    }
    impl BodySink for Positions<'_, '_> {
        fn vertices(
            &mut self,
            _: usize,
            positions: &mut Vec<[f64; 3]>,
            _: &mut Vec<VCol>,
        ) -> Result<()> {
            (self.f)(self.n, positions)
        }
        fn element_text(&mut self, _: usize, _: &str) -> Result<()> {
            Ok(())
        }
    }
    let (data, header_lines, r) = read_header(path)?;
    if data.encoding != Encoding::Ascii {
        return Err(Error::InvalidParameter {
            name: "path",
            what: format!("{} is a binary PLY (map it)", path.display()),
        });
    }
    let n = data.elements[data.vertex].count as u64;
    let mut toks = LineTokens::new(r, header_lines);
    walk(
        path,
        &data,
        &mut toks,
        false,
        chunk,
        &mut Positions { n, f },
    )?;
    Ok(n)
}

/// Formats `n` as type `t`; `false` if it does not fit exactly.
fn fmt_as(t: ScalarType, n: Num, out: &mut String) -> bool {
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

/// Formats vertices (`positions` and the columns of `props`, rows from 0)
/// as text lines; `base` is the index of the first, for error messages.
pub(super) fn write_vertices(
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

/// Streams the vertex property `prop` (an index into the vertex
/// properties, a scalar) of an ASCII file in chunks: `f(start, values)`.
pub(super) fn property(
    path: &Path,
    prop: usize,
    chunk: usize,
    f: &mut dyn FnMut(u64, &[f64]) -> Result<()>,
) -> Result<()> {
    /// Hands one column on; the rest is only parsed.
    struct Column<'f> {
        prop: usize,
        f: &'f mut dyn FnMut(u64, &[f64]) -> Result<()>,
    }
    impl BodySink for Column<'_> {
        fn vertices(
            &mut self,
            start: usize,
            _: &mut Vec<[f64; 3]>,
            cols: &mut Vec<VCol>,
        ) -> Result<()> {
            match cols.get(self.prop) {
                Some(VCol::Scalar(c)) => (self.f)(start as u64, &c.view().to_f64_vec()),
                _ => Ok(()),
            }
        }
        fn element_text(&mut self, _: usize, _: &str) -> Result<()> {
            Ok(())
        }
    }
    let (data, header_lines, r) = read_header(path)?;
    let mut toks = LineTokens::new(r, header_lines);
    walk(path, &data, &mut toks, true, chunk, &mut Column { prop, f })
}
