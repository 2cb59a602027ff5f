//! The memory model: what a point costs in memory at neighbourhood size k,
//! whether a cloud fits the budget in memory, and how many interior points
//! a tile may have. One model for both decisions that need it: the CLI's
//! choice between the in-memory path and the tiled engine
//! ([`fits_in_memory`], behind [`crate::job::source::needs_tiling`]) and the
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
//!   figures below round away.
//!
//! The in-memory path's cost is measured ([`in_memory_bytes_per_point`]);
//! a tiled region's ([`bytes_per_point`]) is conservative, not measured to
//! the byte: a region in flight holds its graph several times.

use super::bin::RECORD;
use crate::core::noise;

/// Bytes a point of a region costs whatever k is: the per-point arrays of
/// a region being built and filtered (input and current positions, global
/// ids, normals, ranges, local spacing, k-NN radii, the mean-shift mode on
/// its own 64-byte line, the segment label, completeness flags, the
/// build's slot and member indices, the serialized state's id and radius
/// flag), rounded up.
pub const FIXED_BYTES: u64 = 240;

/// Bytes a point costs per neighbour: the k-NN graph holds k `u32` indices
/// a point, and while a region is in flight they exist several times (the
/// rows as queried, the graph in region order, its permuted copy, the copy
/// handed to the state writer, the encoded state), plus one
/// influence-region flag per neighbour slot; rounded up.
pub const BYTES_PER_NEIGHBOUR: u64 = 24;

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

/// Interior points per tile for a budget of `memory` bytes; `k` `None`: not
/// known yet (automatic). The [`IN_FLIGHT`] regions get two thirds of the
/// budget, and each region's halo may add up to half its interior; at
/// least 1000 points, so that a tiny budget still makes progress.
pub fn tile_points(memory: u64, k: Option<usize>) -> u64 {
    let per_region = memory.saturating_mul(2) / 3 / IN_FLIGHT;
    (per_region / bytes_per_point(planned_k(k)) * 2 / 3).max(1000)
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
                // Interior and a halo of half of it, for each region in flight.
                let held = IN_FLIGHT * interior * 3 / 2 * bytes_per_point(k);
                assert!(held <= memory * 2 / 3, "memory {memory}, k {k}");
            }
        }
    }
}
