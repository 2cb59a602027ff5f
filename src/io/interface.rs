//! What the front of `io` (`mod.rs`: [`crate::io::read`] and
//! [`crate::io::write`]; `stream.rs`: the streamed passes) hands to the
//! format modules (`ply`, `xyz`, `las`) and takes back: the new fields of a
//! write, the chunked fields of a streamed one, the sinks of a positions
//! stream, and the two errors every writer gives. A leaf: the format
//! modules import it and nothing of the front, so no import goes in a
//! circle.

use super::column::Col;
use crate::{Error, Result};
use std::path::Path;

/// Receives `(n, positions)`: consecutive batches of positions, in point
/// order; `n` the number of points when known up front (else 0).
pub type PositionSink<'a> = dyn FnMut(u64, &[[f64; 3]]) -> Result<()> + 'a;

/// Receives `(start, positions)`: consecutive chunks of positions, in
/// point order, `start` the index of the chunk's first point (the mapped
/// inputs, [`crate::io::las::LasMap`] and the PLY map).
pub type IndexedPositionSink<'a> = dyn FnMut(u64, &[[f64; 3]]) -> Result<()> + 'a;

/// The new fields of a same-format write, split into those that replace a
/// field the file has (`overrides`) and those appended (`appended`).
pub(crate) struct NewFields<'a> {
    pub overrides: Vec<(String, Col<'a>)>,
    pub appended: Vec<(String, Col<'a>)>,
}

impl<'a> NewFields<'a> {
    /// `fields` in order, each replacing the input's field of its name if
    /// `is_native` says the input has one, else appended.
    pub(crate) fn split(
        fields: Vec<(String, Col<'a>)>,
        is_native: impl Fn(&str) -> bool,
    ) -> NewFields<'a> {
        let mut nf = NewFields {
            overrides: Vec::new(),
            appended: Vec::new(),
        };
        for (name, col) in fields {
            nf.push(name, col, &is_native);
        }
        nf
    }

    /// Adds one field after the others, as [`NewFields::split`] would.
    pub(crate) fn push(&mut self, name: String, col: Col<'a>, is_native: impl Fn(&str) -> bool) {
        if is_native(&name) {
            self.overrides.push((name, col));
        } else {
            self.appended.push((name, col));
        }
    }
}

/// New fields' shapes and chunks, for the streamed format writers
/// (implemented by `crate::io::stream`).
pub(crate) trait ChunkFields<'a> {
    /// The names and types of the new fields: columns of any length,
    /// except an appended `segment`, which has all labels so that its
    /// type is the one a write of the whole set gives; `is_native` says
    /// which fields the input has.
    fn shape(&self, is_native: &dyn Fn(&str) -> bool) -> Result<NewFields<'a>>;
    /// The fields of the points `rows` (columns of just these rows), whose
    /// input positions are `old`.
    fn chunk(
        &self,
        rows: std::ops::Range<usize>,
        old: &[[f64; 3]],
        is_native: &dyn Fn(&str) -> bool,
    ) -> Result<NewFields<'a>>;
    /// Points per chunk.
    fn chunk_points(&self) -> usize;
}

/// Wraps a write error on the output file.
pub(crate) fn write_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |e| Error::io(path, e)
}

/// The error for a value that does not fit the type of the field it goes to.
pub(crate) fn unfit_value(path: &Path, field: &str, point: usize, value: f64, ty: &str) -> Error {
    Error::InvalidParameter {
        name: "extras",
        what: format!(
            "{}: field '{field}': value {value} of point {point} cannot be stored exactly as {ty}",
            path.display()
        ),
    }
}
