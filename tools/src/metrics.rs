//! The evaluation figures: point-to-mesh distance, PCA-normal error,
//! tangential drift, and the error near sharp edges.

use std::num::NonZero;

use anyhow::{bail, Context, Result};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::Serialize;

use crate::eigen::pca_normal;
use crate::geom::{self, V3};
use crate::mesh::{Mesh, MeshIndex, SegmentIndex};

/// Units of the reported lengths: 1e-3 of the unit box.
pub const UNIT: f64 = 1e-3;

/// Evaluation parameters.
#[derive(Clone, Copy, Debug)]
pub struct EvalOptions {
    /// Neighbours for the PCA normals (the point itself comes on top).
    pub k: usize,
    /// Dihedral threshold (angle between face normals), degrees.
    pub sharp_angle_deg: f64,
    /// A point is "sharp" if its clean position is within this distance of a
    /// sharp edge (unit-box units, not 1e-3).
    pub sharp_radius: f64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            k: 12,
            sharp_angle_deg: 30.0,
            sharp_radius: 0.01,
        }
    }
}

/// All figures; lengths in units of 1e-3 (of the unit box), angles in degrees.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Number of points.
    pub n: usize,
    /// Mean distance from an output point to the mesh.
    pub p2m_mean: f64,
    /// RMS distance from an output point to the mesh.
    pub p2m_rms: f64,
    /// Largest distance from an output point to the mesh.
    pub p2m_max: f64,
    /// Mean angle between the output's PCA normal and the normal of the
    /// triangle closest to the output point, sign-invariant.
    pub normal_err_deg: f64,
    /// RMS over points of the tangential part of (output − input), tangent
    /// plane of the triangle closest to the clean position.
    pub drift_l2: f64,
    /// Largest tangential displacement.
    pub drift_linf: f64,
    /// p2m RMS over the points whose clean position is near a sharp edge
    /// (`null` if there are none).
    pub sharp_rms: Option<f64>,
    /// Number of such points.
    pub sharp_count: usize,
    /// Input (noisy) cloud: mean distance to the mesh.
    pub input_p2m_mean: f64,
    /// Input cloud: RMS distance to the mesh.
    pub input_p2m_rms: f64,
    /// Input cloud: mean PCA-normal error.
    pub input_normal_err_deg: f64,
    /// Input cloud: p2m RMS near sharp edges.
    pub input_sharp_rms: Option<f64>,
    /// Number of sharp mesh edges found.
    pub sharp_edges: usize,
    /// Number of (non-degenerate) mesh triangles.
    pub triangles: usize,
}

/// Distance to the mesh and the closest triangle, for every point.
pub fn point_to_mesh(index: &MeshIndex, pts: &[V3]) -> Result<Vec<(u32, f64)>> {
    if index.is_empty() {
        bail!("the mesh has no non-degenerate triangle");
    }
    Ok(pts
        .par_iter()
        .map(|&p| {
            index
                .closest(p)
                .map(|(t, _, d)| (t, d))
                .unwrap_or((0, f64::INFINITY))
        })
        .collect())
}

/// PCA normal of every point from itself and its `k` nearest neighbours.
pub fn pca_normals(pts: &[V3], k: usize) -> Result<Vec<V3>> {
    if pts.is_empty() {
        return Ok(Vec::new());
    }
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(pts)
        .map_err(|e| anyhow::anyhow!("building the k-d tree: {e}"))?;
    let kk = NonZero::new(k + 1).context("k + 1 overflows")?;
    Ok(pts
        .par_iter()
        .map_init(
            || Vec::with_capacity(k + 1),
            |nb: &mut Vec<V3>, p| {
                nb.clear();
                let res = tree
                    .query(p)
                    .nearest_n::<SquaredEuclidean<f64>>(kk)
                    .execute();
                nb.extend(res.iter().map(|r| pts[r.item as usize]));
                pca_normal(nb)
            },
        )
        .collect())
}

/// Angle in degrees between two unit vectors, ignoring sign.
pub fn unsigned_angle_deg(a: V3, b: V3) -> f64 {
    geom::dot(a, b).abs().min(1.0).acos().to_degrees()
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    mean(v.map(|x| x * x)).sqrt()
}

/// Figures of one cloud against the mesh: (p2m per point, normal errors).
fn cloud_figures(index: &MeshIndex, pts: &[V3], k: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    let near = point_to_mesh(index, pts)?;
    let normals = pca_normals(pts, k)?;
    let ang = near
        .par_iter()
        .zip(&normals)
        .map(|(&(t, _), n)| unsigned_angle_deg(*n, index.normals[t as usize]))
        .collect();
    Ok((near.iter().map(|&(_, d)| d).collect(), ang))
}

/// Evaluates the denoised cloud `out` whose clean (ground-truth) positions are
/// `gt` and noisy input positions `inp`, against `mesh` (final coordinates).
pub fn evaluate(
    mesh: &Mesh,
    out: &[V3],
    gt: &[V3],
    inp: &[V3],
    opt: &EvalOptions,
) -> Result<Report> {
    let n = out.len();
    if gt.len() != n || inp.len() != n {
        bail!(
            "point counts differ: {n} output, {} clean, {} input",
            gt.len(),
            inp.len()
        );
    }
    if n == 0 {
        bail!("the cloud has no point");
    }
    let index = MeshIndex::new(mesh);
    let (d_out, a_out) = cloud_figures(&index, out, opt.k)?;
    let (d_in, a_in) = cloud_figures(&index, inp, opt.k)?;
    // Tangential drift in the tangent plane at the clean position.
    let gt_near = point_to_mesh(&index, gt)?;
    let drift: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let nrm = index.normals[gt_near[i].0 as usize];
            let d = geom::sub(out[i], inp[i]);
            geom::norm(geom::sub(d, geom::scale(nrm, geom::dot(d, nrm))))
        })
        .collect();
    // Points near sharp edges.
    let sharp = SegmentIndex::new(mesh.sharp_edges(opt.sharp_angle_deg));
    let is_sharp: Vec<bool> = if sharp.is_empty() {
        vec![false; n]
    } else {
        gt.par_iter()
            .map(|&p| sharp.within(p, opt.sharp_radius))
            .collect()
    };
    let sharp_count = is_sharp.iter().filter(|&&s| s).count();
    let sharp_rms = |d: &[f64]| {
        (sharp_count > 0)
            .then(|| rms(d.iter().zip(&is_sharp).filter(|(_, &s)| s).map(|(&x, _)| x)) / UNIT)
    };
    Ok(Report {
        n,
        p2m_mean: mean(d_out.iter().copied()) / UNIT,
        p2m_rms: rms(d_out.iter().copied()) / UNIT,
        p2m_max: d_out.iter().copied().fold(0.0, f64::max) / UNIT,
        normal_err_deg: mean(a_out.iter().copied()),
        drift_l2: rms(drift.iter().copied()) / UNIT,
        drift_linf: drift.iter().copied().fold(0.0, f64::max) / UNIT,
        sharp_rms: sharp_rms(&d_out),
        sharp_count,
        input_p2m_mean: mean(d_in.iter().copied()) / UNIT,
        input_p2m_rms: rms(d_in.iter().copied()) / UNIT,
        input_normal_err_deg: mean(a_in.iter().copied()),
        input_sharp_rms: sharp_rms(&d_in),
        sharp_edges: sharp.len(),
        triangles: index.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sample::add_noise;
    use crate::shapes::{Model, Shape};

    fn run(shape: Shape, n: usize, noise: f64, seed: u64) -> (Model, Report, f64) {
        let model = Model::shape(shape);
        let clean = model.sample(n, &mut Rng::new(seed, 0)).unwrap();
        let sigma = noise * model.bbox.diagonal();
        let noisy = add_noise(&clean, sigma, &mut Rng::new(seed, 1));
        let r = evaluate(&model.mesh, &noisy, &clean, &noisy, &EvalOptions::default()).unwrap();
        (model, r, sigma)
    }

    #[test]
    fn clean_plane_is_exact() {
        let (_, r, _) = run(Shape::Plane, 20_000, 0.0, 1);
        assert!(r.p2m_rms < 1e-9, "{r:?}");
        assert!(r.normal_err_deg < 1e-6, "{r:?}");
        assert_eq!(r.drift_linf, 0.0);
        assert_eq!(r.sharp_count, 0);
        assert_eq!(r.sharp_edges, 0);
    }

    #[test]
    fn noisy_plane_rms_matches_sigma() {
        let (_, r, sigma) = run(Shape::Plane, 20_000, 0.005, 2);
        let expect = sigma / UNIT;
        assert!(
            (r.input_p2m_rms - expect).abs() < 0.05 * expect,
            "p2m rms {} vs sigma {}",
            r.input_p2m_rms,
            expect
        );
        // Mean |N(0, s)| = s sqrt(2/pi).
        let m = expect * (2.0 / std::f64::consts::PI).sqrt();
        assert!((r.input_p2m_mean - m).abs() < 0.05 * m);
    }

    #[test]
    fn noisy_sphere_rms_matches_sigma() {
        let (_, r, sigma) = run(Shape::Sphere, 20_000, 0.002, 3);
        let expect = sigma / UNIT;
        assert!((r.input_p2m_rms - expect).abs() < 0.05 * expect, "{r:?}");
    }

    #[test]
    fn clean_sphere_mesh_error_is_small() {
        let (_, r, _) = run(Shape::Sphere, 5_000, 0.0, 4);
        // Mesh-to-sphere error of the icosphere, in 1e-3 units: RMS below 1e-5,
        // max below 3e-5.
        assert!(r.p2m_rms < 0.01 && r.p2m_max < 0.03, "{r:?}");
        assert!(r.sharp_count == 0);
    }

    #[test]
    fn cube_sharp_points() {
        let (model, r, _) = run(Shape::Cube, 20_000, 0.0, 5);
        let sharp = model.mesh.sharp_edges(30.0);
        assert_eq!(sharp.len(), 12);
        for [a, b] in &sharp {
            // Every sharp edge is an axis-parallel cube edge of length 1, not
            // a face diagonal.
            assert!((geom::dist2(*a, *b) - 1.0).abs() < 1e-12);
        }
        // Fraction of the cube's area within 0.01 of an edge: each face has a
        // band of width 0.01 along its 4 sides: (1 - 0.98^2) per face.
        let frac = r.sharp_count as f64 / r.n as f64;
        let expect = 1.0 - 0.98f64 * 0.98;
        assert!((frac - expect).abs() < 0.006, "{frac} vs {expect}");
        assert!(r.p2m_rms < 1e-9);
    }

    #[test]
    fn drift_is_tangential_part() {
        let model = Model::shape(Shape::Plane);
        let clean = model.sample(100, &mut Rng::new(6, 0)).unwrap();
        let inp = clean.clone();
        let out: Vec<V3> = clean
            .iter()
            .map(|p| [p[0] + 3e-3, p[1] - 4e-3, p[2] + 1.0])
            .collect();
        let r = evaluate(&model.mesh, &out, &clean, &inp, &EvalOptions::default()).unwrap();
        assert!((r.drift_l2 - 5.0).abs() < 1e-9 && (r.drift_linf - 5.0).abs() < 1e-9);
        assert!(r.p2m_mean >= 1000.0 - 1e-9);
    }
}

#[cfg(test)]
mod fandisk_tests {
    use super::*;
    use crate::mesh::read_off;
    use crate::rng::Rng;
    use crate::sample::add_noise;
    use crate::shapes::Model;

    #[test]
    fn fandisk_input_figures() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/fandisk.off");
        let model = Model::from_mesh(read_off(&path).unwrap()).unwrap();
        let bb = model.mesh.bbox();
        let e = bb.extent();
        assert_eq!(bb.lo, [0.0; 3]);
        assert!((e[0].max(e[1]).max(e[2]) - 1.0).abs() < 1e-15);
        let clean = model.sample(20_000, &mut Rng::new(1, 0)).unwrap();
        let sigma = 0.005 * model.bbox.diagonal();
        let noisy = add_noise(&clean, sigma, &mut Rng::new(1, 1));
        let r = evaluate(&model.mesh, &noisy, &clean, &noisy, &EvalOptions::default()).unwrap();
        // Curvature and edges make the nearest surface a little closer than
        // the noise's normal component: about 0.985 sigma for fandisk.
        let ratio = r.input_p2m_rms / (sigma / UNIT);
        assert!(ratio > 0.95 && ratio < 1.01, "{ratio} {r:?}");
        assert_eq!(r.sharp_edges, 722);
    }
}
