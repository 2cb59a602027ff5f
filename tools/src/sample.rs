//! Area-uniform sampling of a triangle mesh, and seeded Gaussian noise.

use anyhow::{bail, Result};

use crate::geom::{self, V3};
use crate::mesh::Mesh;
use crate::rng::Rng;

/// Area-uniform sampler: a triangle is chosen with probability proportional
/// to its area (binary search in the cumulative areas), then a uniform point
/// in it by the square-root trick: with `r = sqrt(u1)`, the barycentric
/// coordinates `(1 - r, r (1 - u2), r u2)`.
pub struct MeshSampler<'a> {
    mesh: &'a Mesh,
    cum: Vec<f64>,
}

impl<'a> MeshSampler<'a> {
    pub fn new(mesh: &'a Mesh) -> Result<MeshSampler<'a>> {
        let mut cum = Vec::with_capacity(mesh.tris.len());
        let mut total = 0.0;
        for t in 0..mesh.tris.len() {
            let [a, b, c] = mesh.corners(t);
            total += geom::triangle_area(a, b, c);
            cum.push(total);
        }
        if !total.is_finite() || total <= 0.0 {
            bail!("mesh has no area to sample (total area {total})");
        }
        Ok(MeshSampler { mesh, cum })
    }

    /// Total area.
    pub fn area(&self) -> f64 {
        *self.cum.last().unwrap_or(&0.0)
    }

    /// One sample: `(triangle, point)`.
    pub fn sample(&self, rng: &mut Rng) -> (usize, V3) {
        let total = self.area();
        let x = rng.uniform() * total;
        // First triangle whose cumulative area exceeds x (zero-area triangles
        // are never chosen: their cumulative value equals the previous one).
        let t = self
            .cum
            .partition_point(|&c| c <= x)
            .min(self.cum.len() - 1);
        let [a, b, c] = self.mesh.corners(t);
        let r = rng.uniform().sqrt();
        let u2 = rng.uniform();
        let (wa, wb, wc) = (1.0 - r, r * (1.0 - u2), r * u2);
        let p = [
            wa * a[0] + wb * b[0] + wc * c[0],
            wa * a[1] + wb * b[1] + wc * c[1],
            wa * a[2] + wb * b[2] + wc * c[2],
        ];
        (t, p)
    }
}

/// Adds isotropic Gaussian noise of standard deviation `sigma` (per axis).
pub fn add_noise(clean: &[V3], sigma: f64, rng: &mut Rng) -> Vec<V3> {
    clean
        .iter()
        .map(|p| {
            let (x, y, z) = (rng.normal(), rng.normal(), rng.normal());
            [p[0] + sigma * x, p[1] + sigma * y, p[2] + sigma * z]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_uniform() {
        // Two triangles, areas 1/2 and 3/2: expect a 1:3 split, and the
        // samples of the big one uniform (mean at its centroid).
        let m = Mesh {
            verts: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [3.0, 0.0, 1.0],
                [0.0, 1.0, 1.0],
            ],
            tris: vec![[0, 1, 2], [3, 4, 5]],
        };
        let s = MeshSampler::new(&m).unwrap();
        assert!((s.area() - 2.0).abs() < 1e-12);
        let mut rng = Rng::new(1, 0);
        let n = 100_000;
        let mut big = 0;
        let mut c = [0.0; 3];
        for _ in 0..n {
            let (t, p) = s.sample(&mut rng);
            if t == 1 {
                big += 1;
                c = geom::add(c, p);
                assert!(p[0] >= 0.0 && p[1] >= 0.0 && p[0] / 3.0 + p[1] <= 1.0 + 1e-12);
            }
        }
        let frac = big as f64 / n as f64;
        assert!((frac - 0.75).abs() < 0.01, "{frac}");
        let c = geom::scale(c, 1.0 / big as f64);
        assert!((c[0] - 1.0).abs() < 0.01 && (c[1] - 1.0 / 3.0).abs() < 0.01);
    }
}
