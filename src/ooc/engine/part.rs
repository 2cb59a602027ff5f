//! A run over part of a larger scan: a shard of a catalog, or the plan's
//! bandwidth-sample blocks. The whole scan's global quantities (local
//! origin, noise estimate, sample, bandwidths) are given, and the part holds
//! every point of the whole scan inside its *trusted* boxes. A point whose
//! k-NN ball leaves them may have a neighbourhood the whole scan would not
//! give it: it is *tainted*, and so is every point whose results depend on
//! it. Each sweep spreads taint [`super::HOPS`] graph hops (one more with
//! [`super::TempSpace::Small`]) — the reach of a sweep's
//! dependencies — exactly as the results themselves spread, through the
//! owner-written per-point flags. A needed point still clean at the end has
//! the whole scan's results bit for bit; the caller widens the trusted boxes
//! when one is not.

use crate::core::geom::Vec3;
use crate::core::neighbors::KnnGraph;
use crate::core::noise::NoiseEstimate;
use crate::core::range::Bandwidth;
use crate::core::sample::BandwidthSample;
use crate::core::Aabb;
use rayon::prelude::*;

/// What a part run is given of the whole scan.
#[derive(Clone, Debug)]
pub struct Part {
    /// The whole scan's local origin (its taking-part points' lower corner).
    pub origin: Vec3,
    /// Points taking part in the whole scan.
    pub taking_part: u64,
    /// The whole scan's noise estimate (the automatic settings come from it).
    pub noise: Option<NoiseEstimate>,
    pub sample: Option<BandwidthSample>,
    /// The bandwidth of each pass; `None`: from the part's own sample terms
    /// (right when the part holds every sample point, clean).
    pub bandwidths: Option<Vec<Bandwidth>>,
    /// Boxes (global coordinates) inside which the part holds every point
    /// of the whole scan.
    pub trusted: Vec<Aabb>,
    /// Which results must be exact.
    pub needed: Needed,
}

/// The points of a part whose results the caller keeps.
#[derive(Clone, Debug)]
pub enum Needed {
    /// These ranges of the part's point indices.
    Ranges(Vec<std::ops::Range<u64>>),
    /// The bandwidth-sample points (the plan's block run).
    Sample,
}

/// The flag bits of a point: bit 0 in the sample; bits 1 and 2 tainted as
/// of an even or odd sweep (a sweep reads the previous sweep's bit of every
/// point it holds while the owners write the next).
pub(super) const IN_SAMPLE: u8 = 1;

/// The taint bit written by sweep `s` (0: the regions stage).
#[inline]
pub(super) fn taint_bit(s: usize) -> u8 {
    2 << (s & 1)
}

impl Part {
    /// The trusted boxes in local coordinates.
    pub(super) fn local_trusted(&self) -> Vec<Aabb> {
        self.trusted
            .iter()
            .map(|b| Aabb {
                min: [0, 1, 2].map(|a| b.min[a] - self.origin[a]),
                max: [0, 1, 2].map(|a| b.max[a] - self.origin[a]),
            })
            .collect()
    }
}

/// Sweep 0's taint: the points whose k-NN ball (at the input positions
/// `pos`) leaves every trusted box (`trusted`, local coordinates), spread
/// `hops` hops (a sweep's reach, [`super::Reach`]).
pub(super) fn first_taint(
    trusted: &[Aabb],
    pos: &[Vec3],
    graph: &KnnGraph,
    hops: usize,
) -> Vec<bool> {
    let t = (0..pos.len())
        .into_par_iter()
        .map(|i| {
            // The margin the core allows for the tree's rounding, and more.
            let r = graph.radius(i) * (1.0 + 1e-6) + 1e-9;
            !trusted.iter().any(|b| b.contains_ball(pos[i], r))
        })
        .collect();
    spread(t, graph, hops)
}

/// Taint spread `hops` hops along the graph: a point is tainted when it or
/// a neighbour was, hop after hop.
pub(super) fn spread(mut t: Vec<bool>, graph: &KnnGraph, hops: usize) -> Vec<bool> {
    for _ in 0..hops {
        if !t.iter().any(|&v| v) {
            break;
        }
        t = (0..t.len())
            .into_par_iter()
            .map(|i| t[i] || graph.of(i).iter().any(|&j| t[j as usize]))
            .collect();
    }
    t
}
