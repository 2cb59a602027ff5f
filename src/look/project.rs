//! The two views of a scan and which points each one draws.
//!
//! The top view looks down the z axis. The cross-section is a thin vertical
//! slab through the middle of the scan, cut along its longest horizontal
//! axis and seen from the side: airborne LiDAR is long and flat, so the slab
//! shows the ground, roofs and the thickness of the noise band; a mesh scan
//! shows its profile. Both views take their extent from the *before* points
//! so that before and after are drawn at the same scale.
//!
//! Large scans are subsampled for drawing: a point is kept when a hash of
//! its index falls below a threshold. That is deterministic (the same
//! picture every run) and, unlike keeping every n-th point, does not alias
//! with the scan-line order a scanner writes points in.

use crate::core::geom::Vec3;
use crate::core::Aabb;

/// Which of the two views.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewKind {
    Top,
    Section,
}

/// A view: two axes of the scan mapped to the picture's horizontal and
/// vertical, a depth axis towards the viewer, and for the section the slab.
#[derive(Clone, Debug)]
pub struct View {
    pub kind: ViewKind,
    /// Axis drawn left to right.
    pub across: usize,
    /// Axis drawn bottom to top.
    pub up: usize,
    /// Larger values along this axis are nearer the viewer.
    pub depth: usize,
    /// Sign applied to `depth` (the section is seen from the slab's low side).
    pub depth_sign: f64,
    /// Extent along `across` and `up`: `[min, max]` of each.
    pub range: [[f64; 2]; 2],
    /// The section's slab: points with `lo ≤ p[depth] ≤ hi`.
    pub slab: Option<[f64; 2]>,
}

impl View {
    /// Whether the view draws the point `p` (finite, and inside the slab).
    pub fn contains(&self, p: Vec3) -> bool {
        if !p.iter().all(|v| v.is_finite()) {
            return false;
        }
        match self.slab {
            Some([lo, hi]) => p[self.depth] >= lo && p[self.depth] <= hi,
            None => true,
        }
    }

    /// How near the viewer `p` is (larger is nearer).
    pub fn nearness(&self, p: Vec3) -> f64 {
        self.depth_sign * p[self.depth]
    }

    /// The slab's centre and half thickness.
    pub fn slab_centre(&self) -> Option<(f64, f64)> {
        self.slab.map(|[lo, hi]| (0.5 * (lo + hi), 0.5 * (hi - lo)))
    }
}

/// Axis names for labels.
pub fn axis_name(a: usize) -> char {
    ['x', 'y', 'z'][a]
}

/// How thick the cross-section's slab is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Slab {
    /// A fraction of the scan's shorter horizontal extent.
    Fraction(f64),
    /// In the scan's length unit.
    Thickness(f64),
}

/// The top view and the cross-section of a scan with bounds `b`. The slab
/// is at least a millionth of the longer horizontal extent thick, so that a
/// scan flat in one direction still has one.
pub fn views(b: &Aabb, slab: Slab) -> [View; 2] {
    let ext = |a: usize| b.max[a] - b.min[a];
    let top = View {
        kind: ViewKind::Top,
        across: 0,
        up: 1,
        depth: 2,
        depth_sign: 1.0,
        range: [[b.min[0], b.max[0]], [b.min[1], b.max[1]]],
        slab: None,
    };
    let (long, short) = if ext(0) >= ext(1) { (0, 1) } else { (1, 0) };
    let centre = 0.5 * (b.min[short] + b.max[short]);
    let thickness = match slab {
        Slab::Fraction(f) => f * ext(short),
        Slab::Thickness(t) => t,
    };
    let half = 0.5 * thickness.max(1e-6 * ext(long));
    let section = View {
        kind: ViewKind::Section,
        across: long,
        up: 2,
        depth: short,
        depth_sign: -1.0,
        range: [[b.min[long], b.max[long]], [b.min[2], b.max[2]]],
        slab: Some([centre - half, centre + half]),
    };
    [top, section]
}

/// The indices of the points `view` draws, at most about `max_points` of
/// them: all of them when they are few enough, else a deterministic
/// subsample by index hash.
pub fn select(points: &[Vec3], view: &View, max_points: usize) -> Vec<u32> {
    let inside: Vec<u32> = (0..points.len() as u32)
        .filter(|&i| view.contains(points[i as usize]))
        .collect();
    if inside.len() <= max_points {
        return inside;
    }
    // Keep a point when its hash, as a fraction of 2^64, is below the
    // fraction wanted.
    let keep = max_points as f64 / inside.len() as f64;
    let threshold = (keep * u64::MAX as f64) as u64;
    inside
        .into_iter()
        .filter(|&i| mix(u64::from(i)) < threshold)
        .collect()
}

/// splitmix64's finaliser: a well-spread hash of an index.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bounds(min: Vec3, max: Vec3) -> Aabb {
        Aabb { min, max }
    }

    #[test]
    fn section_runs_along_the_longest_horizontal_axis() {
        let [_, s] = views(&bounds([0.0; 3], [1.0, 4.0, 0.5]), Slab::Fraction(0.1));
        assert_eq!((s.across, s.up, s.depth), (1, 2, 0));
        let (c, h) = s.slab_centre().unwrap();
        assert!((c - 0.5).abs() < 1e-12 && (h - 0.05).abs() < 1e-12);
        assert!(s.contains([0.52, 3.0, 0.1]));
        assert!(!s.contains([0.6, 3.0, 0.1]));
        assert!(!s.contains([f64::NAN, 3.0, 0.1]));
        let [_, thick] = views(&bounds([0.0; 3], [1.0, 4.0, 0.5]), Slab::Thickness(0.3));
        assert!((thick.slab_centre().unwrap().1 - 0.15).abs() < 1e-12);
    }

    #[test]
    fn subsample_is_deterministic_and_near_the_budget() {
        let pts: Vec<Vec3> = (0..100_000).map(|i| [i as f64, 0.0, 0.0]).collect();
        let [top, _] = views(&bounds([0.0; 3], [1e5, 1.0, 1.0]), Slab::Fraction(0.01));
        let a = select(&pts, &top, 10_000);
        assert_eq!(a, select(&pts, &top, 10_000));
        assert!((9_000..11_000).contains(&a.len()), "{}", a.len());
        assert_eq!(select(&pts, &top, 200_000).len(), 100_000);
    }
}
