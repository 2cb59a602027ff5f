//! The plan of a catalog: the global quantities every part of it needs to
//! give the bytes of one run over all of it — the local origin, the noise
//! estimate (k, passes), the selection rule, the bandwidth sample and each
//! pass's bandwidths — with each file's point count and bounds (to find a
//! part's neighbours) and the margin a part's halo starts from. Made once
//! (`--write-plan`), read by every shard (`--plan`), or made by each shard
//! itself (the same bytes: it is deterministic).
//!
//! The bandwidths: up to `core::sample::SAMPLE_POINTS` points taking part
//! the whole catalog is denoised once here (the sample is every point);
//! above, only the sample's blocks are, with a halo deep enough for every
//! pass, checked by the engine's taint (the margin doubles until clean).

use super::crop::Crop;
use super::{check_crs, check_jobs, expand, first_job, overlaps, Piece, Run, MARGIN_ATTEMPTS};
use crate::core::geom::Vec3;
use crate::core::noise::NoiseEstimate;
use crate::core::range::Bandwidth;
use crate::core::sample::BandwidthSample;
use crate::core::Aabb;
use crate::job::source::FileSource;
use crate::job::Job;
use crate::ooc::engine::{Needed, Part, HOPS};
use crate::ooc::source::{Input, PointSource};
use crate::progress::Progress;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a plan file says it is (a plan of another version is refused).
const FORMAT: &str = "msdenoise catalog plan 1";

/// The global quantities of a catalog (see the module docs).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CatalogPlan {
    pub format: String,
    /// The parameters the plan was made with, as the job states them.
    pub parameters: String,
    pub files: Vec<PlannedFile>,
    pub origin: Vec3,
    pub taking_part: u64,
    pub noise: Option<NoiseEstimate>,
    /// Whether the catalog is classified (the default selection rule).
    pub classified: bool,
    pub sample: Option<BandwidthSample>,
    /// The bandwidth of each pass.
    pub bandwidths: Vec<Bandwidth>,
    /// The halo a part starts from, in the catalog's length unit.
    pub margin: f64,
    /// Seconds the plan took.
    pub seconds: f64,
}

/// One input of a plan.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlannedFile {
    pub path: PathBuf,
    pub points: u64,
    /// Bytes of the file when planned.
    pub size: u64,
    /// Bounds of its finite points; `None`: it has none.
    pub min: Option<Vec3>,
    pub max: Option<Vec3>,
}

impl PlannedFile {
    pub fn bounds(&self) -> Option<Aabb> {
        Some(Aabb {
            min: self.min?,
            max: self.max?,
        })
    }
}

/// The job's parameters as a plan records them.
pub(super) fn parameters(j: &Job) -> String {
    format!(
        "{:?} {:?} noise class {:?} classify only {}",
        j.params, j.select, j.noise_class, j.classify_only
    )
}

/// Makes the plan of the catalog `all_jobs` (its inputs read, the first
/// job's parameters).
pub fn plan_catalog(all_jobs: &[Job], progress: &dyn Progress) -> Result<CatalogPlan> {
    let t = Instant::now();
    check_jobs(all_jobs)?;
    if all_jobs.is_empty() {
        return Err(Error::Incompatible(
            "a plan needs at least one input".into(),
        ));
    }
    check_crs(all_jobs)?;
    let (first, limit) = first_job(all_jobs);
    let options = first.options();
    let opened: Vec<FileSource> = all_jobs
        .iter()
        .map(|j| FileSource::open(&j.input, options.spill_dir.as_deref()))
        .collect::<Result<_>>()?;
    let mut files = Vec::with_capacity(all_jobs.len());
    for (j, f) in all_jobs.iter().zip(&opened) {
        let b = finite_bounds(f.points())?;
        files.push(PlannedFile {
            path: j.input.clone(),
            points: f.points().len(),
            size: std::fs::metadata(&j.input)
                .map_err(|e| Error::io(&j.input, e))?
                .len(),
            min: b.map(|b| b.min),
            max: b.map(|b| b.max),
        });
    }
    let pieces: Vec<Piece> = opened
        .iter()
        .enumerate()
        .map(|(i, f)| Piece::whole(i, f))
        .collect();
    let run = Run::new(all_jobs, &first, &limit, &pieces, t);
    // The whole catalog's scan, rule and noise estimate.
    let (concat, marks, _dir) = run.mark(None)?;
    let classified = marks
        .counts
        .classes
        .iter()
        .any(|r| r.class > 1 && r.points > 0);
    let input = Input {
        points: &concat,
        selected: marks.selected.as_ref().map(|s| s.as_slice()),
    };
    let params = first.engine_params();
    let estimate = crate::ooc::engine::estimate(input, &params, &options)?;
    drop(marks);
    drop(concat);
    let mut plan = CatalogPlan {
        format: FORMAT.into(),
        parameters: parameters(&first),
        files,
        origin: [0.0; 3],
        taking_part: 0,
        noise: None,
        classified,
        sample: None,
        bandwidths: Vec::new(),
        margin: 0.0,
        seconds: 0.0,
    };
    let Some(est) = estimate else {
        plan.seconds = t.elapsed().as_secs_f64();
        return Ok(plan);
    };
    plan.origin = est.origin;
    plan.taking_part = est.taking_part;
    plan.noise = est.settings.noise;
    plan.sample = est.sample.clone();
    plan.margin = first_margin(&plan, &est.settings);
    plan.bandwidths = match &est.sample {
        // Small enough to denoise whole.
        None => {
            let out = run.engine(None, Some(classified), progress)?;
            out.outcome.report.bandwidths.clone()
        }
        Some(sample) => sample_bandwidths(&run, &plan, sample, &opened, progress)?,
    };
    plan.seconds = t.elapsed().as_secs_f64();
    Ok(plan)
}

/// The bandwidths of the sample's blocks, denoised with a halo that grows
/// until every sample point is clean.
fn sample_bandwidths(
    whole: &Run,
    plan: &CatalogPlan,
    sample: &BandwidthSample,
    opened: &[FileSource],
    progress: &dyn Progress,
) -> Result<Vec<Bandwidth>> {
    let blocks: Vec<Aabb> = sample
        .boxes()
        .iter()
        .map(|b| Aabb {
            min: [0, 1, 2].map(|a| b.min[a] + plan.origin[a]),
            max: [0, 1, 2].map(|a| b.max[a] + plan.origin[a]),
        })
        .collect();
    let mut margin = plan.margin;
    for _ in 0..MARGIN_ATTEMPTS {
        let trusted: Vec<Aabb> = blocks.iter().map(|b| expand(b, margin)).collect();
        let mut pieces = Vec::new();
        for (i, f) in opened.iter().enumerate() {
            let reached = plan.files[i]
                .bounds()
                .is_some_and(|b| trusted.iter().any(|t| overlaps(&b, t)));
            if reached {
                pieces.push(Piece {
                    job: i,
                    file: f,
                    crop: Some(Crop::new(f.points(), &trusted)?),
                });
            }
        }
        let run = Run {
            pieces: &pieces,
            ..*whole
        };
        let part = Part {
            origin: plan.origin,
            taking_part: plan.taking_part,
            noise: plan.noise,
            sample: Some(sample.clone()),
            bandwidths: None,
            trusted,
            needed: Needed::Sample,
        };
        let done = run.engine(Some(part), Some(plan.classified), progress)?;
        let o = &done.outcome;
        if o.tainted == 0 && o.sample_points == sample.points {
            return Ok(o.report.bandwidths.clone());
        }
        margin *= 2.0;
    }
    Err(Error::Incompatible(format!(
        "the bandwidth sample's halo did not settle within {MARGIN_ATTEMPTS} doublings of {}",
        plan.margin
    )))
}

/// The halo a part starts from: the hops taint spreads over every sweep,
/// each at most a k-NN radius (from the estimated spacing, with room for
/// sparser places), twice: a margin too narrow costs a second run, and
/// on the synthetic LiDAR scenes 1.25 times the estimate was too narrow for
/// one of three tiles.
fn first_margin(plan: &CatalogPlan, s: &crate::core::Settings) -> f64 {
    let spacing = match &s.noise {
        Some(e) => e.spacing,
        None => {
            // No estimate: the spacing of the points spread over the
            // bounds' largest face.
            let mut ext = [0.0f64; 3];
            for f in &plan.files {
                if let Some(b) = f.bounds() {
                    for a in 0..3 {
                        ext[a] = ext[a].max(b.max[a] - plan.origin[a]);
                    }
                }
            }
            ext.sort_by(f64::total_cmp);
            (ext[1] * ext[2] / plan.taking_part.max(1) as f64).sqrt()
        }
    };
    let radius = 1.5 * spacing * (s.k as f64 / std::f64::consts::PI).sqrt();
    ((s.iterations + 1) * HOPS) as f64 * radius * 2.0
}

/// Bounds of a source's finite points.
fn finite_bounds(src: &dyn PointSource) -> Result<Option<Aabb>> {
    let mut b: Option<Aabb> = None;
    src.for_each_chunk(&mut |_, chunk| {
        let finite = chunk.iter().copied().filter(crate::ooc::scan::finite);
        if let Some(c) = Aabb::of(finite) {
            b = Some(b.map_or(c, |a| Aabb::union(a, c)));
        }
        Ok(())
    })?;
    Ok(b)
}

impl CatalogPlan {
    /// Reads a plan written by [`CatalogPlan::write`].
    pub fn read(path: &Path) -> Result<CatalogPlan> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let plan: CatalogPlan = serde_json::from_str(&text).map_err(|e| {
            Error::Incompatible(format!("{}: not a catalog plan ({e})", path.display()))
        })?;
        if plan.format != FORMAT {
            return Err(Error::Incompatible(format!(
                "{}: a plan of another version ({:?}; this one reads {FORMAT:?})",
                path.display(),
                plan.format
            )));
        }
        Ok(plan)
    }

    /// Writes the plan as JSON (whole or not at all: a temp file renamed).
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::Incompatible(format!("internal: plan to JSON: {e}")))?;
        let tmp = path.with_extension("json.part");
        std::fs::write(&tmp, text).map_err(|e| Error::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::io(path, e)
        })
    }

    /// Refuses jobs that are not the catalog the plan was made for: other
    /// inputs, other point counts or sizes, other parameters.
    pub fn check(&self, jobs: &[Job]) -> Result<()> {
        if jobs.len() != self.files.len() {
            return Err(Error::Incompatible(format!(
                "the plan is for {} inputs, the run has {}",
                self.files.len(),
                jobs.len()
            )));
        }
        for (j, f) in jobs.iter().zip(&self.files) {
            if j.input != f.path {
                return Err(Error::Incompatible(format!(
                    "{}: the plan has {} in its place (the inputs must be the plan's, in its order)",
                    j.input.display(),
                    f.path.display()
                )));
            }
            let size = std::fs::metadata(&j.input)
                .map_err(|e| Error::io(&j.input, e))?
                .len();
            if size != f.size {
                return Err(Error::Incompatible(format!(
                    "{}: changed since the plan was made ({} bytes, the plan says {})",
                    j.input.display(),
                    size,
                    f.size
                )));
            }
        }
        let p = parameters(&jobs[0]);
        if p != self.parameters {
            return Err(Error::Incompatible(format!(
                "the plan was made with other parameters:\n  plan: {}\n  run:  {p}",
                self.parameters
            )));
        }
        Ok(())
    }

    /// The files of shard `index` (from 0) of `count`: consecutive files,
    /// about as many points in each shard, the same split for every shard.
    pub fn shard(&self, index: usize, count: usize) -> Vec<usize> {
        let total: u64 = self.files.iter().map(|f| f.points).sum();
        let mut before = 0u64;
        let mut out = Vec::new();
        for (i, f) in self.files.iter().enumerate() {
            // The shard of the file's middle point.
            let mid = before as u128 * 2 + f.points as u128;
            let s = (mid * count as u128 / (2 * total.max(1) as u128)) as usize;
            if s.min(count - 1) == index {
                out.push(i);
            }
            before += f.points;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan_of(points: &[u64]) -> CatalogPlan {
        CatalogPlan {
            format: FORMAT.into(),
            parameters: String::new(),
            files: points
                .iter()
                .map(|&p| PlannedFile {
                    path: PathBuf::new(),
                    points: p,
                    size: 0,
                    min: None,
                    max: None,
                })
                .collect(),
            origin: [0.0; 3],
            taking_part: points.iter().sum(),
            noise: None,
            classified: false,
            sample: None,
            bandwidths: Vec::new(),
            margin: 0.0,
            seconds: 0.0,
        }
    }

    #[test]
    fn shards_are_consecutive_files_covering_each_once_balanced_by_points() {
        let plan = plan_of(&[100, 100, 100, 100, 100, 100, 100, 100, 100]);
        let shards: Vec<Vec<usize>> = (0..3).map(|i| plan.shard(i, 3)).collect();
        assert_eq!(shards, [vec![0, 1, 2], vec![3, 4, 5], vec![6, 7, 8]]);
        // Uneven files: every file in exactly one shard, in order.
        let plan = plan_of(&[900, 10, 10, 10, 500, 500, 70]);
        for n in 1..=9 {
            let all: Vec<usize> = (0..n).flat_map(|i| plan.shard(i, n)).collect();
            assert_eq!(all, (0..7).collect::<Vec<_>>(), "{n} shards");
        }
        // Two shards of 930 and 1 070 points (a file goes where its middle
        // point falls).
        assert_eq!(plan.shard(0, 2), vec![0, 1, 2, 3]);
        assert_eq!(plan.shard(1, 2), vec![4, 5, 6]);
    }
}
