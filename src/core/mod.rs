//! The algorithm of Hu, Peng and Forrest on one *region*.
//!
//! A region is a set of points of which the first `n_interior` are interior
//! and the rest halo. One pass is the paper's four steps:
//!
//! 1. [`neighbors`] and [`range`]: `N_k(i)`, PCA normals and surface
//!    variation (Eqs. 5–7), the automatic range bandwidths;
//! 2. [`meanshift`]: local modes and filtered normals (Eqs. 2, 3, 10, 11);
//! 3. [`cluster`]: mode similarity, influence regions `Q_i`, segments;
//! 4. [`filter`]: the trilateral filter along the filtered normal (Eqs. 12–14).
//!
//! Each step's file holds the portable code, which is the equation; its
//! hand-vectorised kernels, with the same bits, sit beside it, one file per
//! instruction set (`range/avx2.rs`, `meanshift/avx2.rs`, ...), and
//! [`simd`] says which instruction set runs ([`simd::Isa`]).
//!
//! Passes repeat steps 1–4 on the new positions. The neighbour *graph* is
//! built once, on the input positions, and kept: the paper's iteration "uses
//! the resulting adaptive neighbors as inputs to estimate range information"
//! and points move by a fraction of the spacing per pass, so re-querying the
//! tree would cost a k-NN search per pass for almost no change. Keeping the
//! graph also makes every dependency a graph hop, which is what lets a tile
//! know exactly which of its results are complete (see [`Region`]).
//!
//! The range bandwidths are global statistics of the whole cloud, recomputed
//! at every pass from the current range (the paper's rule). They are summed
//! exactly (fixed point), so their value does not depend on tiling.
//!
//! [`denoise`] runs the whole cloud as one region.

pub mod cluster;
pub mod filter;
pub mod geom;
pub mod meanshift;
pub mod neighbors;
pub mod noise;
pub mod params;
pub mod range;
pub mod sample;
pub mod sides;
pub mod simd;
pub mod surface;

/// Seeded xorshift64 sequences for the unit tests: reproducible random
/// input, the same generator in every module's tests.
#[cfg(test)]
pub(crate) mod test_rng {
    /// The raw xorshift64 sequence from `seed` (which must not be 0).
    pub fn bits(mut x: u64) -> impl FnMut() -> u64 {
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        }
    }

    /// Uniform values in [0, 1): the top 53 bits of [`bits`].
    pub fn unit(seed: u64) -> impl FnMut() -> f64 {
        let mut bits = bits(seed);
        move || (bits() >> 11) as f64 / (1u64 << 53) as f64
    }
}

use cluster::{InfluenceRegions, ModeSimilarity, Segments};
use filter::Trilateral;
use geom::Vec3;
use meanshift::{MeanShift, Mode};
use neighbors::{KnnGraph, NeighborIndex};
use noise::NoiseEstimate;
pub use params::{Cap, Clustering, Kernel, Method, Params};
use range::{Bandwidth, BandwidthSum, Range};
use rayon::prelude::*;
use serde::Serialize;
use sides::SideMask;
use simd::Isa;
use std::time::Instant;
pub use surface::{Status, SurfaceTest};

pub use crate::progress::{Progress, Silent};

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    /// The bounds of finite points; `None` when there are none.
    pub fn of(points: impl IntoIterator<Item = Vec3>) -> Option<Aabb> {
        let mut b: Option<Aabb> = None;
        for p in points {
            if !p.iter().all(|v| v.is_finite()) {
                continue;
            }
            let bb = b.get_or_insert(Aabb { min: p, max: p });
            for a in 0..3 {
                bb.min[a] = bb.min[a].min(p[a]);
                bb.max[a] = bb.max[a].max(p[a]);
            }
        }
        b
    }

    /// The smallest box holding `a` and `b`.
    pub fn union(a: Aabb, b: Aabb) -> Aabb {
        Aabb {
            min: [0, 1, 2].map(|i| a.min[i].min(b.min[i])),
            max: [0, 1, 2].map(|i| a.max[i].max(b.max[i])),
        }
    }

    /// Whether the ball of radius `r` around `p` lies inside the box.
    pub fn contains_ball(&self, p: Vec3, r: f64) -> bool {
        (0..3).all(|a| p[a] - r >= self.min[a] && p[a] + r <= self.max[a])
    }
}

/// The settings of one run once the automatic choices are made.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    pub params: Params,
    /// The neighbourhood size used.
    pub k: usize,
    /// The number of passes used.
    pub iterations: usize,
    /// The octree cell size (absolute), for `Clustering::Octree`.
    pub octree_cell: f64,
    /// The noise estimate the choices came from, if one was made.
    pub noise: Option<NoiseEstimate>,
    /// Which points are surface samples ([`surface`]); `None`: all are.
    pub surface: Option<SurfaceTest>,
}

impl Settings {
    /// Settings from explicit values only (no estimate), e.g. for a tile
    /// whose global quantities were decided elsewhere.
    pub fn explicit(params: Params, k: usize, iterations: usize, spacing: f64) -> Settings {
        Settings {
            octree_cell: params.mode_radius * spacing,
            params,
            k,
            iterations,
            noise: None,
            surface: None,
        }
    }

    /// Whether the surface test sorts the points (volumes, outliers) in the
    /// first pass: for the mean-shift method, whose influence regions the
    /// test reads. The cap holds for every method.
    pub fn sorts_points(&self) -> bool {
        self.surface.is_some() && self.params.method == Method::MeanShift
    }

    /// The bandwidth of a pass: the user's, where given, else the automatic one.
    pub fn bandwidth(&self, automatic: Bandwidth) -> Bandwidth {
        Bandwidth {
            normal: self.params.h_normal.unwrap_or(automatic.normal),
            curvature: self.params.h_curvature.unwrap_or(automatic.curvature),
        }
    }
}

/// Figures of one pass, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PassStats {
    pub bandwidth: Option<Bandwidth>,
    /// Mean and largest number of mean-shift steps.
    pub shift_steps_mean: f64,
    pub shift_steps_max: u32,
    /// Mean size of the influence regions `Q_i`.
    pub influence_mean: f64,
    /// RMS of the displacement along the normal.
    pub displacement_rms: f64,
    /// Points whose neighbourhood holds both faces of a thin part
    /// ([`sides`]).
    pub thin_part_points: usize,
    /// Seconds per step: range, mean shift, clustering, filter.
    pub seconds: StepSeconds,
}

/// Seconds spent per step of one pass.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepSeconds {
    pub range: f64,
    pub mean_shift: f64,
    pub clustering: f64,
    pub filter: f64,
}

/// `ok` with every point from `upto` on marked incomplete: a step computed
/// only for the first `upto` points.
fn first_only(mut ok: Vec<bool>, upto: usize) -> Vec<bool> {
    if let Some(rest) = ok.get_mut(upto..) {
        rest.fill(false);
    }
    ok
}

/// A region: the points of one tile with its halo, or the whole cloud.
///
/// Besides results, a region knows which of them are *complete*: computed
/// from exactly the inputs the whole cloud would have given. A point's
/// neighbourhood is complete when its k-NN ball lies inside the box the
/// points were loaded from; each later step is complete where the step's
/// inputs (its own and its neighbours') were. After the last pass,
/// [`Region::complete`] tells which interior results can be trusted and
/// which need a larger halo.
pub struct Region {
    /// Current positions, in the region's local order.
    pub positions: Vec<Vec3>,
    /// Global point index of each local point.
    pub ids: Vec<u64>,
    /// Points `0..n_interior` are interior.
    pub n_interior: usize,
    graph: KnnGraph,
    /// Whether each current position is complete.
    valid: Vec<bool>,
    ranges: Vec<Range>,
    range_valid: Vec<bool>,
    spacing: Vec<f64>,
    /// Output normals of the last pass (filtered normals, or PCA normals for
    /// the bilateral and Laplacian methods).
    pub normals: Vec<Vec3>,
    /// Segment labels of the last pass (mean-shift method only).
    pub labels: Option<Vec<u64>>,
    /// What each point is ([`surface`]); empty: every point a surface
    /// sample. Only surface points take part in the bandwidths and move.
    status: Vec<Status>,
    /// Whether each point is in the bandwidth sample ([`sample`]); empty:
    /// every point is.
    in_sample: Vec<bool>,
    passes: usize,
    /// Points in order of graph hops from the interior: `hop_ends[d]` of
    /// them lie within `d` hops ([`Region::set_hop_ends`]); empty: every
    /// step is computed for every point.
    hop_ends: Vec<usize>,
    /// The points [`Region::estimate_range`]'s side test refitted, at the
    /// current positions, for [`Region::filter_pass`]'s ([`sides`]), and
    /// how many leading points the refit tested.
    refitted: Option<(sides::Refitted, usize)>,
}

/// Hops from a region's interior at which a pass's results are read by
/// its kept results, when another pass follows: the interior's bandwidth
/// terms read the next ranges one hop out, which read the new positions
/// (the filter, and the influence regions it reads) two hops out, which
/// read modes and side masks three hops out, which read the given ranges
/// four hops out. In the last pass only the interior's new positions,
/// normals and labels are kept: the filter and influence regions at 0
/// hops, the modes at 1. (Labels need only the interior's edges: every
/// edge of the whole cloud's graph is an interior edge of some region.)
const FILTER_HOPS_BEFORE_ANOTHER_PASS: usize = 2;
/// The next pass's ranges: read by the interior's bandwidth terms.
const RANGE_HOPS: usize = 1;

impl Region {
    /// Builds `N_k(i)` for every point. `loaded` is the box every point of
    /// the cloud inside which is present in the region; `None` means the
    /// region is the whole cloud.
    pub fn new(
        positions: Vec<Vec3>,
        ids: Vec<u64>,
        n_interior: usize,
        loaded: Option<Aabb>,
        k: usize,
    ) -> Region {
        let graph = NeighborIndex::new(&positions, &ids).graph(k);
        Region::with_graph(positions, ids, n_interior, loaded, graph)
    }

    /// A region with a prebuilt graph (its rows in local order).
    pub fn with_graph(
        positions: Vec<Vec3>,
        ids: Vec<u64>,
        n_interior: usize,
        loaded: Option<Aabb>,
        graph: KnnGraph,
    ) -> Region {
        let n = positions.len();
        let valid = match loaded {
            None => vec![true; n],
            Some(b) => (0..n)
                .into_par_iter()
                .map(|i| {
                    // Tree distances are of rotated coordinates: allow for
                    // their rounding with a relative margin.
                    let r = graph.radius(i) * (1.0 + 1e-9) + 1e-12;
                    b.contains_ball(positions[i], r)
                })
                .collect(),
        };
        Region {
            positions,
            ids,
            n_interior,
            graph,
            valid,
            ranges: Vec::new(),
            range_valid: Vec::new(),
            spacing: Vec::new(),
            normals: Vec::new(),
            labels: None,
            status: Vec::new(),
            in_sample: Vec::new(),
            passes: 0,
            hop_ends: Vec::new(),
            refitted: None,
        }
    }

    /// Declares the points ordered by graph hops from the interior:
    /// `ends[d]` of them (a prefix) lie within `d` hops of it. Each step of
    /// a pass is then computed only as far out as a kept result reads it
    /// (see [`FILTER_HOPS_BEFORE_ANOTHER_PASS`]); the points beyond get
    /// placeholder results marked incomplete, so a shortfall shows in
    /// [`Region::complete`] and the bandwidth terms, never as a silent
    /// difference.
    pub fn set_hop_ends(&mut self, ends: Vec<usize>) {
        self.hop_ends = ends;
    }

    /// Points within `hops` hops of the interior (all without hop ends).
    fn within(&self, hops: usize) -> usize {
        self.hop_ends
            .get(hops)
            .map_or(self.len(), |&e| e.min(self.len()))
    }

    /// The region's positions, ids and graph, for their memory to be
    /// reused by the next region (the tiled engine's sweeps).
    pub fn into_buffers(self) -> (Vec<Vec3>, Vec<u64>, KnnGraph) {
        (self.positions, self.ids, self.graph)
    }

    /// The neighbour graph.
    pub fn graph(&self) -> &KnnGraph {
        &self.graph
    }

    /// Number of points (interior and halo).
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the region is empty.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Whether each point's current position is complete.
    pub fn complete(&self) -> &[bool] {
        &self.valid
    }

    /// Step 1 at the current positions: ranges and local spacing.
    pub fn estimate_range(&mut self) {
        self.estimate_range_upto(self.within(RANGE_HOPS));
    }

    /// Step 1 of pass `pass` (from 0) at the current positions, as far as
    /// `hops` hops from the interior, for a region whose ranges are not
    /// kept between passes (out of core, [`crate::ooc::TempSpace::Small`]):
    /// its points' ranges as the whole cloud's step 1 of that pass gives
    /// them, thin parts refitted from the second pass on.
    pub fn estimate_range_of_pass(&mut self, pass: usize, hops: usize) {
        self.passes = pass;
        self.estimate_range_upto(self.within(hops));
    }

    /// Step 1 for the first `upto` points.
    fn estimate_range_upto(&mut self, upto: usize) {
        (self.ranges, self.spacing) = range::estimate_with_spacing_of_first(
            Isa::detect(),
            &self.positions,
            &self.graph,
            upto,
        );
        // Thin parts, from the second pass on ([`sides`]): a point whose
        // neighbourhood holds both faces is fitted to its own. `passes`
        // counts the passes this region ran on its positions: 0 at the
        // input positions (in memory and in the tiled engine's first
        // sweep), at least 1 wherever they are a pass's output.
        self.refitted = (self.passes > 0).then(|| {
            let r = sides::refit_ranges(&self.positions, &self.graph, &mut self.ranges, upto);
            (r, upto)
        });
        self.range_valid = first_only(self.graph.hop(&self.valid), upto);
    }

    /// Whether point `i`'s range, as last estimated, was refitted to its
    /// own side of a thin part ([`sides::refit_ranges`]).
    pub fn refitted(&self, i: usize) -> bool {
        self.refitted.as_ref().is_some_and(|(r, _)| r.split(i))
    }

    /// The range `p_i^r` of each point, as last estimated or set.
    pub fn ranges(&self) -> &[Range] {
        &self.ranges
    }

    /// Step 1 with ranges computed elsewhere at the current positions (out
    /// of core: by the regions owning the points, which saw their whole
    /// neighbourhoods), exact for every point: a range is complete wherever
    /// the point itself is, without the hop [`Region::estimate_range`]
    /// needs. The spacing is derived as there.
    ///
    /// `refitted`: for each point, whether its range was refitted to its
    /// own side ([`Region::refitted`] where it was estimated), so that the
    /// next pass's side test tests only those; `None`: not known, every
    /// point is tested.
    pub fn set_ranges(&mut self, ranges: Vec<Range>, refitted: Option<Vec<bool>>) {
        assert_eq!(ranges.len(), self.positions.len());
        assert!(refitted.as_ref().is_none_or(|r| r.len() == ranges.len()));
        self.ranges = ranges;
        self.refitted = refitted.map(|r| (sides::Refitted::from_split(r), self.positions.len()));
        self.spacing = range::mean_neighbor_distance(&self.positions, &self.graph);
        self.range_valid = self.valid.clone();
    }

    /// Before the first bandwidth, at the input positions: the points whose
    /// neighbourhoods are volumes are held back ([`SurfaceTest::volumes`]),
    /// from the bandwidths and from moving. Requires the ranges.
    pub fn hold_volumes(&mut self, test: &SurfaceTest) {
        self.status = test
            .volumes(&self.positions, &self.graph)
            .into_iter()
            .map(|v| if v { Status::Volume } else { Status::Surface })
            .collect();
    }

    /// What each point is; empty when every point is a surface sample.
    pub fn status(&self) -> &[Status] {
        &self.status
    }

    /// The status of every point, decided elsewhere (out of core: by the
    /// regions owning the points).
    pub fn set_status(&mut self, status: Vec<Status>) {
        assert!(status.is_empty() || status.len() == self.positions.len());
        self.status = status;
    }

    /// Which points are in the bandwidth sample (decided on the input
    /// positions, [`sample::members`]); empty: every point.
    pub fn set_sample(&mut self, in_sample: Vec<bool>) {
        assert!(in_sample.is_empty() || in_sample.len() == self.positions.len());
        self.in_sample = in_sample;
    }

    /// Whether point `i` is in the bandwidth sample.
    pub fn sampled(&self, i: usize) -> bool {
        self.in_sample.get(i).is_none_or(|&s| s)
    }

    fn is_surface(&self, i: usize) -> bool {
        self.status.get(i).is_none_or(|&s| s == Status::Surface)
    }

    /// This region's part of the automatic bandwidth: the exact sum of
    /// `L∞^i` over its interior surface points in the sample (those whose
    /// terms are complete). A volume's random normals would widen the
    /// bandwidths until the mean shift no longer told the faces of an edge
    /// apart.
    pub fn bandwidth_terms(&self) -> BandwidthSum {
        let complete = self.graph.hop(&self.range_valid);
        let selected = (0..self.n_interior)
            .into_par_iter()
            .filter(move |&i| complete[i] && self.is_surface(i) && self.sampled(i));
        BandwidthSum::accumulate(&self.ranges, &self.graph, selected)
    }

    /// Steps 2–4 of pass `pass` (from 0) with the given bandwidth; the last
    /// pass computes the segment labels too, where `Params::segment_labels`
    /// asks for them; the first sorts the points ([`surface`]) after step 3.
    /// Requires [`Region::estimate_range`] first.
    pub fn filter_pass(&mut self, s: &Settings, bandwidth: Bandwidth, pass: usize) -> PassStats {
        let last = pass + 1 == s.iterations;
        let p = &s.params;
        // How far out each step is computed: the filter and influence
        // regions, then the modes and side masks one hop further.
        let filter_hops = if last {
            0
        } else {
            FILTER_HOPS_BEFORE_ANOTHER_PASS
        };
        let (filter_upto, mode_upto) = (self.within(filter_hops), self.within(filter_hops + 1));
        let mut stats = PassStats {
            bandwidth: Some(bandwidth),
            ..Default::default()
        };
        let method = p.method;
        // Thin parts, from the second pass on: each point's neighbours on
        // its own face (steps 2-4). On the input the two faces' noise
        // overlaps and the test splits few neighbourhoods (a thin plate
        // 4σ thick at σ = 0.5 %: 173 of 100 000), at the test's cost.
        // The refit's decisions, where it tested every point the mask does.
        let refitted = self
            .refitted
            .take()
            .filter(|&(_, tested)| tested >= mode_upto)
            .map(|(r, _)| r);
        let sides = (method != Method::Laplacian && pass > 0)
            .then(|| match &refitted {
                Some(r) => SideMask::find_refitted(
                    &self.positions,
                    &self.ranges,
                    &self.graph,
                    r,
                    mode_upto,
                ),
                None => SideMask::find(&self.positions, &self.ranges, &self.graph, mode_upto),
            })
            .flatten();
        stats.thin_part_points = sides.as_ref().map_or(0, SideMask::count);
        if method == Method::Laplacian {
            let t = Instant::now();
            let next = filter::laplacian(&self.positions, &self.graph);
            stats.displacement_rms = rms_moved(&self.positions, &next);
            self.positions = next;
            self.valid = self.graph.hop(&self.valid);
            self.normals = self.ranges.iter().map(|r| r.n).collect();
            stats.seconds.filter = t.elapsed().as_secs_f64();
            self.passes += 1;
            return stats;
        }

        // Step 2: modes and filtered normals.
        let t = Instant::now();
        let (modes, mode_valid): (Option<Vec<Mode>>, Vec<bool>) = if method == Method::Bilateral {
            (None, self.range_valid.clone())
        } else {
            let ms = MeanShift {
                kernel: p.kernel,
                bandwidth,
                max_steps: p.max_shift_steps,
                epsilon: p.shift_epsilon,
            };
            let modes = ms.modes_of_first(
                Isa::detect(),
                &self.positions,
                &self.ranges,
                &self.graph,
                sides.as_ref(),
                mode_upto,
            );
            // One parallel read of the modes for both figures (integers: the
            // same in any thread count); two serial ones were a tenth of
            // the step at 1 M points.
            let (steps, max) = modes
                .par_iter()
                .map(|m| (m.steps as u64, m.steps))
                .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1.max(b.1)));
            stats.shift_steps_mean = steps as f64 / modes.len().max(1) as f64;
            stats.shift_steps_max = max;
            let valid = first_only(self.graph.hop(&self.range_valid), mode_upto);
            (Some(modes), valid)
        };
        stats.seconds.mean_shift = t.elapsed().as_secs_f64();

        // Step 3: influence regions.
        let t = Instant::now();
        let (regions, filter_valid) = match (&modes, method) {
            (Some(modes), Method::MeanShift) => {
                let sim = ModeSimilarity {
                    clustering: p.clustering,
                    bandwidth,
                    radius: match p.clustering {
                        Clustering::Pairwise => p.mode_radius,
                        Clustering::Octree => s.octree_cell,
                    },
                };
                let mut regions = sim.influence_regions_of_first(
                    Isa::detect(),
                    modes,
                    &self.spacing,
                    &self.graph,
                    filter_upto,
                );
                if let Some(m) = &sides {
                    regions.keep_sides(m);
                }
                let q_valid = first_only(self.graph.hop(&mode_valid), filter_upto);
                if last && p.segment_labels {
                    self.labels = Some(Segments::labels(&self.graph, &regions, &self.ids, |i| {
                        q_valid[i]
                    }));
                }
                (regions, q_valid)
            }
            _ => {
                let mut all = InfluenceRegions::all(&self.graph);
                if let Some(m) = &sides {
                    all.keep_sides(m);
                }
                (all, mode_valid)
            }
        };
        stats.influence_mean = regions.total() as f64 / self.len().max(1) as f64;
        stats.seconds.clustering = t.elapsed().as_secs_f64();

        let normals: Vec<Vec3> = match &modes {
            Some(m) => m.par_iter().map(|m| m.range.n).collect(),
            None => self.ranges.par_iter().map(|r| r.n).collect(),
        };
        // Beyond the paper: which points are surface samples, from the
        // first pass's influence regions (complete where they are).
        if let (0, Some(test), true) = (pass, &s.surface, s.sorts_points()) {
            self.status = test.classify(
                &self.positions,
                &normals,
                &self.graph,
                &regions,
                &self.spacing,
                &self.status,
                filter_upto,
            );
        }

        // Step 4: move along the filtered normal (surface points only).
        let t = Instant::now();
        let tri = Trilateral {
            spatial: p.sigma_spatial,
            offset: p.sigma_offset,
            offset_floor: s.noise.map_or(0.0, |e| e.sigma),
            curvature: if method == Method::Bilateral {
                f64::INFINITY
            } else {
                p.sigma_curvature * bandwidth.curvature
            },
        };
        let (mut next, mut w) = tri.apply_to_first(
            Isa::detect(),
            &self.positions,
            &self.ranges,
            &normals,
            &self.graph,
            &regions,
            &self.spacing,
            filter_upto,
        );
        if !self.status.is_empty() {
            next.par_iter_mut()
                .zip(w.par_iter_mut())
                .zip(self.status.par_iter().zip(&self.positions))
                .filter(|(_, (&st, _))| st != Status::Surface)
                .for_each(|((p, w), (_, &here))| {
                    *p = here;
                    *w = 0.0;
                });
        }
        stats.displacement_rms =
            (w.iter().map(|w| w * w).sum::<f64>() / w.len().max(1) as f64).sqrt();
        self.positions = next;
        self.valid = first_only(filter_valid, filter_upto);
        self.normals = normals;
        stats.seconds.filter = t.elapsed().as_secs_f64();
        self.passes += 1;
        stats
    }
}

fn rms_moved(a: &[Vec3], b: &[Vec3]) -> f64 {
    let s: f64 = a.iter().zip(b).map(|(p, q)| geom::dist2(*p, *q)).sum();
    (s / a.len().max(1) as f64).sqrt()
}

/// Morton (Z-order) code of a point quantised to 21 bits per axis inside
/// `bounds`: sorting by it makes k-NN queries cache-friendly.
pub fn morton_code(p: Vec3, bounds: &Aabb) -> u64 {
    fn spread(mut x: u64) -> u64 {
        x &= 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        x = (x | x << 2) & 0x1249249249249249;
        x
    }
    let mut c = 0u64;
    for a in 0..3 {
        let ext = (bounds.max[a] - bounds.min[a]).max(1e-300);
        let q = ((p[a] - bounds.min[a]) / ext * 2_097_151.0).clamp(0.0, 2_097_151.0) as u64;
        c |= spread(q) << a;
    }
    c
}

/// Result of denoising a cloud.
#[derive(Clone, Debug)]
pub struct Denoised {
    /// New positions, in input order; non-finite inputs are left as they were.
    pub positions: Vec<Vec3>,
    /// Output normals (unit, sign arbitrary); zero for non-finite inputs.
    pub normals: Vec<Vec3>,
    /// Segment labels (the smallest point index of each segment), for the
    /// mean-shift method; `u64::MAX` for non-finite inputs.
    pub labels: Option<Vec<u64>>,
    /// What each point is ([`surface`]): only surface points moved, and
    /// outliers ([`Status::is_noise`]) are where they were. `Surface` for
    /// the points that took no part.
    pub status: Vec<Status>,
    /// What was done and how long it took.
    pub report: Report,
}

/// Parameters used, counts and per-step times of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub settings: Settings,
    pub points: usize,
    /// Points with a non-finite coordinate, left where they were.
    pub non_finite: usize,
    /// Points denoised: finite and selected.
    pub taking_part: usize,
    pub seconds_noise_estimate: f64,
    pub seconds_neighbors: f64,
    pub passes: Vec<PassStats>,
    pub seconds_total: f64,
}

/// Resolves the automatic choices (k and iterations from the noise
/// estimate) for a cloud whose points are all in `index`.
pub fn resolve(
    params: &Params,
    positions: &[Vec3],
    index: &NeighborIndex,
    n_total: u64,
) -> Settings {
    let noise = (params.needs_noise_estimate() && positions.len() > 1)
        .then(|| noise::estimate(positions, index, n_total));
    Settings::from_estimate(params, noise)
}

impl Settings {
    /// The settings once the noise is estimated (or not needed): the
    /// automatic k and passes, and the surface test at that noise.
    pub fn from_estimate(params: &Params, noise: Option<NoiseEstimate>) -> Settings {
        let (k_auto, it_auto) = noise
            .as_ref()
            .map_or((12, 1), noise::choose_k_and_iterations);
        let spacing = noise.as_ref().map_or(1.0, |e| e.spacing);
        let mut s = Settings::explicit(
            params.clone(),
            params.k.unwrap_or(k_auto),
            params.iterations.unwrap_or(it_auto),
            spacing,
        );
        s.surface = noise
            .as_ref()
            .and_then(|e| SurfaceTest::new(params, e, s.k));
        s.noise = noise;
        s
    }
}

/// The local index of a point that is not in the region (a non-finite one).
const NOT_LOCAL: u32 = u32::MAX;

/// Denoises a whole cloud in memory: the region whose points are all interior.
pub fn denoise(
    input: &[Vec3],
    params: &Params,
    progress: &dyn Progress,
) -> crate::Result<Denoised> {
    denoise_selected(input, None, params, progress)
}

/// [`denoise`] on the points that take part: the finite ones that
/// `selected` (one byte a point, non-zero: selected; `None`: all) selects.
/// The others keep their position and are in no neighbourhood.
pub fn denoise_selected(
    input: &[Vec3],
    selected: Option<&[u8]>,
    params: &Params,
    progress: &dyn Progress,
) -> crate::Result<Denoised> {
    let go_on = |_: &Settings, _: usize| true;
    denoise_if(input, selected, params, progress, &go_on).map(|d| d.expect("always goes on"))
}

/// [`denoise_selected`], asking `go_on(settings, points taking part)` once
/// the settings are known (the noise estimate made, before the k-NN graph):
/// `None` when it says no. A caller whose memory depends on k (the job's
/// choice of path) decides there, without a second noise estimate.
pub fn denoise_if(
    input: &[Vec3],
    selected: Option<&[u8]>,
    params: &Params,
    progress: &dyn Progress,
    go_on: &dyn Fn(&Settings, usize) -> bool,
) -> crate::Result<Option<Denoised>> {
    params.validate()?;
    if let Some(sel) = selected {
        if sel.len() != input.len() {
            return Err(crate::Error::InvalidParameter {
                name: "selection",
                what: format!("{} flags for {} points", sel.len(), input.len()),
            });
        }
    }
    let start = Instant::now();
    // Non-finite points take no part: they keep their position.
    let is_finite = |i: &usize| input[*i].iter().all(|v| v.is_finite());
    let non_finite = input.len() - (0..input.len()).filter(is_finite).count();
    let finite: Vec<usize> = (0..input.len())
        .filter(|i| is_finite(i) && selected.is_none_or(|s| s[*i] != 0))
        .collect();
    let bounds = Aabb::of(finite.iter().map(|&i| input[i]));
    let Some(bounds) = bounds else {
        return Ok(Some(Denoised {
            positions: input.to_vec(),
            normals: vec![[0.0; 3]; input.len()],
            labels: (params.method == Method::MeanShift).then(|| vec![u64::MAX; input.len()]),
            status: vec![Status::Surface; input.len()],
            report: Report {
                settings: Settings::explicit(
                    params.clone(),
                    params.k.unwrap_or(12),
                    params.iterations.unwrap_or(1),
                    1.0,
                ),
                points: input.len(),
                non_finite,
                taking_part: 0,
                seconds_noise_estimate: 0.0,
                seconds_neighbors: 0.0,
                passes: Vec::new(),
                seconds_total: start.elapsed().as_secs_f64(),
            },
        }));
    };
    // Local coordinates relative to the cloud's lower corner, points in
    // Morton order (a locality order for the tree; results do not depend
    // on it, since neighbourhoods are ordered by global index on ties).
    let origin = bounds.min;
    let mut order: Vec<(u64, u64)> = finite
        .par_iter()
        .map(|&i| (morton_code(input[i], &bounds), i as u64))
        .collect();
    order.par_sort_unstable();
    let ids: Vec<u64> = order.iter().map(|&(_, i)| i).collect();
    let local: Vec<Vec3> = ids
        .par_iter()
        .map(|&i| geom::sub(input[i as usize], origin))
        .collect();

    let t = Instant::now();
    progress.begin("neighbours", local.len() as u64);
    let index = NeighborIndex::new(&local, &ids);
    let settings = resolve(params, &local, &index, local.len() as u64);
    let seconds_noise_estimate = t.elapsed().as_secs_f64();
    if !go_on(&settings, local.len()) {
        progress.end("neighbours");
        return Ok(None);
    }
    let t = Instant::now();
    let graph = index.graph(settings.k);
    drop(index);
    progress.end("neighbours");
    let seconds_neighbors = t.elapsed().as_secs_f64();

    let n = local.len();
    let sample = sample::BandwidthSample::choose(&sample::DensityGrid::counted(
        geom::sub(bounds.max, origin),
        &local,
    ));
    let in_sample = sample::members(sample.as_ref(), &local);
    let mut region = Region::with_graph(local, ids, n, None, graph);
    region.set_sample(in_sample);
    let mut passes = Vec::new();
    for pass in 0..settings.iterations {
        let t = Instant::now();
        progress.begin("range", n as u64);
        region.estimate_range();
        if let (0, Some(test), true) = (pass, &settings.surface, settings.sorts_points()) {
            region.hold_volumes(test);
        }
        let automatic = region.bandwidth_terms().bandwidth(settings.k);
        progress.end("range");
        let range_seconds = t.elapsed().as_secs_f64();
        progress.begin("filter", n as u64);
        let mut st = region.filter_pass(&settings, settings.bandwidth(automatic), pass);
        st.seconds.range = range_seconds;
        progress.end("filter");
        passes.push(st);
    }
    if settings.iterations == 0 {
        region.estimate_range();
        region.normals = region.ranges.iter().map(|r| r.n).collect();
    }

    // The results in input order, gathered in parallel through the inverse
    // of the Morton order (a scatter by id, on one thread, took 1 % of a
    // fandisk run).
    let mut local_of = vec![NOT_LOCAL; input.len()];
    for (local_i, &id) in region.ids.iter().enumerate() {
        local_of[id as usize] = local_i as u32;
    }
    let status_of = |l: usize| region.status.get(l).copied().unwrap_or_default();
    let ((out_pos, out_n), status): ((Vec<Vec3>, Vec<Vec3>), Vec<Status>) = local_of
        .par_iter()
        .zip(input)
        .map(|(&l, &p)| match l {
            NOT_LOCAL => ((p, [0.0; 3]), Status::Surface),
            l => {
                let l = l as usize;
                let (out, st) = settings.surface.as_ref().map_or(
                    (geom::add(region.positions[l], origin), Status::Surface),
                    |t| t.output(p, region.positions[l], origin, status_of(l)),
                );
                ((out, region.normals[l]), st)
            }
        })
        .unzip();
    let labels = region.labels.as_ref().map(|rl| {
        local_of
            .par_iter()
            .map(|&l| match l {
                NOT_LOCAL => u64::MAX,
                l => rl[l as usize],
            })
            .collect()
    });
    Ok(Some(Denoised {
        positions: out_pos,
        normals: out_n,
        labels,
        status,
        report: Report {
            settings,
            points: input.len(),
            non_finite,
            taking_part: n,
            seconds_noise_estimate,
            seconds_neighbors,
            passes,
            seconds_total: start.elapsed().as_secs_f64(),
        },
    }))
}

/// Estimates the noise level and spacing of a whole cloud (for `info`);
/// `None` when it has fewer than two finite points.
pub fn estimate_noise(input: &[Vec3]) -> Option<NoiseEstimate> {
    let ids: Vec<u64> = (0..input.len() as u64)
        .filter(|&i| input[i as usize].iter().all(|v| v.is_finite()))
        .collect();
    if ids.len() < 2 {
        return None;
    }
    let bounds = Aabb::of(ids.iter().map(|&i| input[i as usize]))?;
    let local: Vec<Vec3> = ids
        .iter()
        .map(|&i| geom::sub(input[i as usize], bounds.min))
        .collect();
    let index = NeighborIndex::new(&local, &ids);
    Some(noise::estimate(&local, &index, input.len() as u64))
}
