//! Scan: one or two streaming passes over the input giving the point count,
//! the bounds of the finite points and a coarse density grid.
//!
//! Everything later is keyed to what the scan fixes here: the local origin
//! (the bounds' lower corner, the same origin [`crate::core::denoise`] uses,
//! so local coordinates are bit-identical) and the grid cells that tiles are
//! made of.

use super::source::Input;
use crate::core::geom::{self, Vec3};
pub use crate::core::sample::DensityGrid;
use crate::core::Aabb;
use crate::Result;
use serde::Serialize;

/// What the scan found.
#[derive(Clone, Debug, Serialize)]
pub struct Scan {
    /// All points, finite or not.
    pub points: u64,
    /// Points that take part: finite and selected.
    pub taking_part: u64,
    /// Points with a non-finite coordinate (taking no part).
    pub non_finite: u64,
    /// Lower corner of the finite points' bounds: the local origin.
    pub origin: Vec3,
    /// Upper corner of the finite points' bounds in local coordinates.
    pub local_max: Vec3,
    pub grid: DensityGrid,
    pub seconds: f64,
}

/// Whether all three coordinates are finite.
#[inline]
pub fn finite(p: &Vec3) -> bool {
    p.iter().all(|v| v.is_finite())
}

impl Scan {
    /// Two passes over `source`: bounds, then the grid, of the points that
    /// take part. `None` when none does. `origin`: the local origin of a
    /// larger scan this source is part of (at or below its lower corner);
    /// `None`: its own lower corner.
    pub fn run(source: Input<'_>, origin: Option<Vec3>) -> Result<Option<Scan>> {
        let t = std::time::Instant::now();
        let mut points = 0u64;
        let mut bounds: Option<Aabb> = None;
        source.for_each_chunk(&mut |start, chunk, takes| {
            points = points.max(start + chunk.len() as u64);
            let taking = chunk.iter().zip(takes).filter(|(_, &t)| t).map(|(p, _)| *p);
            if let Some(b) = Aabb::of(taking) {
                bounds = Some(bounds.map_or(b, |a| Aabb::union(a, b)));
            }
            Ok(())
        })?;
        let Some(bounds) = bounds else {
            return Ok(None);
        };
        let origin = origin.unwrap_or(bounds.min);
        // The local upper corner as the tiles will compute it, point by point.
        let mut local_max = [0.0f64; 3];
        let mut finite_count = 0u64;
        let mut non_finite = 0u64;
        let mut grid = DensityGrid::new(geom::sub(bounds.max, origin));
        // Local maxima from the points themselves (not bounds.max - origin),
        // so that every comparison later sees the same numbers.
        source.for_each_chunk(&mut |_, chunk, takes| {
            non_finite += chunk.iter().filter(|p| !finite(p)).count() as u64;
            for (p, _) in chunk.iter().zip(takes).filter(|(_, &t)| t) {
                let l = geom::sub(*p, origin);
                for a in 0..3 {
                    local_max[a] = local_max[a].max(l[a]);
                }
                let i = grid.index(grid.cell_of(l));
                grid.counts[i] += 1;
                finite_count += 1;
            }
            Ok(())
        })?;
        Ok(Some(Scan {
            points,
            taking_part: finite_count,
            non_finite,
            origin,
            local_max,
            grid,
            seconds: t.elapsed().as_secs_f64(),
        }))
    }
}
