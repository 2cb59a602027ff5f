//! The writes a sweep holds back: results of points that other regions
//! still read in the same sweep.
//!
//! A sweep reads every point's current position and range from the
//! per-point arrays and writes its interiors' next ones. Written in place,
//! a point's new value would be read by a region processed later that holds
//! the point in its halo, where the current one is due. Only points in the
//! halo of a region after their own can be read that way
//! ([`HELD_BY_LATER`], marked in the regions stage, which stores the
//! regions in the sweeps' order): their results are held back here until
//! the sweep ends, every other point's are written in place. So the arrays need no second
//! copy for the next pass — the copies were 56 of the 147 temp bytes a point
//! on the 10 M-point LiDAR scene — and what is held back is the halo's share
//! (2 % of the points there; on dense scans, where the halo is near the
//! interior's size, about as much as the copies were).

use super::super::spill::{codec, Blocks};
use crate::core::geom::Vec3;
use crate::Result;
use std::path::Path;

/// The flag bit of a point that a region after its own holds in its halo
/// (set by the regions stage): its results wait for the sweep's end.
pub(super) const HELD_BY_LATER: u8 = 32;

/// One sweep's held-back results, spilled a MiB at a time (zstd blocks in
/// the temp directory, else in memory).
pub(super) struct Deferred {
    blocks: Blocks,
    buf: Vec<u8>,
    /// Whether each record carries the next range (but in the last pass).
    with_ranges: bool,
}

impl Deferred {
    /// Held-back results in `dir` (else memory); `with_ranges`: whether the
    /// sweep writes ranges.
    pub fn new(dir: Option<&Path>, with_ranges: bool) -> Result<Deferred> {
        Ok(Deferred {
            blocks: Blocks::new(dir, "held-back", 1)?,
            buf: Vec::new(),
            with_ranges,
        })
    }

    /// Point `id`'s next position and (where the sweep writes ranges) range.
    pub fn hold(&mut self, id: u64, position: Vec3, range: Option<&[f64; 4]>) {
        codec::put_u64(&mut self.buf, id);
        for v in position {
            codec::put_f64(&mut self.buf, v);
        }
        if let Some(r) = range.filter(|_| self.with_ranges) {
            for &v in r {
                codec::put_f64(&mut self.buf, v);
            }
        }
    }

    /// At a region's end: spills the buffer once it holds a MiB.
    pub fn end_region(&mut self) -> Result<()> {
        if self.buf.len() >= 1 << 20 {
            self.blocks.append(0, std::mem::take(&mut self.buf))?;
        }
        Ok(())
    }

    /// At the sweep's end: every held result written to the arrays.
    pub fn apply(mut self, positions: &mut [Vec3], ranges: &mut [[f64; 4]]) -> Result<()> {
        if !self.buf.is_empty() {
            self.blocks.append(0, std::mem::take(&mut self.buf))?;
        }
        let with_ranges = self.with_ranges;
        self.blocks.for_each_block(0, |block| {
            let mut r = codec::Reader::new(block);
            while !r.done() {
                let id = r.u64() as usize;
                positions[id] = [r.f64(), r.f64(), r.f64()];
                if with_ranges {
                    ranges[id] = [r.f64(), r.f64(), r.f64(), r.f64()];
                }
            }
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ooc::spill::TempDir;

    #[test]
    fn held_results_land_only_when_applied() {
        let dir = TempDir::new(&std::env::temp_dir()).unwrap();
        for spill in [None, Some(dir.path())] {
            let mut d = Deferred::new(spill, true).unwrap();
            let mut positions = vec![[0.0; 3]; 5];
            let mut ranges = vec![[0.0; 4]; 5];
            // More than a MiB: spilled blocks and the buffer's rest.
            for round in 0..20_000u64 {
                d.hold(
                    round % 5,
                    [round as f64, 1.0, 2.0],
                    Some(&[round as f64; 4]),
                );
                d.end_region().unwrap();
            }
            assert_eq!(positions[4], [0.0; 3], "nothing written before the end");
            d.apply(&mut positions, &mut ranges).unwrap();
            // The last hold of each point wins, as in-place writes would.
            assert_eq!(positions[4], [19_999.0, 1.0, 2.0]);
            assert_eq!(ranges[0], [19_995.0; 4]);
        }
    }

    #[test]
    fn the_last_pass_holds_positions_only() {
        let mut d = Deferred::new(None, false).unwrap();
        d.hold(1, [3.0, 4.0, 5.0], Some(&[9.0; 4]));
        d.hold(2, [6.0, 7.0, 8.0], None);
        let (mut positions, mut ranges) = (vec![[0.0; 3]; 3], Vec::new());
        d.apply(&mut positions, &mut ranges).unwrap();
        assert_eq!(positions, [[0.0; 3], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]]);
    }
}
