//! Where the points come from: anything that can hand out its positions in
//! order, chunk by chunk, as many times as the pipeline needs (scan, bin,
//! finalize), and which of them take part ([`Input`]).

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
    /// Every position into `out` (at least [`PointSource::len`] long).
    fn copy_into(&self, out: &mut [Vec3]) -> Result<()> {
        self.for_each_chunk(&mut |start, chunk| {
            out[start as usize..start as usize + chunk.len()].copy_from_slice(chunk);
            Ok(())
        })
    }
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

/// Receives consecutive chunks: (start, positions, takes part).
pub type TakingPartSink<'f> = dyn FnMut(u64, &[Vec3], &[bool]) -> Result<()> + 'f;

/// The engine's input: a source and which of its points take part — the
/// finite ones, of those selected (`selected[i] != 0`; `None`: all
/// selected). A point that takes no part keeps its position and is in no
/// neighbourhood, as in [`crate::core::denoise_selected`]. (Bytes, not
/// `bool`s: the mask of a large input is a file-backed map.)
#[derive(Clone, Copy)]
pub struct Input<'a> {
    pub points: &'a dyn PointSource,
    pub selected: Option<&'a [u8]>,
}

impl<'a> Input<'a> {
    /// Every point of `points` selected.
    pub fn all(points: &'a dyn PointSource) -> Input<'a> {
        Input {
            points,
            selected: None,
        }
    }

    /// Number of points (taking part or not).
    pub fn len(&self) -> u64 {
        self.points.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Calls `f(start, positions, takes_part)` for consecutive chunks, in
    /// point order; `takes_part[j]` says whether `positions[j]` does.
    pub fn for_each_chunk(&self, f: &mut TakingPartSink<'_>) -> Result<()> {
        let mut takes = Vec::with_capacity(CHUNK);
        self.points.for_each_chunk(&mut |start, chunk| {
            takes.clear();
            let s = start as usize;
            takes.extend(chunk.iter().enumerate().map(|(j, p)| {
                p.iter().all(|v| v.is_finite()) && self.selected.is_none_or(|m| m[s + j] != 0)
            }));
            f(start, chunk, &takes)
        })
    }
}
