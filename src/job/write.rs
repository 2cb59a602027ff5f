//! The output, from either path's [`Results`]: every writer keeps every
//! byte of the input but the positions (and the asked-for new fields).
//!
//! - LAS → LAS without new fields, tiled: the input copied and X, Y, Z
//!   patched ([`write_patched`]);
//! - LAS/LAZ → LAS/LAZ, PLY → PLY, XYZ → XYZ, tiled: one streaming pass over
//!   the input in point order, a chunk at a time ([`stream::write_streamed`]),
//!   the bytes the in-memory writer would write;
//! - everything in memory, and the tiled path's cross-format outputs (PLY →
//!   LAS, LAZ → XYZ, ...): [`io::write`] from the set read in memory —
//!   the latter not yet bounded by the memory budget.

use super::source::FileSource;
use super::{Job, Results};
use crate::core::geom::{self, Vec3};
use crate::io::stream::{self, LasRecords, StreamFields};
use crate::io::{self, ExtraFields, Format, PointSet};
use crate::ooc::las::write_patched;
use crate::Result;

/// The distance each point moved.
pub fn displacement(before: &[Vec3], after: &[Vec3]) -> Vec<f64> {
    before
        .iter()
        .zip(after)
        .map(|(a, b)| geom::norm(geom::sub(*b, *a)))
        .collect()
}

/// Writes the output of an in-memory run from the set it read.
pub(super) fn in_memory(job: &Job, set: &PointSet, results: &Results<'_>) -> Result<()> {
    let displacement = job
        .fields
        .displacement
        .then(|| displacement(set.positions(), results.positions));
    let extras = ExtraFields {
        segment: results.labels.filter(|_| job.fields.segment),
        normal: job.fields.normal.then_some(results.normals),
        displacement: displacement.as_deref(),
        classification: results.classification,
    };
    io::write(&job.output, set, results.positions, &extras)
}

/// Writes the output of a tiled run from its input file; says which
/// writer did.
pub(super) fn tiled(job: &Job, input: &FileSource, results: &Results<'_>) -> Result<&'static str> {
    let out_format = Format::from_path(&job.output)?;
    if let FileSource::Las(map) = input {
        if out_format == Format::Las && !job.fields.any() {
            write_patched(map, &job.output, results.positions, results.classification)?;
            return Ok("mmap patch");
        }
    }
    if stream::streams(Format::from_path(&job.input)?, out_format) {
        let fields = StreamFields {
            segment: results.labels.filter(|_| job.fields.segment),
            normal: job.fields.normal.then_some(results.normals),
            displacement: job.fields.displacement,
            classification: results.classification,
        };
        let cached = match input {
            FileSource::Laz { laz, .. } => Some(laz.path.clone()),
            _ => None,
        };
        let records = match &cached {
            Some(path) => LasRecords::Cached(path),
            None => LasRecords::Decode,
        };
        stream::write_streamed(&job.input, &job.output, results.positions, &fields, records)?;
        return Ok("streamed");
    }
    let set = io::read(&job.input)?;
    in_memory(job, &set, results)?;
    Ok("in-memory writer")
}
