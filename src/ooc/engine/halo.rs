//! Halos: the sets points are loaded from ([`Shape`]: a box, a ball or a
//! union), the containment tests that decide whether a k-NN ball lies in
//! what was loaded, and loading every point of a shape from the bins.
//!
//! A point's neighbours among the loaded points are its neighbours in the
//! whole cloud exactly when its k-NN ball lies in the set the points were
//! loaded from; that test, with a slack for rounding, is what every region
//! and every noise sample is judged by. The first halo width is a guess
//! from the estimated k-NN radius ([`Engine::radius_for`]); completeness is
//! measured, never trusted.

use super::tiles::{cell_relation, CellRelation};
use super::Engine;
use crate::core::geom::{self, Vec3};
use crate::core::Aabb;
use crate::Result;
use std::collections::HashSet;

/// Relative slack on k-NN radii in containment tests: the tree's distances
/// are of rotated coordinates whose rotation is rounded, so they may differ
/// from true distances in the last 7 digits.
pub(super) const RADIUS_SLACK: f64 = 1e-6;

/// A set inside which every point of the cloud was loaded.
#[derive(Clone, Debug)]
pub(super) enum Shape {
    /// A closed box (sides may be unbounded where it reaches past the cloud).
    Box(Aabb),
    /// A closed ball: centre, radius.
    Ball(Vec3, f64),
    /// Every point in any of the parts.
    Union(Vec<Shape>),
}

impl Shape {
    /// Whether point `q` is in the set (so it was loaded).
    #[inline]
    pub fn holds(&self, q: &Vec3) -> bool {
        match self {
            Shape::Box(b) => (0..3).all(|a| q[a] >= b.min[a] && q[a] <= b.max[a]),
            Shape::Ball(c, r) => geom::dist2(*q, *c) <= r * r,
            Shape::Union(parts) => parts.iter().any(|s| s.holds(q)),
        }
    }

    /// Whether the k-NN ball (squared radius `r2`) of `p` lies in the set,
    /// with slack: then `p`'s neighbours among the loaded points are its
    /// neighbours in the whole cloud.
    #[inline]
    pub fn contains_ball(&self, p: Vec3, r2: f64) -> bool {
        let r = r2.sqrt() * (1.0 + RADIUS_SLACK) + 1e-12;
        match self {
            Shape::Box(b) => b.contains_ball(p, r),
            Shape::Ball(c, big) => geom::norm(geom::sub(p, *c)) + r <= big * (1.0 - 1e-12),
            // Conservative: the ball inside one part.
            Shape::Union(parts) => parts.iter().any(|s| s.contains_ball(p, r2)),
        }
    }

    /// The boxes and balls the shape is the union of.
    pub fn primitives<'s>(&'s self, out: &mut Vec<&'s Shape>) {
        match self {
            Shape::Union(parts) => parts.iter().for_each(|p| p.primitives(out)),
            _ => out.push(self),
        }
    }

    pub fn bbox(&self) -> Aabb {
        match self {
            Shape::Box(b) => *b,
            Shape::Ball(c, r) => Aabb {
                min: [c[0] - r, c[1] - r, c[2] - r],
                max: [c[0] + r, c[1] + r, c[2] + r],
            },
            Shape::Union(parts) => parts
                .iter()
                .map(Shape::bbox)
                .reduce(|a, b| bbox_union(&a, &b))
                .unwrap_or(Aabb {
                    min: [0.0; 3],
                    max: [-1.0; 3],
                }),
        }
    }
}

pub(super) fn bbox_union(a: &Aabb, b: &Aabb) -> Aabb {
    Aabb {
        min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
        max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
    }
}

/// The box both `a` and `b` hold (`a`, where they do not meet).
pub(super) fn bbox_intersection(a: &Aabb, b: &Aabb) -> Aabb {
    let c = Aabb {
        min: [0, 1, 2].map(|i| a.min[i].max(b.min[i])),
        max: [0, 1, 2].map(|i| a.max[i].min(b.max[i])),
    };
    if (0..3).all(|i| c.min[i] <= c.max[i]) {
        c
    } else {
        *a
    }
}

/// Whether `inner` lies in `outer`.
pub(super) fn covers(outer: &Aabb, inner: &Aabb) -> bool {
    (0..3).all(|a| outer.min[a] <= inner.min[a] && inner.max[a] <= outer.max[a])
}

fn intersects(a: &Aabb, b: &Aabb) -> bool {
    (0..3).all(|i| a.min[i] <= b.max[i] && b.min[i] <= a.max[i])
}

/// Loaded points: global ids and local positions, in step.
#[derive(Default)]
pub(super) struct Points {
    pub ids: Vec<u64>,
    pub pos: Vec<Vec3>,
}

impl Points {
    pub fn push(&mut self, id: u64, p: Vec3) {
        self.ids.push(id);
        self.pos.push(p);
    }

    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Bytes these points hold while a region is built from them:
    /// their buffers and [`budget::LOADED_INDEX_BYTES`] each.
    pub fn build_bytes(&self) -> u64 {
        (self.ids.capacity() * std::mem::size_of::<u64>()
            + self.pos.capacity() * std::mem::size_of::<Vec3>()) as u64
            + self.len() as u64 * super::budget::LOADED_INDEX_BYTES
    }

    /// Keeps the first `n` points.
    pub fn truncate(&mut self, n: usize) {
        self.ids.truncate(n);
        self.pos.truncate(n);
    }
}

/// Points a load leaves out, because the caller holds them already.
#[derive(Clone, Copy, Default)]
pub(super) struct Skip<'s> {
    /// A bin of the bin plan.
    pub bin: Option<usize>,
    /// The points of a processing tile (its interior).
    pub tile: Option<usize>,
    /// Single points, by id.
    pub ids: Option<&'s HashSet<u64>>,
}

impl Engine<'_> {
    /// The box `b` widened by `w`, unbounded on every side where it reaches
    /// past the cloud (no point lies there, so all points "there" are loaded).
    pub(super) fn expand(&self, b: &Aabb, w: f64) -> Aabb {
        let mut out = Aabb {
            min: [0.0; 3],
            max: [0.0; 3],
        };
        for a in 0..3 {
            let lo = b.min[a] - w;
            let hi = b.max[a] + w;
            out.min[a] = if lo <= 0.0 { f64::NEG_INFINITY } else { lo };
            out.max[a] = if hi >= self.scan.local_max[a] {
                f64::INFINITY
            } else {
                hi
            };
        }
        out
    }

    /// Estimated k-NN radius at a spacing: k points on a surface disk.
    pub(super) fn radius_for(&self, spacing: f64, k: usize) -> f64 {
        let r = spacing * (k.max(1) as f64 / std::f64::consts::PI).sqrt();
        r.max(self.scan.grid.cell * 1e-6).max(f64::MIN_POSITIVE)
    }

    /// Estimated k-NN radius in processing tile `t`.
    pub(super) fn radius_estimate(&self, t: usize, k: usize) -> f64 {
        self.radius_for(self.tile_spacing[t], k)
    }

    /// Appends the points inside `shape` to `out`, but those `skip` names.
    pub(super) fn load_shape(&self, shape: &Shape, skip: Skip<'_>, out: &mut Points) -> Result<()> {
        let b = shape.bbox();
        let g = &self.scan.grid;
        for t in 0..self.bin_plan.tiles.len() {
            if Some(t) == skip.bin {
                continue;
            }
            let Some(tb) = &self.bins.bounds[t] else {
                continue;
            };
            if !intersects(tb, &b) {
                continue;
            }
            // Bins and tiles are boxes of grid cells: whole bins settle
            // the tile test, and a bin inside a box shape the shape test.
            let bin_cells = &self.bin_plan.tiles[t];
            let tile_test = match skip.tile {
                Some(st) => match cell_relation(bin_cells, &self.plan.tiles[st]) {
                    CellRelation::Inside => continue,
                    CellRelation::Apart => None,
                    CellRelation::Partly => Some(st),
                },
                None => None,
            };
            let all_hold = matches!(shape, Shape::Box(sb) if covers(sb, tb));
            let d = self.bins.read(t)?;
            for (&id, &p) in d.0.iter().zip(&d.1) {
                if (all_hold || shape.holds(&p))
                    && !skip.ids.is_some_and(|s| s.contains(&id))
                    && tile_test
                        .is_none_or(|st| self.plan.cell_tile[g.index(g.cell_of(p))] as usize != st)
                {
                    out.push(id, p);
                }
            }
        }
        Ok(())
    }
}
