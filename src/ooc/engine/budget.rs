//! The memory model: what a point costs in memory at neighbourhood size k,
//! whether a cloud fits the budget in memory, and how many interior points
//! a tile may have. One model for both decisions that need it: the CLI's
//! choice between the in-memory path and the tiled engine
//! ([`fits_in_memory`], behind [`crate::job::Job::route`]) and the
//! tile planner ([`tile_points`]).
//!
//! The in-memory path is the whole cloud as one region; a tile is a region
//! of its interior and halo.
//!
//! The neighbourhood size is often not known when memory has to be
//! planned: the automatic k comes from the noise estimate, which runs over
//! the bins, after the choice of path and after binning. The model then
//! plans for the largest automatic k ([`noise::MAX_AUTO_K`]), so the budget
//! holds whatever k the data selects.
//!
//! How the budget is shared (anonymous memory only; the per-point arrays
//! and the input are file-backed maps out of core, page cache):
//! - the regions in flight ([`IN_FLIGHT`] of them, with their halos): two
//!   thirds ([`tile_points`]);
//! - the bins' write buffers: an eighth ([`bin_buffer_bytes`]);
//! - the cache of decoded bins: a sixteenth ([`bin_cache_points`]);
//! - the rest, about a seventh: the label union-find and what the
//!   figures below round away;
//! - before the regions stage, in the regions' share: the noise
//!   estimate's copied neighbourhoods of a retake, at most an eighth
//!   (25 MB at k = 256; `noise.rs`).
//!
//! Both costs are measured: the in-memory path's
//! ([`in_memory_bytes_per_point`]) and a tiled region's
//! ([`bytes_per_point`]). A tile's size follows from its halo, which is
//! a band of fixed width around the interior (the reach of [`super::HOPS`] hops),
//! so the halo's share shrinks as tiles grow: the planner takes the
//! largest tile whose regions in flight, halos included, fit
//! ([`tile_points_for_reach`]).
//!
//! The model plans; it does not enforce. The regions' share is held by the
//! ledger ([`super::ledger`]): each region leases its points at
//! [`bytes_per_point`] as it is built, so where the halos are wider than
//! the model's band fewer regions are in flight, and a tile whose region
//! would not fit the share at all is built as regions of its parts.

use super::bin::RECORD;
use crate::core::noise;

/// Bytes a point of a region costs whatever k is: the per-point arrays of
/// a region being built and filtered (input and current positions, global
/// ids, normals, ranges, local spacing, k-NN radii, the mean-shift mode on
/// its own 64-byte line, the segment label, completeness flags, the
/// build's slot and member indices, the serialized state's id and radius
/// flag), rounded up.
pub const FIXED_BYTES: u64 = 240;

/// Bytes a point costs per neighbour: the graph's `u32` row and the
/// influence-region flags, with the copies that overlap in time. Measured:
/// peak anonymous memory over the points of the regions in flight was
/// 945 bytes a point at k = 128 (1 M fandisk points, σ = 3 spacings, tiles
/// of 150 000 points, 3 in flight, halo 0.72) and 290 at k = 24 (1 M-point
/// LiDAR scene, tiles of 300 000): `240 + 6 k` bounds both (1 008 and 384).
pub const BYTES_PER_NEIGHBOUR: u64 = 6;

/// Bytes a loaded point costs while a region is built from it, beyond the
/// point itself (its id and position, counted by capacity): the index's
/// rotated copy (24), its kd-tree (about 32: leaf coordinates and items),
/// its grid (cell keys and points, 12, and the sort's scratch, 12) and the
/// build's slot (4). Leased with the region as it is built
/// ([`super::ledger`]): unleased, the loaded points of widened tiles took
/// a dense 20 M-point run 37 MB past its budget.
pub const LOADED_INDEX_BYTES: u64 = 84;

/// Regions in memory at once: one being loaded, one queued, one computing.
pub const IN_FLIGHT: u64 = 3;

/// The k the model plans for: the given one, else the largest automatic k
/// (the data may select any k up to it).
pub fn planned_k(k: Option<usize>) -> usize {
    k.unwrap_or(noise::MAX_AUTO_K)
}

/// Bytes of memory per point of a region in memory at neighbourhood size
/// `k`: [`FIXED_BYTES`] + [`BYTES_PER_NEIGHBOUR`] × k.
pub fn bytes_per_point(k: usize) -> u64 {
    FIXED_BYTES + BYTES_PER_NEIGHBOUR * k as u64
}

/// Bytes a region of `points` points at neighbourhood size `k` leases
/// ([`super::ledger`]): [`bytes_per_point`] each.
pub fn region_bytes(points: usize, k: usize) -> u64 {
    points as u64 * bytes_per_point(k)
}

/// Bytes per point of the in-memory path at neighbourhood size `k`,
/// measured: the whole cloud as one region, with the set read from the
/// file (1 M fandisk points in a PLY of nine `double` properties, two
/// passes: peak anonymous RSS 471, 649 and 970 MB at k = 24, 64 and 128,
/// i.e. about 360 + 4.8 k bytes), rounded up. One region in memory holds
/// the graph once; a region of the tiled engine holds it several times
/// while in flight ([`BYTES_PER_NEIGHBOUR`]).
pub fn in_memory_bytes_per_point(k: usize) -> u64 {
    400 + 6 * k as u64
}

/// Whether `points` points fit in `memory` bytes as one region, i.e. on the
/// in-memory path; `k` `None`: not known yet (automatic).
pub fn fits_in_memory(points: u64, memory: u64, k: Option<usize>) -> bool {
    points.saturating_mul(in_memory_bytes_per_point(planned_k(k))) <= memory
}

/// Interior points per tile for a budget of `memory` bytes before the
/// spacing is known (the bins' plan); `k` `None`: not known yet
/// (automatic). The [`IN_FLIGHT`] regions get two thirds of the budget, and
/// each region's halo is taken as large as its interior; at least 1000
/// points, so that a tiny budget still makes progress.
pub fn tile_points(memory: u64, k: Option<usize>) -> u64 {
    let per_region = regions_bytes(memory) / IN_FLIGHT;
    (per_region / bytes_per_point(planned_k(k)) / 2).max(1000)
}

/// The reach of a region's kept halo, in point spacings: `hops` hops
/// ([`super::HOPS`], or one more where each sweep estimates the ranges; rows to
/// one hop less and the ring of their neighbours), a k-NN radius each
/// (`√(k/π)` spacings on a surface), and one more for the unevenness of
/// real hops.
pub fn halo_reach(k: usize, hops: usize) -> f64 {
    (hops + 1) as f64 * (k.max(1) as f64 / std::f64::consts::PI).sqrt()
}

/// Interior points per tile once k and the spacing are known: the largest
/// `n` whose [`IN_FLIGHT`] regions fit two thirds of `memory`, each region
/// its interior and a halo band `reach` spacings wide. On a surface an
/// interior of `n` points is a patch `√n` spacings across, and its halo
/// `(√n + 2·reach)² − n` points; taken twice, since the tiles are boxes
/// of a surface that crosses them more than once (fandisk: the halo was
/// 1.75 times the interior where the flat band gives 0.83). So
/// `n + 2((√n + 2r)² − n) = n + 8r√n + 8r² ≤ C`, with `C` the points one
/// region may hold. `None` when not even a one-point tile fits: the budget
/// is too small for this k.
pub fn tile_points_for_reach(memory: u64, k: usize, reach: f64) -> Option<u64> {
    let c = region_points(memory, k) as f64;
    let r = reach.max(0.0);
    // x = √n solves x² + 8 r x + 8 r² − C = 0.
    let x = -4.0 * r + (8.0 * r * r + c).sqrt();
    (x >= 1.0).then_some((x * x) as u64)
}

/// The points one region in flight may hold (interior and halo), when
/// [`IN_FLIGHT`] regions share [`regions_bytes`].
pub fn region_points(memory: u64, k: usize) -> u64 {
    regions_bytes(memory) / IN_FLIGHT / bytes_per_point(k)
}

/// The bytes all regions in memory may hold together: two thirds of the
/// budget. The model plans tiles for [`IN_FLIGHT`] regions in it; the
/// ledger ([`super::ledger`]) holds it whatever size the regions turn out.
pub fn regions_bytes(memory: u64) -> u64 {
    memory.saturating_mul(2) / 3
}

/// Bytes of each bin's write buffer: the buffers of all `bins` together get
/// an eighth of the budget, 4 KiB to 1 MiB each, in whole records.
pub fn bin_buffer_bytes(memory: u64, bins: usize) -> usize {
    let buf = ((memory / 8) / bins.max(1) as u64).clamp(4 << 10, 1 << 20) as usize;
    buf / RECORD * RECORD
}

/// Decoded points the bin cache may hold: a sixteenth of the budget, at
/// [`RECORD`] bytes a decoded point.
pub fn bin_cache_points(memory: u64) -> usize {
    (memory / 16 / RECORD as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::super::HOPS;
    use super::*;

    #[test]
    fn unknown_k_plans_for_the_largest_automatic_k() {
        let k = noise::MAX_AUTO_K;
        assert_eq!(tile_points(1 << 30, None), tile_points(1 << 30, Some(k)));
        assert!(tile_points(1 << 30, None) < tile_points(1 << 30, Some(k - 1)));
        // A cloud that fits at the smallest automatic k need not fit at an
        // unknown one.
        let n = (1 << 30) / in_memory_bytes_per_point(noise::MIN_AUTO_K);
        assert!(fits_in_memory(n, 1 << 30, Some(noise::MIN_AUTO_K)));
        assert!(!fits_in_memory(n, 1 << 30, None));
    }

    #[test]
    fn the_regions_in_flight_fit_the_budget() {
        for memory in [64 << 20, 1 << 30, 16 << 30] {
            for k in [8, 24, 64, 128] {
                let interior = tile_points(memory, Some(k));
                // Interior and a halo as large, for each region in flight.
                let held = IN_FLIGHT * interior * 2 * bytes_per_point(k);
                assert!(held <= memory * 2 / 3, "memory {memory}, k {k}");
            }
        }
    }

    #[test]
    fn tiles_with_their_halo_bands_fit_the_budget() {
        for memory in [64u64 << 20, 1 << 30, 16 << 30] {
            for k in [8, 24, 64, 128] {
                let r = halo_reach(k, HOPS);
                let Some(n) = tile_points_for_reach(memory, k, r) else {
                    continue;
                };
                let x = (n as f64).sqrt();
                let held = n as f64 + 2.0 * ((x + 2.0 * r).powi(2) - n as f64);
                assert!(
                    held <= region_points(memory, k) as f64 * 1.000001,
                    "{memory} {k}"
                );
                // And one more point would not.
                let x = ((n + 1) as f64).sqrt();
                let more = (n + 1) as f64 + 2.0 * ((x + 2.0 * r).powi(2) - (n + 1) as f64);
                assert!(more > region_points(memory, k) as f64 * 0.999999);
            }
        }
        // 1 GiB at k = 128: tiles of about 135 000 points (halo band 32
        // spacings; with a hop more of rows it was 38 and 119 000).
        let n = tile_points_for_reach(1 << 30, 128, halo_reach(128, HOPS)).unwrap();
        assert!((110_000..160_000).contains(&n), "{n}");
        // 64 MiB at k = 128 on a surface: tiles of a few hundred points,
        // almost all halo (it was none with the wider halo band).
        let n = tile_points_for_reach(64 << 20, 128, halo_reach(128, HOPS)).unwrap();
        assert!((100..1000).contains(&n), "{n}");
    }
}
