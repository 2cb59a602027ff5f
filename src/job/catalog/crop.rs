//! The part of a file inside a set of boxes: a neighbour's points that a
//! part of the catalog needs for its halo, numbered in the file's order.

use crate::core::geom::Vec3;
use crate::core::Aabb;
use crate::io::PointClass;
use crate::ooc::source::PointSource;
use crate::Result;

/// Receives consecutive chunks of classes: (start, classes).
pub(super) type ClassSink<'f> = dyn FnMut(u64, &[PointClass]) -> Result<()> + 'f;

/// The points of `inner` inside any of the boxes, in order.
pub(super) struct Crop<'a> {
    inner: &'a dyn PointSource,
    /// One bit a point of `inner`: kept.
    keep: Vec<u64>,
    len: u64,
}

/// Whether `p` lies in the closed box `b`.
fn inside(b: &Aabb, p: &Vec3) -> bool {
    (0..3).all(|a| p[a] >= b.min[a] && p[a] <= b.max[a])
}

impl<'a> Crop<'a> {
    /// One pass over `inner`, keeping its finite points inside `boxes`.
    pub fn new(inner: &'a dyn PointSource, boxes: &[Aabb]) -> Result<Crop<'a>> {
        let mut keep = vec![0u64; (inner.len() as usize).div_ceil(64)];
        let mut len = 0;
        inner.for_each_chunk(&mut |start, chunk| {
            for (j, p) in chunk.iter().enumerate() {
                if boxes.iter().any(|b| inside(b, p)) {
                    let i = start as usize + j;
                    keep[i / 64] |= 1 << (i % 64);
                    len += 1;
                }
            }
            Ok(())
        })?;
        Ok(Crop { inner, keep, len })
    }

    fn keeps(&self, i: u64) -> bool {
        self.keep[(i / 64) as usize] >> (i % 64) & 1 == 1
    }

    /// The kept items of the inner chunk starting at `start`, handed to `f`
    /// numbered from `*at` (then advanced); `kept` is the scratch buffer.
    fn pass_on<T: Copy>(
        &self,
        start: u64,
        items: &[T],
        kept: &mut Vec<T>,
        at: &mut u64,
        f: &mut dyn FnMut(u64, &[T]) -> Result<()>,
    ) -> Result<()> {
        kept.clear();
        kept.extend(
            items
                .iter()
                .enumerate()
                .filter(|(j, _)| self.keeps(start + *j as u64))
                .map(|(_, v)| *v),
        );
        if kept.is_empty() {
            return Ok(());
        }
        f(*at, kept)?;
        *at += kept.len() as u64;
        Ok(())
    }

    /// `f(start, classes)` for the kept points' classes, from the inner
    /// file's chunks `chunks` (which calls its argument for each).
    pub fn classes(
        &self,
        chunks: &mut dyn FnMut(&mut ClassSink<'_>) -> Result<bool>,
        f: &mut ClassSink<'_>,
    ) -> Result<bool> {
        let mut at = 0u64;
        let mut kept = Vec::new();
        chunks(&mut |start, cs| self.pass_on(start, cs, &mut kept, &mut at, f))
    }
}

impl PointSource for Crop<'_> {
    fn len(&self) -> u64 {
        self.len
    }

    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        let mut at = 0u64;
        let mut kept = Vec::new();
        self.inner
            .for_each_chunk(&mut |start, chunk| self.pass_on(start, chunk, &mut kept, &mut at, f))
    }
}
