//! Out of core: the same result as [`crate::core::denoise`], bit for bit,
//! for clouds larger than memory.
//!
//! Pipeline, one module per stage:
//! - [`scan`]: count, bounds (the local origin, the same as in memory) and a
//!   coarse density grid (about 2^18 cells; flat axes get few cells);
//! - [`plan`]: tiles cut from the grid by recursive bisection at the count
//!   median, to a target number of points; deterministic (grid + target);
//! - [`engine`]: *bin* (each finite point to its bin, buffered, spilled as
//!   zstd level-1 blocks), the *noise estimate* over bins (each sample's
//!   k0-neighbourhood from a region where it is complete), *regions* (a
//!   processing tile, its halo, the k-NN graph; failing points finished in
//!   fallback regions), one *sweep* per pass with the global bandwidth, the
//!   cross-tile *label merge*, and *finalize*;
//! - [`las`]: memory-mapped LAS input and the in-place patch of X, Y, Z into
//!   a copy of the input (the file-to-file driver is [`crate::job`]);
//! - [`spill`], [`store`]: temp directory (removed on drop), block lists,
//!   per-point arrays (anonymous or file-backed maps).
//!
//! # Decisions
//!
//! - **Per-pass global bandwidth: spill, don't recompute.** Each region's
//!   k-NN graph is built once and stored (zstd); the current positions of all
//!   points live in a per-point array (file-backed out of core). A sweep
//!   rebuilds each region from its stored graph and the current positions,
//!   which are exact for every point, so the halo needs the reach of one pass
//!   ([`engine::HOPS`] = 4 hops: mode, influence region, then range and
//!   bandwidth terms of the next pass), not of all passes, and the k-NN search
//!   runs once, as in memory. The ranges too are spilled: each point's own
//!   region writes its range at the end of a sweep (where it is complete),
//!   every region holding the point reads it in the next, so step 1 runs once
//!   per pass and no hop is spent on it. Recomputing instead would cost a k-NN search
//!   and all earlier passes per pass.
//! - **Completeness is decided by the engine, not the core's box test.** A
//!   region keeps only the points within HOPS hops of its interior, with
//!   k-NN rows for those within HOPS − 1 (the last ring's ranges and
//!   positions are read, not its rows), and each step runs only as far out
//!   as it is read; a row is trusted when its k-NN ball lies in the set the
//!   points were loaded from (a box, a ball, or a union). Untrusted rows get an
//!   infinite radius and the region an unbounded box, so the core's own hop
//!   propagation marks exactly them and what depends on them incomplete.
//! - **Outliers.** Interior points a tile cannot finish are grouped in small
//!   cubes; each group gets a region made of its points' own k-NN balls and a
//!   box around their true neighbours; a group that still fails grows by the
//!   k-NN balls its incomplete rows lack (capped per round). So an isolated
//!   point 100 m above the ground costs one extra region around it, not a
//!   wider halo for every tile.
//! - **Two plans.** Bins are cut before k is known (k may come from the noise
//!   estimate, which runs over the bins), for the largest automatic k; the
//!   processing tiles are cut again for the k found and read the bins they
//!   overlap.
//! - **Labels.** Union-find over region labels: each halo point contributes a
//!   pair (its label in this region, its owner region's label), smallest
//!   label as root (see [`engine`]).
//! - **Memory.** Anonymous memory holds: bin buffers (1/8 of the budget), up
//!   to three regions (one loading, one queued in a bounded crossbeam
//!   channel, one computing), the label union-find. The per-point arrays
//!   (positions, ranges, normals and labels when asked for, status, flags) and the input are
//!   file-backed maps, released with `madvise(DONTNEED)` after each sweep or
//!   scan; they are page cache, written back and dropped under pressure.
//! - **Input and output** ([`crate::job`], [`crate::io::stream`]): LAS and binary
//!   PLY are memory-mapped and their positions read from the records; LAZ,
//!   ASCII PLY and XYZ are decoded once, their positions (and LAZ's raw
//!   records) written to files in the temp directory. LAS → LAS patches a
//!   copy; LAS/LAZ → LAS/LAZ, PLY → PLY and XYZ → XYZ, new fields included,
//!   are written by one streaming pass over the input in point order, a
//!   chunk of 65 536 points at a time, byte-identical to the in-memory
//!   writer. **Not yet bounded:** cross-format outputs (e.g. PLY → LAS) go
//!   through [`crate::io::read`]/[`crate::io::write`], which hold the set in
//!   memory.
//!
//! Temp files live in a [`spill::TempDir`] removed on drop.

pub mod cache;
pub mod engine;
pub mod las;
pub mod plan;
pub mod scan;
pub mod source;
pub mod spill;
pub mod store;

pub use engine::{run, OocReport, Options, Outcome, TempSpace};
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
    let out = run(
        &source::Slice(input),
        params,
        options,
        &crate::progress::Silent,
    )?;
    Ok(Tiled {
        positions: out.positions.as_slice().to_vec(),
        normals: out.normals.as_slice().to_vec(),
        labels: out.labels.as_ref().map(|l| l.as_slice().to_vec()),
        settings: out.settings,
        report: out.report,
    })
}
