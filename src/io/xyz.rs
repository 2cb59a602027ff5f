//! XYZ / TXT: whitespace-separated text columns, the first three `x y z`.
//!
//! - Lines whose first non-blank characters are `#` or `//` are comments:
//!   kept, and written back where they were. Blank lines are skipped.
//! - The first non-comment line is a header naming the columns if its first
//!   three tokens are not numbers (e.g. `x y z intensity label`).
//! - Every data line must have the same number of columns (at least 3); the
//!   text after `z` is kept verbatim and written back unchanged, only
//!   `x y z` are replaced (written with shortest round-trip precision).
//! - Columns are named by the header, or `col3`, `col4`, ... (0-based
//!   column index) without one; [`crate::io::PointSet::scalar`] reads a column
//!   if it is numeric on every line.
//!
//! Errors name the file and the line: `line 12: column 2 ('1,5') is not a
//! number`.

use super::column::{fmt_f64, Col, ColView};
use super::interface::{write_err, ChunkFields, NewFields};
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

/// A comment or header line, and the point it precedes.
#[derive(Clone, Debug)]
struct Item {
    before: usize,
    start: usize,
    end: usize,
    header: bool,
}

/// Everything of an XYZ file except the positions.
#[derive(Clone, Debug)]
pub(crate) struct XyzData {
    text: String,
    /// Per point, the byte range in `text` of the columns after `z`.
    extra: Vec<(usize, usize)>,
    /// Columns per data line, including x y z (3 if there are no points).
    n_cols: usize,
    /// Column names from the header line, if there was one.
    names: Option<Vec<String>>,
    items: Vec<Item>,
    /// Replaced column values by column index (>= 3).
    overrides: Vec<(usize, Vec<f64>)>,
}

impl XyzData {
    fn name_of(&self, k: usize) -> String {
        match &self.names {
            Some(n) if k < n.len() => n[k].clone(),
            _ => format!("col{k}"),
        }
    }

    /// The index (>= 3) of the column called `name`.
    pub(crate) fn column_index(&self, name: &str) -> Option<usize> {
        if let Some(names) = &self.names {
            if let Some(k) = names.iter().position(|n| n == name) {
                if k >= 3 && k < self.n_cols {
                    return Some(k);
                }
            }
        }
        let k: usize = name.strip_prefix("col")?.parse().ok()?;
        (k >= 3 && k < self.n_cols && format!("col{k}") == name).then_some(k)
    }

    fn tokens(&self, i: usize) -> std::str::SplitAsciiWhitespace<'_> {
        let (s, e) = self.extra[i];
        self.text[s..e].split_ascii_whitespace()
    }

    pub(crate) fn scalar(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.column_index(name)?;
        self.column(k)
    }

    fn column(&self, k: usize) -> Option<Vec<f64>> {
        if let Some((_, v)) = self.overrides.iter().find(|(c, _)| *c == k) {
            return Some(v.clone());
        }
        (0..self.extra.len())
            .map(|i| self.tokens(i).nth(k - 3)?.parse::<f64>().ok())
            .collect()
    }

    pub(crate) fn scalar_names(&self) -> Vec<String> {
        (3..self.n_cols).map(|k| self.name_of(k)).collect()
    }

    pub(crate) fn set_scalar(&mut self, name: &str, values: &[f64]) -> Option<Result<(), String>> {
        let k = self.column_index(name)?;
        if let Some(slot) = self.overrides.iter_mut().find(|(c, _)| *c == k) {
            slot.1 = values.to_vec();
        } else {
            self.overrides.push((k, values.to_vec()));
        }
        Some(Ok(()))
    }

    /// Numeric columns as `f64` columns (non-numeric ones are dropped).
    pub(crate) fn export(&self) -> Vec<(String, Col<'_>)> {
        (3..self.n_cols)
            .filter_map(|k| {
                let v = self.column(k)?;
                Some((
                    self.name_of(k),
                    Col::Owned(super::column::ColumnData::F64(v)),
                ))
            })
            .collect()
    }
}

fn is_number(tok: &str) -> bool {
    tok.parse::<f64>().is_ok()
}

/// What one line of an XYZ file is.
enum Line {
    Blank,
    /// A comment or the header line, `len` bytes (without `\r`).
    Item {
        len: usize,
        header: bool,
    },
    /// A point, and the byte range of the columns after `z` in the line.
    Point {
        p: [f64; 3],
        tail: (usize, usize),
    },
}

/// What the lines seen so far settled.
#[derive(Default)]
struct LineState {
    names: Option<Vec<String>>,
    n_cols: usize,
    first_data_line: usize,
    points: usize,
}

/// Classifies line `line_no` (`raw`: without its `\n`), as [`read`] does.
fn parse_line(path: &Path, st: &mut LineState, line_no: usize, raw: &str) -> Result<Line> {
    let line = raw.strip_suffix('\r').unwrap_or(raw);
    let trimmed = line.trim_start();
    if trimmed.trim_end().is_empty() {
        return Ok(Line::Blank);
    }
    if trimmed.starts_with('#') || trimmed.starts_with("//") {
        return Ok(Line::Item {
            len: line.len(),
            header: false,
        });
    }
    // Token boundaries of the first three columns.
    let mut toks = [""; 3];
    let mut rest = line;
    let mut consumed = 0usize;
    let mut found = 0;
    while found < 3 {
        let lead = rest.len()
            - rest
                .trim_start_matches(|c: char| c.is_ascii_whitespace())
                .len();
        rest = &rest[lead..];
        consumed += lead;
        if rest.is_empty() {
            break;
        }
        let len = rest
            .find(|c: char| c.is_ascii_whitespace())
            .unwrap_or(rest.len());
        toks[found] = &rest[..len];
        rest = &rest[len..];
        consumed += len;
        found += 1;
    }
    let tail = rest.trim_matches(|c: char| c.is_ascii_whitespace());
    let tail_start = if tail.is_empty() {
        consumed
    } else {
        consumed
            + (rest.len()
                - rest
                    .trim_start_matches(|c: char| c.is_ascii_whitespace())
                    .len())
    };
    let cols = found + tail.split_ascii_whitespace().count();
    if st.points == 0 && st.names.is_none() && found == 3 && toks.iter().all(|t| !is_number(t)) {
        st.names = Some(line.split_ascii_whitespace().map(str::to_string).collect());
        return Ok(Line::Item {
            len: line.len(),
            header: true,
        });
    }
    if found < 3 {
        return Err(Error::malformed(
            path,
            format!("line {line_no}: expected at least 3 columns (x y z), found {found}"),
        ));
    }
    let mut p = [0.0f64; 3];
    for (a, tok) in toks.iter().enumerate() {
        p[a] = tok.parse().map_err(|_| {
            Error::malformed(
                path,
                format!(
                    "line {line_no}: column {} ('{tok}') is not a number (columns must be \
                     separated by whitespace)",
                    a + 1
                ),
            )
        })?;
    }
    if st.points == 0 {
        st.n_cols = cols;
        st.first_data_line = line_no;
    } else if cols != st.n_cols {
        return Err(Error::malformed(
            path,
            format!(
                "line {line_no}: expected {} columns like line {}, found {cols}",
                st.n_cols, st.first_data_line
            ),
        ));
    }
    st.points += 1;
    Ok(Line::Point {
        p,
        tail: (tail_start, tail_start + tail.len()),
    })
}

impl LineState {
    /// Columns per data line (3 if there are no points).
    fn columns(&self) -> usize {
        if self.points == 0 {
            self.names.as_ref().map_or(3, |n| n.len().max(3))
        } else {
            self.n_cols
        }
    }
}

/// Reads an XYZ file.
pub(crate) fn read(path: &Path) -> Result<(Vec<[f64; 3]>, XyzData)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        Error::malformed(path, format!("line {line}: not valid text (UTF-8)"))
    })?;
    let mut positions = Vec::new();
    let mut extra = Vec::new();
    let mut items = Vec::new();
    let mut st = LineState::default();
    let mut offset = 0usize;
    for (idx, raw) in text.split('\n').enumerate() {
        let start = offset;
        offset += raw.len() + 1;
        match parse_line(path, &mut st, idx + 1, raw)? {
            Line::Blank => {}
            Line::Item { len, header } => items.push(Item {
                before: positions.len(),
                start,
                end: start + len,
                header,
            }),
            Line::Point { p, tail } => {
                positions.push(p);
                extra.push((start + tail.0, start + tail.1));
            }
        }
    }
    let n_cols = st.columns();
    Ok((
        positions,
        XyzData {
            text,
            extra,
            n_cols,
            names: st.names,
            items,
            overrides: Vec::new(),
        },
    ))
}

fn fmt_pos(p: &[f64; 3], s: &mut String) {
    fmt_f64(p[0], s);
    s.push(' ');
    fmt_f64(p[1], s);
    s.push(' ');
    fmt_f64(p[2], s);
}

fn flush(out: &mut impl Write, s: &mut String, path: &Path) -> Result<()> {
    out.write_all(s.as_bytes()).map_err(write_err(path))?;
    s.clear();
    Ok(())
}

/// Writes an XYZ read from an XYZ file back with new positions.
pub(crate) fn write_same(
    file: File,
    path: &Path,
    data: &XyzData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
) -> Result<File> {
    let mut out = BufWriter::with_capacity(1 << 20, file);
    write_lines(&mut out, path, data, positions, nf, true)?;
    out.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
}

/// Writes the lines of `data` (all of a file's, or a chunk of them, with
/// the columns of `nf` for just those points) with new `positions`;
/// `first`: these are the file's first lines (a header is made there when
/// the file had none and fields are appended).
fn write_lines(
    out: &mut impl Write,
    path: &Path,
    data: &XyzData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
    first: bool,
) -> Result<()> {
    // Replaced columns: the set's own replacements, then the extras.
    let mut over: Vec<(usize, ColView<'_>)> = data
        .overrides
        .iter()
        .map(|(k, v)| (*k, ColView::F64(v)))
        .collect();
    for (name, col) in &nf.overrides {
        if let Some(k) = data.column_index(name) {
            over.retain(|(c, _)| *c != k);
            over.push((k, col.view()));
        }
    }
    let synth_header = first && data.names.is_none() && !nf.appended.is_empty();
    let mut s = String::with_capacity(1 << 20);
    let mut items = data.items.iter().peekable();
    let n = positions.len();
    #[allow(clippy::needless_range_loop)]
    for i in 0..=n {
        while let Some(it) = items.peek() {
            if it.before != i {
                break;
            }
            s.push_str(&data.text[it.start..it.end]);
            if it.header {
                for (name, _) in &nf.appended {
                    s.push(' ');
                    s.push_str(name);
                }
            }
            s.push('\n');
            items.next();
        }
        if i == n {
            break;
        }
        if i == 0 && synth_header {
            s.push_str("x y z");
            for k in 3..data.n_cols {
                s.push_str(&format!(" col{k}"));
            }
            for (name, _) in &nf.appended {
                s.push(' ');
                s.push_str(name);
            }
            s.push('\n');
        }
        fmt_pos(&positions[i], &mut s);
        let (a, e) = data.extra[i];
        if over.is_empty() {
            if e > a {
                s.push(' ');
                s.push_str(&data.text[a..e]);
            }
        } else {
            for (j, tok) in data.tokens(i).enumerate() {
                s.push(' ');
                match over.iter().find(|(c, _)| *c == j + 3) {
                    Some((_, v)) => v.fmt_value(i, &mut s),
                    None => s.push_str(tok),
                }
            }
        }
        for (_, col) in &nf.appended {
            s.push(' ');
            col.view().fmt_value(i, &mut s);
        }
        s.push('\n');
        if s.len() >= 1 << 20 {
            flush(out, &mut s, path)?;
        }
    }
    flush(out, &mut s, path)
}

/// Writes an XYZ from another format's set: a header line naming the
/// columns if there are fields, then `x y z field...` per point.
pub(crate) fn write_cross(
    file: File,
    path: &Path,
    positions: &[[f64; 3]],
    fields: &[(String, Col<'_>)],
) -> Result<File> {
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let mut s = String::with_capacity(1 << 20);
    if !fields.is_empty() {
        s.push_str("x y z");
        for (name, _) in fields {
            s.push(' ');
            s.push_str(name);
        }
        s.push('\n');
    }
    let views: Vec<ColView<'_>> = fields.iter().map(|(_, c)| c.view()).collect();
    for (i, p) in positions.iter().enumerate() {
        fmt_pos(p, &mut s);
        for v in &views {
            s.push(' ');
            v.fmt_value(i, &mut s);
        }
        s.push('\n');
        if s.len() >= 1 << 20 {
            flush(&mut out, &mut s, path)?;
        }
    }
    flush(&mut out, &mut s, path)?;
    out.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
}

// ---------------------------------------------------------------------------
// Streaming (the out-of-core engine's input and output pass; see
// `crate::io::stream`).

/// Lines of a file as `text.split('\n')` gives them, read one at a time.
struct Lines {
    r: BufReader<File>,
    buf: Vec<u8>,
    line: usize,
}

impl Lines {
    fn open(path: &Path) -> Result<Lines> {
        let f = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(Lines {
            r: BufReader::with_capacity(1 << 20, f),
            buf: Vec::new(),
            line: 0,
        })
    }

    /// The next line (without `\n`), `Ok(None)` at the end;
    /// `Err(Ok(line))` if it is not valid UTF-8.
    fn next(&mut self, path: &Path) -> Result<Option<&str>, Result<usize, Error>> {
        self.buf.clear();
        let k = self
            .r
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| Err(Error::io(path, e)))?;
        if k == 0 {
            return Ok(None);
        }
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
        }
        self.line += 1;
        match std::str::from_utf8(&self.buf) {
            Ok(l) => Ok(Some(l)),
            Err(_) => Err(Ok(self.line)),
        }
    }
}

fn utf8_error(path: &Path, line: usize) -> Error {
    Error::malformed(path, format!("line {line}: not valid text (UTF-8)"))
}

/// Receives `(first, lines, positions)` per chunk.
type ChunkSink<'a> = dyn FnMut(bool, &XyzData, &[[f64; 3]]) -> Result<()> + 'a;

/// Parses the file in chunks of up to `chunk` points, as [`read`] parses
/// it, calling `f(first, data, positions)` for each (`data` holds just the
/// chunk's lines; `first` for the first chunk). A UTF-8 error anywhere in
/// the file comes before any other, as in [`read`] (the rest of the file
/// is read to find one).
fn for_each_chunk(path: &Path, chunk: usize, f: &mut ChunkSink<'_>) -> Result<()> {
    let mut lines = Lines::open(path)?;
    let mut st = LineState::default();
    let mut first = true;
    let mut data = XyzData {
        text: String::new(),
        extra: Vec::new(),
        n_cols: 3,
        names: None,
        items: Vec::new(),
        overrides: Vec::new(),
    };
    let mut positions = Vec::new();
    let mut flush = |st: &LineState,
                     data: &mut XyzData,
                     positions: &mut Vec<[f64; 3]>,
                     first: &mut bool|
     -> Result<()> {
        data.n_cols = st.columns();
        data.names.clone_from(&st.names);
        f(*first, data, positions)?;
        *first = false;
        data.text.clear();
        data.extra.clear();
        data.items.clear();
        positions.clear();
        Ok(())
    };
    let mut failed: Option<Error> = None;
    loop {
        let line_no = lines.line + 1;
        let raw = match lines.next(path) {
            Ok(Some(l)) => l,
            Ok(None) => break,
            Err(Ok(line)) => return Err(utf8_error(path, line)),
            Err(Err(e)) => return Err(e),
        };
        if failed.is_some() {
            continue;
        }
        let start = data.text.len();
        let parsed = match parse_line(path, &mut st, line_no, raw) {
            Ok(p) => p,
            Err(e) => {
                failed = Some(e);
                continue;
            }
        };
        match parsed {
            Line::Blank => {}
            Line::Item { len, header } => {
                data.text.push_str(&raw[..len]);
                data.items.push(Item {
                    before: positions.len(),
                    start,
                    end: start + len,
                    header,
                });
            }
            Line::Point { p, tail } => {
                data.text.push_str(&raw[tail.0..tail.1]);
                data.extra.push((start, start + tail.1 - tail.0));
                positions.push(p);
                if positions.len() == chunk {
                    flush(&st, &mut data, &mut positions, &mut first)?;
                }
            }
        }
    }
    if let Some(e) = failed {
        return Err(e);
    }
    if first || !positions.is_empty() || !data.items.is_empty() {
        flush(&st, &mut data, &mut positions, &mut first)?;
    }
    Ok(())
}

/// Streams the positions of an XYZ file in chunks, parsed and checked as
/// [`read`] does. Returns the number of points.
pub(crate) fn positions(
    path: &Path,
    chunk: usize,
    f: &mut dyn FnMut(&[[f64; 3]]) -> Result<()>,
) -> Result<u64> {
    let mut n = 0u64;
    for_each_chunk(path, chunk, &mut |_, _, pos| {
        n += pos.len() as u64;
        f(pos)
    })?;
    Ok(n)
}

/// Writes an XYZ read from the XYZ file `input` with positions `positions`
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
    let mut at = 0usize;
    for_each_chunk(input, fields.chunk_points(), &mut |first, data, old| {
        let m = old.len();
        let new = positions
            .get(at..at + m)
            .ok_or_else(|| Error::InvalidParameter {
                name: "positions",
                what: format!("{} positions for more points", positions.len()),
            })?;
        let native = |name: &str| data.column_index(name).is_some();
        let nf = fields.chunk(at..at + m, old, &native)?;
        write_lines(&mut out, output, data, new, &nf, first)?;
        at += m;
        Ok(())
    })?;
    if at != positions.len() {
        return Err(Error::InvalidParameter {
            name: "positions",
            what: format!("{} positions for {at} points", positions.len()),
        });
    }
    out.into_inner()
        .map_err(|e| Error::io(output, e.into_error()))
}
