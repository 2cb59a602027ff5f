//! Step 4: trilateral vertex estimation (Eqs. 12–14), and the Laplacian
//! baseline.
//!
//! With `n = n_i*`, `v_i' = v_i + w_i n` (Eq. 12) where
//! `w_i = Σ_{q ∈ Q_i} g_q <n, v_q - v_i> / Σ g_q` (Eq. 13) and
//! `g_q = G(|v_i - v_q|; s_d) · G(<n, v_q - v_i>; s_h) · G(|H_i - H_q|; s_H)`
//! (Eq. 14). Two choices differ from the paper as printed (DESIGN §1): the
//! offset is `<n, q - v>` (Eq. 13 as printed pushes points away from their
//! neighbours; this is the bilateral filter's sign, the one that smooths),
//! and the third factor is a Gaussian of the curvature difference itself, so
//! a large difference gives a small weight and ridges are kept.
//!
//! All points move at once: each reads only the old positions, so the result
//! does not depend on the order points are visited in.

use super::cluster::InfluenceRegions;
use super::geom::{self, Vec3};
use super::neighbors::KnnGraph;
use super::range::Range;
use rayon::prelude::*;

/// Kernel widths of Eq. 14. The spatial and offset widths are per point
/// (multiples of its local spacing); `s_H = ∞` turns the filter into the
/// bilateral one.
#[derive(Clone, Copy, Debug)]
pub struct Trilateral {
    /// `s_d` per unit of local spacing.
    pub spatial: f64,
    /// `s_h` per unit of local spacing.
    pub offset: f64,
    /// The unit of `s_h` is never below this length (the estimated noise
    /// σ; 0 for none): a kernel narrower than the noise would keep each
    /// point near the neighbours that share its noise, and preserve the
    /// noise as if it were a feature.
    pub offset_floor: f64,
    /// `s_H`, absolute; `f64::INFINITY` disables the curvature kernel.
    pub curvature: f64,
}

impl Trilateral {
    /// `w_i` of Eq. 13 for one point: its position and range, its normal,
    /// `N_k(i)` with the flags of `Q_i`, and its local spacing.
    #[allow(clippy::too_many_arguments)]
    pub fn offset_of(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        n: Vec3,
        nb: &[u32],
        in_region: &[bool],
        spacing: f64,
    ) -> f64 {
        let sd = self.spatial * spacing;
        let sh = self.offset * spacing.max(self.offset_floor);
        if sd <= 0.0 || sh <= 0.0 {
            return 0.0;
        }
        let (inv_d, inv_h) = (0.5 / (sd * sd), 0.5 / (sh * sh));
        let inv_c = if self.curvature.is_finite() {
            0.5 / (self.curvature * self.curvature)
        } else {
            0.0
        };
        let vi = positions[i];
        let hi = ranges[i].h;
        // Eq. 14's exponent and the offset per neighbour in full precision,
        // LANES at a time; the weights in single precision, a loop that
        // vectorises (the exponential is most of the cost). Members outside
        // `Q_i` get an exponent of -∞: a weight of exactly 0.
        const LANES: usize = 8;
        let (mut num, mut den) = ([0.0f32; LANES], [0.0f32; LANES]);
        for (nb, in_region) in nb.chunks(LANES).zip(in_region.chunks(LANES)) {
            let (mut arg, mut t) = ([f32::NEG_INFINITY; LANES], [0.0f32; LANES]);
            for (l, (&j, &member)) in nb.iter().zip(in_region).enumerate() {
                if !member {
                    continue;
                }
                let d = geom::sub(positions[j as usize], vi);
                let tj = geom::dot(n, d);
                let dh = hi - ranges[j as usize].h;
                // Eq. 14: spatial × offset × curvature Gaussians, as one exp.
                arg[l] = (-(geom::norm2(d) * inv_d + tj * tj * inv_h + dh * dh * inv_c)) as f32;
                t[l] = tj as f32;
            }
            for l in 0..LANES {
                let g = geom::exp_weight_f32(arg[l]);
                num[l] += g * t[l];
                den[l] += g;
            }
        }
        let num: f64 = num.iter().map(|&v| v as f64).sum();
        let den: f64 = den.iter().map(|&v| v as f64).sum();
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    }

    /// New positions for every point (Eq. 12) and the signed displacements
    /// `w_i` along `normals[i]`.
    #[allow(clippy::too_many_arguments)]
    pub fn apply(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        normals: &[Vec3],
        graph: &KnnGraph,
        regions: &InfluenceRegions,
        spacing: &[f64],
    ) -> (Vec<Vec3>, Vec<f64>) {
        (0..positions.len())
            .into_par_iter()
            .map(|i| {
                let n = normals[i];
                let w = self.offset_of(
                    positions,
                    ranges,
                    i,
                    n,
                    graph.of(i),
                    regions.of(i),
                    spacing[i],
                );
                (geom::add(positions[i], geom::scale(n, w)), w)
            })
            .unzip()
    }
}

/// The k-NN Laplacian: each point moves to the centroid of `N_k(i) ∪ {i}`.
pub fn laplacian(positions: &[Vec3], graph: &KnnGraph) -> Vec<Vec3> {
    (0..positions.len())
        .into_par_iter()
        .map(|i| {
            let o = positions[i];
            let nb = graph.of(i);
            let mut s = [0.0; 3];
            for &j in nb {
                s = geom::add(s, geom::sub(positions[j as usize], o));
            }
            geom::add(o, geom::scale(s, 1.0 / (nb.len() + 1) as f64))
        })
        .collect()
}
