//! Scan: one or two streaming passes over the input giving the point count,
//! the bounds of the finite points and a coarse density grid.
//!
//! Everything later is keyed to what the scan fixes here: the local origin
//! (the bounds' lower corner, the same origin [`crate::core::denoise`] uses,
//! so local coordinates are bit-identical) and the grid cells that tiles are
//! made of.

use super::source::Input;
use crate::core::geom::{self, Vec3};
use crate::core::Aabb;
use crate::Result;
use serde::Serialize;

/// Cells of the density grid, about (a power of two keeps it cheap to hold).
const GRID_CELLS: f64 = (1u64 << 18) as f64;

/// A coarse grid of point counts over the local bounds.
#[derive(Clone, Debug, Serialize)]
pub struct DensityGrid {
    /// Cells per axis.
    pub dims: [usize; 3],
    /// Edge of a (cubic) cell, in local coordinates.
    pub cell: f64,
    /// Finite points per cell, x fastest.
    #[serde(skip)]
    pub counts: Vec<u32>,
}

impl DensityGrid {
    fn new(local_max: Vec3) -> DensityGrid {
        let ext_max = local_max.iter().cloned().fold(0.0f64, f64::max);
        if ext_max <= 0.0 {
            return DensityGrid {
                dims: [1, 1, 1],
                cell: 1.0,
                counts: vec![0],
            };
        }
        // Flat axes count as 1/256 of the longest, so terrain gets a 2-D grid.
        let floor = ext_max / 256.0;
        let volume: f64 = local_max.iter().map(|&e| e.max(floor)).product();
        let mut cell = (volume / GRID_CELLS).cbrt();
        let dims = loop {
            let d = local_max.map(|e| ((e / cell).floor() as usize + 1).max(1));
            if (d[0] * d[1] * d[2]) as f64 <= 2.0 * GRID_CELLS {
                break d;
            }
            cell *= 1.25;
        };
        DensityGrid {
            dims,
            cell,
            counts: vec![0; dims[0] * dims[1] * dims[2]],
        }
    }

    /// The cell of a local position (clamped into the grid).
    #[inline]
    pub fn cell_of(&self, p: Vec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let q = (p[a] / self.cell).floor();
            c[a] = if q > 0.0 {
                (q as usize).min(self.dims[a] - 1)
            } else {
                0
            };
        }
        c
    }

    /// Flat index of a cell.
    #[inline]
    pub fn index(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }
}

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
    /// take part. `None` when none does.
    pub fn run(source: Input<'_>) -> Result<Option<Scan>> {
        let t = std::time::Instant::now();
        let mut points = 0u64;
        let mut bounds: Option<Aabb> = None;
        source.for_each_chunk(&mut |start, chunk, takes| {
            points = points.max(start + chunk.len() as u64);
            let taking = chunk.iter().zip(takes).filter(|(_, &t)| t).map(|(p, _)| *p);
            if let Some(b) = Aabb::of(taking) {
                bounds = Some(match bounds {
                    None => b,
                    Some(a) => Aabb {
                        min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
                        max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
                    },
                });
            }
            Ok(())
        })?;
        let Some(bounds) = bounds else {
            return Ok(None);
        };
        let origin = bounds.min;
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
