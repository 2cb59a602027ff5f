//! The per-point values the colourings show, and the statistics printed
//! beside them.

use crate::core::geom::{self, Vec3};
use crate::core::neighbors::NeighborIndex;
use crate::core::{noise, Aabb};
use rayon::prelude::*;

/// Neighbours of the local noise estimate.
pub const NOISE_K: usize = 16;

/// `|after − before|` per point (NaN where either is not finite).
pub fn displacement(before: &[Vec3], after: &[Vec3]) -> Vec<f64> {
    before
        .par_iter()
        .zip(after)
        .map(|(a, b)| geom::norm(geom::sub(*b, *a)))
        .collect()
}

/// Each query point's local noise: the RMS distance of it and its
/// [`NOISE_K`] nearest neighbours from their PCA plane, which is the
/// per-point term whose median is the σ of [`crate::core::estimate_noise`].
/// Neighbours come from all finite points of `points`, not only the
/// queries, so that a subsample drawn shows the noise of the full scan.
/// NaN for a query that is not finite.
pub fn local_noise(points: &[Vec3], queries: &[u32]) -> Vec<f64> {
    let Some(bounds) = Aabb::of(points.iter().copied()) else {
        return vec![f64::NAN; queries.len()];
    };
    // Local coordinates, as the core uses: UTM coordinates in the millions
    // would leave few bits for the noise.
    let mut slot = vec![u32::MAX; points.len()];
    let mut ids: Vec<u64> = Vec::new();
    let mut local: Vec<Vec3> = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if p.iter().all(|v| v.is_finite()) {
            slot[i] = local.len() as u32;
            ids.push(i as u64);
            local.push(geom::sub(*p, bounds.min));
        }
    }
    let asked: Vec<u32> = queries
        .iter()
        .map(|&q| slot[q as usize])
        .filter(|&s| s != u32::MAX)
        .collect();
    let index = NeighborIndex::new(&local, &ids);
    let graph = index.graph_of(&asked, NOISE_K);
    let found: Vec<f64> = (0..asked.len())
        .into_par_iter()
        .map(|row| noise::sample_terms(&local, &graph, row, asked[row] as usize).sigma)
        .collect();
    let mut next = found.into_iter();
    queries
        .iter()
        .map(|&q| match slot[q as usize] {
            u32::MAX => f64::NAN,
            _ => next.next().unwrap_or(f64::NAN),
        })
        .collect()
}

/// The `q`-quantile (0 to 1) of the finite values, by rank; `None` if
/// there are none.
pub fn quantile(values: impl IntoIterator<Item = f64>, q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    Some(*v.select_nth_unstable_by(k, f64::total_cmp).1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_noise_is_near_the_noise_of_a_noisy_plane() {
        // A 100 × 100 grid with a deterministic ±a offset pattern of RMS a.
        let a = 0.01;
        let pts: Vec<Vec3> = (0..10_000)
            .map(|i| {
                let (x, y) = ((i % 100) as f64 * 0.1, (i / 100) as f64 * 0.1);
                let s = if (i * 7919) % 13 < 6 { a } else { -a };
                [x + 1e6, y, s]
            })
            .collect();
        let q: Vec<u32> = (0..10_000).step_by(97).collect();
        let n = local_noise(&pts, &q);
        let m = quantile(n.iter().copied(), 0.5).unwrap();
        assert!(m > 0.5 * a && m < 1.5 * a, "median local noise {m}");
        let flat: Vec<Vec3> = pts.iter().map(|p| [p[0], p[1], 0.0]).collect();
        assert!(local_noise(&flat, &q).iter().all(|&s| s < 1e-6 * a));
    }

    #[test]
    fn quantiles_by_rank() {
        let v = (0..101).map(f64::from);
        assert_eq!(quantile(v.clone(), 0.99), Some(99.0));
        assert_eq!(quantile(v, 1.0), Some(100.0));
        assert_eq!(quantile([f64::NAN], 0.5), None);
    }
}
