//! Out of core: the same result as [`crate::core::denoise`], bit for bit,
//! for clouds larger than memory.
//!
//! Pipeline, one module per stage:
//! - [`scan`]: count, bounds (the local origin) and a coarse density grid;
//! - [`plan`]: tiles cut from the grid to fit the memory budget;
//! - [`engine`]: bin (points to tile bins, spilled as zstd blocks), the noise
//!   estimate over tiles, regions (tile + halo, k-NN graph, fallback regions
//!   for what a halo could not cover), one sweep per pass with the global
//!   bandwidth, the cross-tile merge of segment labels;
//! - [`las`]: memory-mapped LAS input and the in-place patch of X, Y, Z into
//!   a copy of the input.
//!
//! Temp files live in a [`spill::TempDir`] removed on drop.

pub mod engine;
pub mod file;
pub mod las;
pub mod plan;
pub mod progress;
pub mod scan;
pub mod source;
pub mod spill;
pub mod store;

pub use engine::{run, OocReport, Options, Outcome, Quiet, SweepProgress};
pub use source::PointSource;

use crate::core::geom::Vec3;
use crate::core::Params;
use crate::Result;

/// The tiled engine's result as vectors, like [`crate::core::Denoised`].
#[derive(Clone, Debug)]
pub struct Tiled {
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub labels: Option<Vec<u64>>,
    pub settings: crate::core::Settings,
    pub report: OocReport,
}

/// Runs the tiled engine on points in memory (tests, and the library's
/// convenience entry point).
pub fn denoise_slice(input: &[Vec3], params: &Params, options: &Options) -> Result<Tiled> {
    let out = run(&source::Slice(input), params, options, &Quiet)?;
    Ok(Tiled {
        positions: out.positions.as_slice().to_vec(),
        normals: out.normals.as_slice().to_vec(),
        labels: out.labels.as_ref().map(|l| l.as_slice().to_vec()),
        settings: out.settings,
        report: out.report,
    })
}
