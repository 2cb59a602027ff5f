//! Beyond the paper: which points are samples of a surface. The method
//! smooths surfaces; a point of a volume (a tree crown, a shrub), an
//! outlier (a bird, multipath), or a point the filter would move far, is
//! not a surface sample and must not be moved as one.
//!
//! Every point gets a [`Status`], from its own neighbourhood and the global
//! noise level σ, in the first pass:
//!
//! 1. **Volume** (before the first bandwidth): the neighbours `N_k(i)`
//!    spread more than `volume · σ` (RMS) off their own least-squares plane.
//!    On a surface that spread is the noise, about σ; in a crown it is the
//!    crown's depth. Volume points take no part in the automatic range
//!    bandwidths, which they would widen (random normals give large
//!    neighbour differences) until the mean shift no longer separates the
//!    faces of an edge.
//! 2. **Outlier** (after step 3): a point *isolated* from its neighbours —
//!    its mean neighbour distance more than [`ISOLATION_LOCAL`] times the
//!    median of theirs and more than the cap, or more than
//!    [`ISOLATION_GLOBAL`] times the cloud's typical one — or one lying
//!    off the plane of neighbours that do form a surface by more than the
//!    cap and more than the typical neighbour distance (an edge point lies
//!    off its neighbours' best plane by a fraction of that distance). A
//!    surface filter would pull it onto that surface: that is the move the
//!    cap forbids.
//! 3. **Volume** (after step 3): the influence region `Q_i` (the neighbours
//!    whose modes are similar, step 3) spreads more than `volume · σ`
//!    along the filtered normal `n_i*`. At an edge `Q_i` is the point's own
//!    face, whose spread is the noise; in a volume the modes do not sort
//!    points onto faces.
//!
//! Only surface points move (step 4 leaves the others where they are);
//! after the last pass a point that moved farther than the cap is put back
//! and flagged an outlier too ([`Status::Capped`]).
//!
//! Everything here is scalar code in a fixed order: the same bits on every
//! ISA, in every tile.

use super::cluster::InfluenceRegions;
use super::geom::{self, Vec3};
use super::neighbors::KnnGraph;
use super::noise::NoiseEstimate;
use super::params::Params;
use super::range;
use rayon::prelude::*;
use serde::Serialize;

/// A point's mean neighbour distance above this many times the median of
/// its neighbours' makes it an outlier (when it is also above the cap).
pub const ISOLATION_LOCAL: f64 = 4.0;
/// A point's mean neighbour distance above this many times the cloud's
/// typical one makes it an outlier: a bird among birds, far from any
/// surface, is isolated from the scan even when not from its neighbours.
pub const ISOLATION_GLOBAL: f64 = 10.0;

/// What a point is, as far as the filter is concerned.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[repr(u8)]
pub enum Status {
    /// A surface sample: filtered.
    #[default]
    Surface = 0,
    /// In a volume (vegetation): kept where it is.
    Volume = 1,
    /// Isolated, or far off the surface its neighbours form: kept where it
    /// is and flagged.
    Outlier = 2,
    /// Moved farther than the cap by the passes: put back and flagged.
    Capped = 3,
}

impl Status {
    /// Whether the point is flagged as noise.
    pub fn is_noise(self) -> bool {
        matches!(self, Status::Outlier | Status::Capped)
    }

    /// From its stored byte (anything unknown is a surface point).
    pub fn from_u8(b: u8) -> Status {
        match b {
            1 => Status::Volume,
            2 => Status::Outlier,
            3 => Status::Capped,
            _ => Status::Surface,
        }
    }
}

/// The thresholds of the test, in absolute units, fixed for the whole cloud.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SurfaceTest {
    /// Spread above which a neighbourhood is a volume (`volume · σ`).
    pub volume_spread: f64,
    /// The largest distance a point may move; also the largest distance a
    /// point may lie off its neighbours' surface and still be a sample of it.
    pub cap: f64,
    /// The cloud's typical mean distance from a point to its k neighbours.
    pub typical_distance: f64,
}

impl SurfaceTest {
    /// The test for a cloud of noise and spacing `noise` at neighbourhood
    /// size `k`; `None` when it would hold back and flag nothing (no volume
    /// threshold and no cap).
    pub fn new(params: &Params, noise: &NoiseEstimate, k: usize) -> Option<SurfaceTest> {
        let volume_spread = params
            .volume_threshold
            .map_or(f64::INFINITY, |v| v * noise.sigma);
        let cap = params.max_displacement.length(noise.sigma);
        if volume_spread == f64::INFINITY && cap == f64::INFINITY {
            return None;
        }
        // k points on a disk of the cloud's spacing: radius s √(k/π), mean
        // distance from the centre two thirds of it.
        let typical_distance = 2.0 / 3.0 * noise.spacing * (k as f64 / std::f64::consts::PI).sqrt();
        Some(SurfaceTest {
            volume_spread,
            cap,
            typical_distance,
        })
    }

    /// A point's output and final status after the last pass, from its
    /// `input` position, its last `local` position (relative to `origin`)
    /// and its status: a point that is not a surface sample, or that moved
    /// farther than the cap (then flagged [`Status::Capped`]), is output at
    /// its input position, the very bits it was read with. The one rule
    /// for both engines.
    pub fn output(&self, input: Vec3, local: Vec3, origin: Vec3, status: Status) -> (Vec3, Status) {
        if status != Status::Surface {
            return (input, status);
        }
        let out = geom::add(local, origin);
        if geom::norm(geom::sub(out, input)) > self.cap {
            return (input, Status::Capped);
        }
        (out, Status::Surface)
    }

    /// Step 1 of the module docs: the points whose neighbours spread more
    /// than [`SurfaceTest::volume_spread`] off their own plane.
    pub fn volumes(&self, positions: &[Vec3], graph: &KnnGraph) -> Vec<bool> {
        (0..positions.len())
            .into_par_iter()
            .map(|i| {
                let nb = graph.of(i);
                nb.len() >= 3 && plane_of(positions, nb, positions[i]).0 > self.volume_spread
            })
            .collect()
    }

    /// Steps 2 and 3 of the module docs, for every point: `normals` are the
    /// filtered normals `n_i*`, `regions` the influence regions `Q_i`,
    /// `spacing` each point's mean neighbour distance and `before` the
    /// statuses step 1 gave (volume or surface; empty: all surface). Only
    /// the first `upto` points are sorted, the rest keep their status
    /// before: a region's points whose filtered positions no kept result
    /// reads (see `Region::set_hop_ends`; in memory `upto` is every point).
    #[allow(clippy::too_many_arguments)]
    pub fn classify(
        &self,
        positions: &[Vec3],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
        before: &[Status],
        upto: usize,
    ) -> Vec<Status> {
        (0..positions.len())
            .into_par_iter()
            .map_init(Vec::new, |scratch, i| {
                if i >= upto {
                    return before.get(i).copied().unwrap_or(Status::Surface);
                }
                self.status(
                    positions, normals, graph, regions, spacing, before, i, scratch,
                )
            })
            .collect()
    }

    #[allow(clippy::too_many_arguments)]
    fn status(
        &self,
        positions: &[Vec3],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
        before: &[Status],
        i: usize,
        scratch: &mut Vec<f64>,
    ) -> Status {
        let nb = graph.of(i);
        if nb.is_empty() {
            return Status::Surface;
        }
        // Isolated from its neighbours, or from the whole scan.
        scratch.clear();
        scratch.extend(nb.iter().map(|&j| spacing[j as usize]));
        let mid = scratch.len() / 2;
        let (_, median, _) = scratch.select_nth_unstable_by(mid, f64::total_cmp);
        let d = spacing[i];
        if (d > ISOLATION_LOCAL * *median && d > self.cap)
            || d > ISOLATION_GLOBAL * self.typical_distance
        {
            return Status::Outlier;
        }
        // Far off the surface its neighbours form: farther than the cap and
        // than the neighbourhood's own reach (a point on a sharp edge lies
        // off its neighbours' best plane by a fraction of that reach,
        // however small the noise).
        if nb.len() >= 3 {
            let far = self.cap.max(self.typical_distance);
            let (spread, offset) = plane_of(positions, nb, positions[i]);
            // A thick neighbourhood may be a surface with another outlier in
            // it: fitted again without it (only then: the refit is a PCA).
            let (spread, offset) = if offset.abs() > far && spread > self.volume_spread {
                trimmed_plane(positions, nb, positions[i])
            } else {
                (spread, offset)
            };
            if spread <= self.volume_spread && offset.abs() > far {
                return Status::Outlier;
            }
        }
        if before.get(i) == Some(&Status::Volume)
            || influence_spread(positions, normals[i], i, nb, regions.of(i)) > self.volume_spread
        {
            return Status::Volume;
        }
        Status::Surface
    }
}

/// The RMS distance of the neighbours `nb` from their own least-squares
/// plane, and the signed distance of `v` from that plane, for the outlier
/// test. `(0, 0)` for fewer than three neighbours (no plane to speak of).
///
/// The plane is fitted twice: the second time without the neighbours
/// farther off the first plane than [`TRIM`] times the median distance, so
/// that an outlier beside an outlier (multipath comes in bursts) does not
/// tilt and thicken the surface it is measured against. (The volume test
/// takes the first fit: trimmed, the faces of a crown's layer look thin.)
fn trimmed_plane(positions: &[Vec3], nb: &[u32], v: Vec3) -> (f64, f64) {
    if nb.len() < 3 {
        return (0.0, 0.0);
    }
    let (spread, offset) = plane_of(positions, nb, v);
    let (r, _) = range::pca(positions, nb[0] as usize, &nb[1..]);
    let c = centroid(positions, nb, v);
    let offsets: Vec<f64> = nb
        .iter()
        .map(|&j| geom::dot(geom::sub(geom::sub(positions[j as usize], v), c), r.n))
        .collect();
    let mut sorted: Vec<f64> = offsets.iter().map(|o| o.abs()).collect();
    let mid = sorted.len() / 2;
    let (_, &mut median, _) = sorted.select_nth_unstable_by(mid, f64::total_cmp);
    let kept: Vec<u32> = nb
        .iter()
        .zip(&offsets)
        .filter(|(_, o)| o.abs() <= TRIM * median)
        .map(|(&j, _)| j)
        .collect();
    if kept.len() == nb.len() || kept.len() < 3 {
        return (spread, offset);
    }
    plane_of(positions, &kept, v)
}

/// Neighbours farther off their first plane than this many times the
/// median distance are left out of the second fit. On a Gaussian surface
/// the median is 0.67 σ: 4 times it leaves out 1 point in 100.
const TRIM: f64 = 4.0;

/// One least-squares fit to the neighbours `nb` (at least three): their RMS
/// distance from the plane and `v`'s signed distance from it.
fn plane_of(positions: &[Vec3], nb: &[u32], v: Vec3) -> (f64, f64) {
    // PCA of the neighbours alone: the first is the centre of the set.
    let (r, ev) = range::pca(positions, nb[0] as usize, &nb[1..]);
    let c = centroid(positions, nb, v);
    (
        (ev[0].max(0.0) / nb.len() as f64).sqrt(),
        -geom::dot(c, r.n),
    )
}

/// The centroid of `nb`, relative to `v` (exact enough far from the origin).
fn centroid(positions: &[Vec3], nb: &[u32], v: Vec3) -> Vec3 {
    let mut c = [0.0; 3];
    for &j in nb {
        c = geom::add(c, geom::sub(positions[j as usize], v));
    }
    geom::scale(c, 1.0 / nb.len() as f64)
}

/// The standard deviation of the offsets `<n, v_q - v_i>` over the
/// influence region `Q_i` (`members` flags which of `nb` are in it); 0 for
/// fewer than two members.
fn influence_spread(positions: &[Vec3], n: Vec3, i: usize, nb: &[u32], members: &[bool]) -> f64 {
    let (mut s1, mut s2, mut count) = (0.0, 0.0, 0.0);
    for (&j, &m) in nb.iter().zip(members) {
        if m {
            let o = geom::dot(n, geom::sub(positions[j as usize], positions[i]));
            s1 += o;
            s2 += o * o;
            count += 1.0;
        }
    }
    if count < 2.0 {
        return 0.0;
    }
    let mean = s1 / count;
    (s2 / count - mean * mean).max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::neighbors::NeighborIndex;
    use crate::core::test_rng;

    /// A noisy plane z = 0 (spacing 1, noise `sigma`), with `extra` points
    /// appended.
    fn plane(side: usize, sigma: f64, extra: &[Vec3]) -> Vec<Vec3> {
        // (A small seed's first xorshift draws are poor: one came out 6σ.)
        let mut u = test_rng::unit(0x9E37_79B9_7F4A_7C15);
        let mut pts: Vec<Vec3> = (0..side * side)
            .map(|i| {
                let g =
                    (-2.0 * u().max(1e-300).ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos();
                [
                    (i % side) as f64 + 0.3 * u(),
                    (i / side) as f64 + 0.3 * u(),
                    sigma * g,
                ]
            })
            .collect();
        pts.extend_from_slice(extra);
        pts
    }

    fn graph(pts: &[Vec3], k: usize) -> KnnGraph {
        let ids: Vec<u64> = (0..pts.len() as u64).collect();
        NeighborIndex::new(pts, &ids).graph(k)
    }

    /// The test at noise `sigma`, with the plane's typical neighbour
    /// distance (`k` points on a disk of unit density: 2/3 of √(k/π)).
    fn test(sigma: f64, k: usize) -> SurfaceTest {
        SurfaceTest {
            volume_spread: 3.0 * sigma,
            cap: 6.0 * sigma,
            typical_distance: 2.0 / 3.0 * (k as f64 / std::f64::consts::PI).sqrt(),
        }
    }

    /// Both steps of the test on a cloud whose normals are all vertical and
    /// whose influence regions are the whole neighbourhoods.
    fn sort(t: &SurfaceTest, pts: &[Vec3], g: &KnnGraph) -> Vec<Status> {
        let before: Vec<Status> = t
            .volumes(pts, g)
            .into_iter()
            .map(|v| if v { Status::Volume } else { Status::Surface })
            .collect();
        let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
        let spacing = range::mean_neighbor_distance(pts, g);
        t.classify(
            pts,
            &normals,
            g,
            &InfluenceRegions::all(g),
            &spacing,
            &before,
            pts.len(),
        )
    }

    #[test]
    fn a_plane_is_a_surface_and_a_point_above_it_an_outlier() {
        // 5 m up: beyond the plane points' own neighbourhoods (k = 16 on a
        // unit-spaced plane reaches about 2.3).
        let pts = plane(40, 0.05, &[[20.0, 20.0, 5.0]]);
        let g = graph(&pts, 16);
        let t = test(0.05, 16);
        assert!(t.volumes(&pts, &g).iter().all(|&v| !v));
        let st = sort(&t, &pts, &g);
        assert_eq!(st[pts.len() - 1], Status::Outlier);

        let surface = st.iter().filter(|&&s| s == Status::Surface).count();
        assert_eq!(surface, pts.len() - 1, "{:?}", &st[..10]);
    }

    #[test]
    fn a_volume_above_a_plane_is_held_back_and_the_plane_is_not() {
        // A 2 m deep cloud of points over the middle of the plane.
        let mut u = test_rng::unit(11);
        let crown: Vec<Vec3> = (0..2000)
            .map(|_| [15.0 + 10.0 * u(), 15.0 + 10.0 * u(), 3.0 + 2.0 * u()])
            .collect();
        let pts = plane(40, 0.05, &crown);
        let g = graph(&pts, 16);
        let t = test(0.05, 16);
        let volume = t.volumes(&pts, &g);
        let held = volume[1600..].iter().filter(|&&v| v).count();
        assert!(held > 1900, "{held} of 2000 crown points held back");
        let ground_held = volume[..1600].iter().filter(|&&v| v).count();
        assert_eq!(ground_held, 0);
    }

    #[test]
    fn a_bird_among_birds_is_isolated_from_the_scan() {
        let mut u = test_rng::unit(3);
        let birds: Vec<Vec3> = (0..20)
            .map(|_| [40.0 * u(), 40.0 * u(), 60.0 + 60.0 * u()])
            .collect();
        let pts = plane(40, 0.05, &birds);
        let g = graph(&pts, 16);
        let t = test(0.05, 16);
        let st = sort(&t, &pts, &g);
        assert!(
            st[1600..].iter().all(|&s| s == Status::Outlier),
            "{:?}",
            &st[1600..]
        );
    }
}
