//! Eigen decomposition of symmetric 3×3 matrices by cyclic Jacobi rotations,
//! and PCA normals. Independent of the root crate's PCA on purpose.

use crate::geom::V3;

/// Eigenvalues (ascending) and the matching unit eigenvectors of the
/// symmetric matrix `m` (only its upper triangle is read).
#[allow(clippy::needless_range_loop)]
pub fn sym3_eigen(m: [[f64; 3]; 3]) -> ([f64; 3], [V3; 3]) {
    let mut a = m;
    // Symmetrise from the upper triangle.
    a[1][0] = a[0][1];
    a[2][0] = a[0][2];
    a[2][1] = a[1][2];
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale2: f64 = a.iter().flatten().map(|x| x * x).sum();
    if scale2 > 0.0 && scale2.is_finite() {
        for _sweep in 0..64 {
            let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
            if off <= 1e-32 * scale2 {
                break;
            }
            for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
                let apq = a[p][q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                let t = if theta.is_finite() {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                } else {
                    0.0
                };
                if t == 0.0 {
                    continue;
                }
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // A <- A J (columns p, q)
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                // A <- J^T A (rows p, q)
                for k in 0..3 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                a[p][q] = 0.0;
                a[q][p] = 0.0;
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]));
    let vals = [a[idx[0]][idx[0]], a[idx[1]][idx[1]], a[idx[2]][idx[2]]];
    let col = |k: usize| [v[0][k], v[1][k], v[2][k]];
    (vals, [col(idx[0]), col(idx[1]), col(idx[2])])
}

/// The PCA normal of `pts` (eigenvector of the smallest eigenvalue of the
/// covariance about the centroid), unit length; `[0, 0, 1]` for no point.
pub fn pca_normal(pts: &[V3]) -> V3 {
    if pts.is_empty() {
        return [0.0, 0.0, 1.0];
    }
    let n = pts.len() as f64;
    let mut c = [0.0; 3];
    for p in pts {
        for k in 0..3 {
            c[k] += p[k];
        }
    }
    for x in c.iter_mut() {
        *x /= n;
    }
    let mut m = [[0.0; 3]; 3];
    for p in pts {
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        for i in 0..3 {
            for j in i..3 {
                m[i][j] += d[i] * d[j];
            }
        }
    }
    let (_, vecs) = sym3_eigen(m);
    vecs[0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::{cross, dot, normalize};
    use crate::rng::Rng;

    #[test]
    fn random_rotations() {
        let mut r = Rng::new(3, 0);
        for it in 0..2000 {
            let a = normalize([r.normal(), r.normal(), r.normal()]);
            let b = normalize(cross(a, [r.normal(), r.normal(), r.normal()]));
            let c = cross(a, b);
            let q = [a, b, c];
            let mut l = [r.normal(), r.normal() * 10.0, r.normal() * 1e-3];
            if it % 7 == 0 {
                l[1] = l[0]; // repeated eigenvalue
            }
            // M = sum l_k q_k q_k^T
            let mut m = [[0.0; 3]; 3];
            for k in 0..3 {
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] += l[k] * q[k][i] * q[k][j];
                    }
                }
            }
            let (vals, vecs) = sym3_eigen(m);
            let mut ls = l;
            ls.sort_by(f64::total_cmp);
            for k in 0..3 {
                assert!(
                    (vals[k] - ls[k]).abs() < 1e-9 * (1.0 + ls[k].abs()),
                    "{vals:?} {ls:?}"
                );
                // M v = lambda v
                let mv = [dot(m[0], vecs[k]), dot(m[1], vecs[k]), dot(m[2], vecs[k])];
                for i in 0..3 {
                    assert!((mv[i] - vals[k] * vecs[k][i]).abs() < 1e-9);
                }
                assert!((dot(vecs[k], vecs[k]) - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn zero_and_diagonal() {
        let (vals, _) = sym3_eigen([[0.0; 3]; 3]);
        assert_eq!(vals, [0.0; 3]);
        let (vals, vecs) = sym3_eigen([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(vals, [1.0, 2.0, 3.0]);
        assert_eq!(vecs[0], [0.0, 1.0, 0.0]);
    }

    #[test]
    fn plane_normal() {
        let mut r = Rng::new(4, 0);
        let pts: Vec<V3> = (0..50).map(|_| [r.uniform(), r.uniform(), 0.2]).collect();
        let n = pca_normal(&pts);
        assert!((n[2].abs() - 1.0).abs() < 1e-12);
    }
}
