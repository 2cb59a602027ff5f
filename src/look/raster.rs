//! Points to pixels, so that many points per pixel show as a density and
//! not as whichever point happened to be drawn last.
//!
//! A panel is cut into square bins of `cell` pixels. Each bin keeps how
//! many points fall in it and one value:
//! - [`Rule::Mean`] (displacement, noise): the mean of its points' values.
//!   Each point's displacement or noise is itself noisy; the mean shows
//!   where points moved far (edges, outliers) instead of a speckle of
//!   whichever point happened to be largest.
//! - [`Rule::Max`] (height): the largest value, in the top view the top
//!   surface (roofs and crowns over the ground beneath).
//! - [`Rule::Nearest`] (classes, segments): the value of the point nearest
//!   the viewer, what one would see; ties go to the point listed first.
//!
//! None depends on the order points are drawn in (the mean up to rounding).
//! The bin is then painted in its value's colour, faded towards the
//! background where it holds few points (see [`Bins::strength`]).

use super::project::View;
use crate::core::geom::Vec3;

/// What a bin keeps of the values of its points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    Mean,
    Max,
    Nearest,
}

/// How a view's extent sits in a panel of `width × height` pixels.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    pub width: usize,
    pub height: usize,
    /// Pixels per unit along the view's horizontal and vertical axes.
    pub scale: [f64; 2],
    /// Data coordinates at the panel's left and top edges.
    pub left: f64,
    pub top: f64,
}

impl Placement {
    /// Fits `across × up` into the panel at one scale, centred; if that
    /// leaves the drawing flatter than a quarter of the panel (airborne
    /// LiDAR seen from the side), the vertical axis is stretched to fill
    /// the panel instead ([`Placement::exaggeration`] says by how much).
    pub fn fit(across: [f64; 2], up: [f64; 2], width: usize, height: usize, stretch: bool) -> Self {
        let span = |r: [f64; 2]| (r[1] - r[0]).max(f64::MIN_POSITIVE);
        let (sa, su) = (span(across), span(up));
        let s = (width as f64 / sa).min(height as f64 / su);
        let sv = if stretch && su * s < 0.25 * height as f64 {
            height as f64 / su
        } else {
            s
        };
        Placement {
            width,
            height,
            scale: [s, sv],
            left: 0.5 * (across[0] + across[1]) - 0.5 * width as f64 / s,
            top: 0.5 * (up[0] + up[1]) + 0.5 * height as f64 / sv,
        }
    }

    /// Vertical scale over horizontal scale (1 when not stretched).
    pub fn exaggeration(&self) -> f64 {
        self.scale[1] / self.scale[0]
    }

    /// The pixel (column, row) of a point at `(a, u)`, if inside the panel.
    pub fn pixel(&self, a: f64, u: f64) -> Option<(usize, usize)> {
        let x = (a - self.left) * self.scale[0];
        let y = (self.top - u) * self.scale[1];
        // Also false for NaN.
        let inside = x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64;
        inside.then_some((x as usize, y as usize))
    }
}

/// The bins of one panel.
#[derive(Clone, Debug)]
pub struct Bins {
    pub cell: usize,
    pub cols: usize,
    pub rows: usize,
    pub count: Vec<u32>,
    pub value: Vec<f64>,
    nearness: Vec<f64>,
}

impl Bins {
    /// Bins the points `points[idx[j]]` with values `values[j]` (a value
    /// that is not finite is not drawn).
    pub fn of(
        points: &[Vec3],
        idx: &[u32],
        values: &[f64],
        view: &View,
        place: &Placement,
        cell: usize,
        rule: Rule,
    ) -> Bins {
        let cell = cell.max(1);
        let cols = place.width.div_ceil(cell);
        let rows = place.height.div_ceil(cell);
        let mut b = Bins {
            cell,
            cols,
            rows,
            count: vec![0; cols * rows],
            value: vec![f64::NAN; cols * rows],
            nearness: vec![f64::NEG_INFINITY; cols * rows],
        };
        for (&i, &v) in idx.iter().zip(values) {
            let p = points[i as usize];
            if !v.is_finite() {
                continue;
            }
            let Some((x, y)) = place.pixel(p[view.across], p[view.up]) else {
                continue;
            };
            let k = (y / cell) * cols + x / cell;
            b.count[k] += 1;
            match rule {
                Rule::Mean => {
                    // A running mean: bins start at NaN.
                    let old = if b.count[k] == 1 { 0.0 } else { b.value[k] };
                    b.value[k] = old + (v - old) / f64::from(b.count[k]);
                }
                Rule::Max => {
                    if b.value[k].is_nan() || v > b.value[k] {
                        b.value[k] = v;
                    }
                }
                Rule::Nearest => {
                    let n = view.nearness(p);
                    if n > b.nearness[k] {
                        b.nearness[k] = n;
                        b.value[k] = v;
                    }
                }
            }
        }
        b
    }

    /// A bin's count with its eight neighbours': the density the shade
    /// follows. Regularly spaced points (a scanner's grid) fall 1, 2, 1, 2
    /// to a bin; the sum over 3 × 3 bins evens that moiré out.
    pub fn density(&self, k: usize) -> u32 {
        let (r, c) = (k / self.cols, k % self.cols);
        let mut sum = 0;
        for rr in r.saturating_sub(1)..=(r + 1).min(self.rows - 1) {
            for cc in c.saturating_sub(1)..=(c + 1).min(self.cols - 1) {
                sum += self.count[rr * self.cols + cc];
            }
        }
        sum
    }

    /// The density a bin needs to be drawn at full strength: the 90th
    /// percentile of the occupied bins' densities (at least 1).
    pub fn full_density(&self) -> u32 {
        let mut d: Vec<u32> = (0..self.count.len())
            .filter(|&k| self.count[k] > 0)
            .map(|k| self.density(k))
            .collect();
        if d.is_empty() {
            return 1;
        }
        let k = (d.len() - 1) * 9 / 10;
        (*d.select_nth_unstable(k).1).max(1)
    }

    /// The median count of the occupied bins (0 if none): the median, not
    /// the mean, so that a few dense bins (walls seen from above) do not
    /// hide that most are sparse.
    pub fn median_occupancy(&self) -> u32 {
        let mut c: Vec<u32> = self.count.iter().copied().filter(|&c| c > 0).collect();
        if c.is_empty() {
            return 0;
        }
        let k = c.len() / 2;
        *c.select_nth_unstable(k).1
    }
}

/// The largest bin, in pixels, that [`choose_cell`] goes up to.
pub const MAX_CELL: usize = 4;

/// The median points per occupied bin [`choose_cell`] aims for.
pub const MIN_OCCUPANCY: u32 = 3;

/// The bin size for a panel: one pixel, or larger while the points are so
/// sparse that most bins hold fewer than [`MIN_OCCUPANCY`] points (a
/// speckle of isolated pixels shows neither the shape nor the density, and
/// a mean of one or two values is as noisy as the values).
pub fn choose_cell(bin: impl Fn(usize) -> Bins) -> Bins {
    let mut cell = 1;
    loop {
        let b = bin(cell);
        if cell >= MAX_CELL || b.median_occupancy() >= MIN_OCCUPANCY {
            return b;
        }
        cell += 1;
    }
}

/// How strongly a bin of density `density` is painted, from 0.3 (one
/// point) to 1 (`full` or more), by the logarithm of the density.
pub fn shade(density: u32, full: u32) -> f64 {
    if full <= 1 {
        return 1.0;
    }
    let t = (1.0 + f64::from(density)).ln() / (1.0 + f64::from(full)).ln();
    0.3 + 0.7 * t.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::super::project::views;
    use super::*;
    use crate::core::Aabb;

    fn top() -> View {
        let [t, _] = views(
            &Aabb {
                min: [0.0; 3],
                max: [1.0; 3],
            },
            super::super::project::Slab::Fraction(0.1),
        );
        t
    }

    #[test]
    fn placement_keeps_the_aspect_and_centres() {
        let p = Placement::fit([0.0, 1.0], [0.0, 1.0], 200, 100, false);
        assert_eq!(p.scale, [100.0, 100.0]);
        assert_eq!(p.pixel(0.0, 1.0), Some((50, 0)));
        assert_eq!(p.pixel(0.999, 0.001), Some((149, 99)));
        assert_eq!(p.pixel(f64::NAN, 0.5), None);
        let flat = Placement::fit([0.0, 100.0], [0.0, 1.0], 200, 100, true);
        assert_eq!(flat.exaggeration(), 50.0);
    }

    #[test]
    fn bins_keep_the_mean_max_or_nearest_whatever_the_order() {
        let view = top();
        let place = Placement::fit([0.0, 1.0], [0.0, 1.0], 10, 10, false);
        let pts = [[0.51, 0.55, 0.2], [0.52, 0.56, 0.9], [0.55, 0.52, 0.5]];
        let vals = [3.0, 1.0, 2.0];
        for order in [[0u32, 1, 2], [2, 1, 0], [1, 0, 2]] {
            let v: Vec<f64> = order.iter().map(|&i| vals[i as usize]).collect();
            let max = Bins::of(&pts, &order, &v, &view, &place, 1, Rule::Max);
            let near = Bins::of(&pts, &order, &v, &view, &place, 1, Rule::Nearest);
            let mean = Bins::of(&pts, &order, &v, &view, &place, 1, Rule::Mean);
            let k = 4 * 10 + 5;
            assert_eq!((max.count[k], max.value[k]), (3, 3.0));
            assert!((mean.value[k] - 2.0).abs() < 1e-12);
            assert_eq!(mean.density(k), 3);
            assert_eq!(mean.density(0), 0);
            // The highest point (z = 0.9) is nearest the viewer above.
            assert_eq!(near.value[k], 1.0);
        }
    }

    #[test]
    fn shade_grows_with_the_count() {
        assert!(shade(1, 10) < shade(5, 10));
        assert_eq!(shade(10, 10), 1.0);
        assert_eq!(shade(50, 10), 1.0);
        assert_eq!(shade(1, 1), 1.0);
    }
}
