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
use super::{write_err, NewFields};
use crate::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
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
    let mut names = None;
    let mut n_cols = 0usize;
    let mut first_data_line = 0usize;
    let mut offset = 0usize;
    for (idx, raw) in text.split('\n').enumerate() {
        let line_no = idx + 1;
        let start = offset;
        offset += raw.len() + 1;
        let line = raw.strip_suffix('\r').unwrap_or(raw);
        let trimmed = line.trim_start();
        if trimmed.trim_end().is_empty() {
            continue;
        }
        if trimmed.starts_with('#') || trimmed.starts_with("//") {
            items.push(Item {
                before: positions.len(),
                start,
                end: start + line.len(),
                header: false,
            });
            continue;
        }
        // Token boundaries of the first three columns.
        let mut toks = [("", 0usize); 3];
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
            toks[found] = (&rest[..len], start + consumed);
            rest = &rest[len..];
            consumed += len;
            found += 1;
        }
        let tail = rest.trim_matches(|c: char| c.is_ascii_whitespace());
        let tail_start = if tail.is_empty() {
            start + consumed
        } else {
            start
                + consumed
                + (rest.len()
                    - rest
                        .trim_start_matches(|c: char| c.is_ascii_whitespace())
                        .len())
        };
        let cols = found + tail.split_ascii_whitespace().count();
        if positions.is_empty()
            && names.is_none()
            && found == 3
            && toks.iter().all(|t| !is_number(t.0))
        {
            names = Some(line.split_ascii_whitespace().map(str::to_string).collect());
            items.push(Item {
                before: 0,
                start,
                end: start + line.len(),
                header: true,
            });
            continue;
        }
        if found < 3 {
            return Err(Error::malformed(
                path,
                format!("line {line_no}: expected at least 3 columns (x y z), found {found}"),
            ));
        }
        let mut p = [0.0f64; 3];
        for (a, (tok, _)) in toks.iter().enumerate() {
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
        if positions.is_empty() {
            n_cols = cols;
            first_data_line = line_no;
        } else if cols != n_cols {
            return Err(Error::malformed(
                path,
                format!(
                    "line {line_no}: expected {n_cols} columns like line {first_data_line}, found \
                     {cols}"
                ),
            ));
        }
        positions.push(p);
        extra.push((tail_start, tail_start + tail.len()));
    }
    if positions.is_empty() {
        n_cols = names.as_ref().map_or(3, |n: &Vec<String>| n.len().max(3));
    }
    Ok((
        positions,
        XyzData {
            text,
            extra,
            n_cols,
            names,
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
    let synth_header = data.names.is_none() && !nf.appended.is_empty();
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
            flush(&mut out, &mut s, path)?;
        }
    }
    flush(&mut out, &mut s, path)?;
    out.into_inner()
        .map_err(|e| Error::io(path, e.into_error()))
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
