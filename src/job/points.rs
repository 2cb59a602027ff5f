//! Points the caller holds in memory (the Python package's numpy arrays),
//! denoised as [`super::run`] denoises a file's points in memory: the same
//! selection, engine, noise flags and report, with nothing read or
//! written. The CLI on a file holding the same points (and classes) moves
//! them to the same positions, bit for bit.

use super::report::Report;
use super::{mark_in_memory, write, InMemory, Job};
use crate::core::geom::Vec3;
use crate::core::Status;
use crate::io::PointClass;
use crate::progress::Progress;
use crate::{Error, Result};
use std::time::{Duration, Instant};

/// What [`denoise_points`] computed, by point index.
pub struct Denoised {
    /// New positions (the input's with `classify_only`).
    pub positions: Vec<Vec3>,
    /// Filtered normals (zero for the points that took no part).
    pub normals: Vec<Vec3>,
    /// Segment labels (`u64::MAX` for the points that took no part), with
    /// `fields.segment`.
    pub labels: Option<Vec<u64>>,
    /// The distance each point moved, with `fields.displacement`.
    pub displacement: Option<Vec<f64>>,
    /// Each point's [`Status`] as a byte.
    pub status: Vec<u8>,
    /// The classes given (0 without), with the noise class on the flagged
    /// points: with `noise_class`.
    pub classification: Option<Vec<u8>>,
    pub report: Report,
}

impl Denoised {
    /// Whether each point was flagged as noise (an outlier, or moved
    /// farther than the cap): the points `--classify-noise` classifies.
    pub fn noise_flags(&self) -> Vec<bool> {
        self.status
            .iter()
            .map(|&s| Status::from_u8(s).is_noise())
            .collect()
    }
}

/// Denoises `input` with `classes` (the LiDAR fields the selection reads;
/// `None`: the points have none, as in an XYZ file) as `job` asks, in
/// memory. `job.input` and `job.output` only name the points in the report
/// and in messages; the budget and tiling do not apply (the points are in
/// memory already).
pub fn denoise_points(
    input: &[Vec3],
    classes: Option<&[PointClass]>,
    job: &Job,
    progress: &dyn Progress,
) -> Result<Denoised> {
    job.validate_settings()?;
    if let Some(c) = classes.filter(|c| c.len() != input.len()) {
        return Err(Error::InvalidParameter {
            name: "classes",
            what: format!("{} classes for {} points", c.len(), input.len()),
        });
    }
    let start = Instant::now();
    let sampler = crate::ooc::engine::RssSampler::start(Duration::from_millis(20));
    let marks = mark_in_memory(job, input.len(), classes)?;
    let seconds_select = start.elapsed().as_secs_f64();
    let run = InMemory::denoise(job, input, marks, progress, &|_, _| true)?
        .ok_or_else(super::unexpected)?;
    let mut report = run.report(job);
    report.output_written_by = "none: returned to the caller";
    report.seconds.read = seconds_select;
    let classification = run.classification().map(<[u8]>::to_vec);
    let InMemory { out, status, .. } = run;
    let positions = if job.classify_only {
        input.to_vec()
    } else {
        out.positions
    };
    let displacement = job
        .fields
        .displacement
        .then(|| write::displacement(input, &positions));
    report.seconds.wall = start.elapsed().as_secs_f64();
    report.memory.observe(sampler.finish());
    Ok(Denoised {
        positions,
        normals: out.normals,
        labels: out.labels.filter(|_| job.fields.segment),
        displacement,
        status,
        classification,
        report,
    })
}
