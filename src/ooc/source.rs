//! Where the points come from: anything that can hand out its positions in
//! order, chunk by chunk, as many times as the pipeline needs (scan, bin).

use crate::core::geom::Vec3;
use crate::Result;

/// Points in chunks of this many (small enough to stay in cache-sized buffers).
pub const CHUNK: usize = 1 << 16;

/// A source of positions, read sequentially, possibly several times.
pub trait PointSource: Sync {
    /// Number of points.
    fn len(&self) -> u64;
    /// Whether there are no points.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Calls `f(start, positions)` for consecutive chunks, in point order.
    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()>;
}

/// Points already in memory.
pub struct Slice<'a>(pub &'a [Vec3]);

impl PointSource for Slice<'_> {
    fn len(&self) -> u64 {
        self.0.len() as u64
    }
    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        for (c, chunk) in self.0.chunks(CHUNK).enumerate() {
            f((c * CHUNK) as u64, chunk)?;
        }
        Ok(())
    }
}
