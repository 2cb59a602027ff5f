//! The shapes on which a denoiser's neighbourhoods are too coarse for the
//! geometry (issue #18), each as a ground-truth triangle mesh in the unit
//! box (min corner at the origin, largest extent 1):
//!
//! - [`thin_plate`]: a gently bent sheet whose two faces are a few noise σ
//!   apart, so a neighbourhood holds points of both faces;
//! - [`fin`]: a box body with a thin double-sided fin standing on its top;
//! - [`organic`]: a sphere displaced by seeded bumps and ridges at several
//!   scales, the largest of them smaller than a default neighbourhood.
//!
//! Thicknesses are absolute (unit-box lengths); [`thickness_for`] turns a
//! thickness in noise σ into one, since σ is a fraction of the diagonal of
//! the very box the thickness changes.

use std::f64::consts::PI;

use crate::geom::{self, V3};
use crate::mesh::Mesh;
use crate::rng::Rng;
use crate::shapes::icosphere;

/// Appends the quad `a b c d` (in cyclic order) as two triangles wound so
/// that their normal points along `outward`. Vertices are not shared
/// between quads: the mesh's users weld identical coordinates
/// ([`Mesh::sharp_edges`]).
fn quad(mesh: &mut Mesh, [a, b, c, d]: [V3; 4], outward: V3) {
    let n = geom::cross(geom::sub(b, a), geom::sub(c, a));
    let (b, d) = if geom::dot(n, outward) >= 0.0 {
        (b, d)
    } else {
        (d, b)
    };
    let base = mesh.verts.len() as u32;
    mesh.verts.extend_from_slice(&[a, b, c, d]);
    mesh.tris.push([base, base + 1, base + 2]);
    mesh.tris.push([base, base + 2, base + 3]);
}

/// Cells per unit length of the plate's sheets (the bend is resolved to
/// well under the noise).
const PLATE_CELLS_PER_UNIT: usize = 96;
/// The plate's extent in y (x is 1).
const PLATE_WIDTH: f64 = 0.5;
/// Amplitude of the plate's bend: the largest slope is 0.08 π ≈ 0.25, so
/// the thickness across the sheet is at least cos(atan 0.25) = 0.97 of the
/// vertical one.
const PLATE_BEND: f64 = 0.08;

fn plate_mid(x: f64, y: f64) -> f64 {
    PLATE_BEND * ((PI * x).sin() * (0.5 * PI * y / PLATE_WIDTH).cos() + 1.0)
}

/// A bent sheet over `[0, 1] × [0, 0.5]` of vertical thickness
/// `thickness`: the faces `z = f(x, y) ± thickness / 2` and the four rim
/// walls joining them (sharp edges along both rims).
pub fn thin_plate(thickness: f64) -> Mesh {
    let h = thickness / 2.0;
    let nx = PLATE_CELLS_PER_UNIT;
    let ny = (PLATE_WIDTH * PLATE_CELLS_PER_UNIT as f64).round() as usize;
    let at = |i: usize, j: usize| (i as f64 / nx as f64, PLATE_WIDTH * j as f64 / ny as f64);
    let mut mesh = Mesh::default();
    for j in 0..ny {
        for i in 0..nx {
            for side in [1.0, -1.0] {
                let corner = |i, j| {
                    let (x, y) = at(i, j);
                    [x, y, plate_mid(x, y) + side * h]
                };
                quad(
                    &mut mesh,
                    [
                        corner(i, j),
                        corner(i + 1, j),
                        corner(i + 1, j + 1),
                        corner(i, j + 1),
                    ],
                    [0.0, 0.0, side],
                );
            }
        }
    }
    // Rim walls: from each border segment of the lower face to the upper.
    let wall = |mesh: &mut Mesh, (i0, j0): (usize, usize), (i1, j1): (usize, usize), out: V3| {
        let (xa, ya) = at(i0, j0);
        let (xb, yb) = at(i1, j1);
        let (za, zb) = (plate_mid(xa, ya), plate_mid(xb, yb));
        quad(
            mesh,
            [
                [xa, ya, za - h],
                [xb, yb, zb - h],
                [xb, yb, zb + h],
                [xa, ya, za + h],
            ],
            out,
        );
    };
    for i in 0..nx {
        wall(&mut mesh, (i, 0), (i + 1, 0), [0.0, -1.0, 0.0]);
        wall(&mut mesh, (i, ny), (i + 1, ny), [0.0, 1.0, 0.0]);
    }
    for j in 0..ny {
        wall(&mut mesh, (0, j), (0, j + 1), [-1.0, 0.0, 0.0]);
        wall(&mut mesh, (nx, j), (nx, j + 1), [1.0, 0.0, 0.0]);
    }
    shift_to_origin(&mut mesh);
    mesh
}

/// The fin's body: `[0, 1] × [0, 0.5] × [0, FIN_BODY_HEIGHT]`.
const FIN_BODY_HEIGHT: f64 = 0.35;
/// The fin: `x ∈ FIN_X`, centred on y = 0.25, standing `FIN_HEIGHT` above
/// the body's top.
const FIN_X: [f64; 2] = [0.2, 0.8];
const FIN_HEIGHT: f64 = 0.4;

/// The faces of the box `lo..hi`, each cut along the grid lines `cuts[a]`
/// (which include both ends) of the other two axes, wound outward; the
/// cells for which `skip(axis, side, centre)` holds are left out.
fn gridded_box(mesh: &mut Mesh, cuts: [&[f64]; 3], skip: impl Fn(usize, usize, V3) -> bool) {
    for a in 0..3 {
        let (u, v) = ((a + 1) % 3, (a + 2) % 3);
        for side in 0..2 {
            let level = if side == 0 {
                cuts[a][0]
            } else {
                cuts[a][cuts[a].len() - 1]
            };
            let mut out = [0.0; 3];
            out[a] = if side == 0 { -1.0 } else { 1.0 };
            for cu in cuts[u].windows(2) {
                for cv in cuts[v].windows(2) {
                    let p = |su: f64, sv: f64| {
                        let mut p = [0.0; 3];
                        p[a] = level;
                        p[u] = su;
                        p[v] = sv;
                        p
                    };
                    let centre = p(0.5 * (cu[0] + cu[1]), 0.5 * (cv[0] + cv[1]));
                    if skip(a, side, centre) {
                        continue;
                    }
                    quad(
                        mesh,
                        [
                            p(cu[0], cv[0]),
                            p(cu[1], cv[0]),
                            p(cu[1], cv[1]),
                            p(cu[0], cv[1]),
                        ],
                        out,
                    );
                }
            }
        }
    }
}

/// A box body with a fin of thickness `thickness` on its top: the top face
/// has the fin's footprint cut out, and the fin's walls start on the cut's
/// edges, so the fin's foot is a concave sharp edge and its top rim a
/// convex one.
pub fn fin(thickness: f64) -> Mesh {
    let y0 = 0.25 - thickness / 2.0;
    let y1 = 0.25 + thickness / 2.0;
    let top = FIN_BODY_HEIGHT;
    let xs = [0.0, FIN_X[0], FIN_X[1], 1.0];
    let ys = [0.0, y0, y1, 0.5];
    let mut mesh = Mesh::default();
    let in_footprint = |p: V3| p[0] > FIN_X[0] && p[0] < FIN_X[1] && p[1] > y0 && p[1] < y1;
    gridded_box(&mut mesh, [&xs, &ys, &[0.0, top]], |a, side, c| {
        a == 2 && side == 1 && in_footprint(c)
    });
    gridded_box(
        &mut mesh,
        [&FIN_X, &[y0, y1], &[top, top + FIN_HEIGHT]],
        |a, side, _| a == 2 && side == 0,
    );
    mesh
}

/// Icosphere level of the organic shape: 81 920 triangles, edges of about
/// 0.008, a fifth of the finest bumps' width.
const ORGANIC_LEVEL: u32 = 6;

/// One scale of the organic shape's relief: `count` Gaussian bumps of
/// angular width `width` (radians) and height up to `amplitude` (of the
/// radius), of either sign.
const ORGANIC_BUMPS: [(usize, f64, f64); 3] =
    [(8, 0.6, 0.10), (30, 0.25, 0.04), (120, 0.09, 0.012)];
/// Ridges: `count` sine waves of `cycles` along a random direction,
/// `amplitude` of the radius.
const ORGANIC_RIDGES: (usize, f64, f64) = (3, 14.0, 0.008);

/// A unit vector uniformly on the sphere.
fn direction(rng: &mut Rng) -> V3 {
    loop {
        let g = [rng.normal(), rng.normal(), rng.normal()];
        let l = geom::norm(g);
        if l > 1e-12 {
            return geom::scale(g, 1.0 / l);
        }
    }
}

/// A sphere whose radius is displaced by a seeded sum of bumps at three
/// scales and a few ridges ([`ORGANIC_BUMPS`], [`ORGANIC_RIDGES`]), scaled
/// into the unit box: fine relief everywhere and no sharp edge. The same
/// seed gives the same shape.
pub fn organic(seed: u64) -> Mesh {
    // A stream of its own: the sample positions (stream 0) and the noise
    // (stream 1) of the same seed are not shifted by the shape's draws.
    let mut rng = Rng::new(seed, 7);
    let mut terms: Vec<(V3, f64, f64)> = Vec::new();
    for (count, width, amplitude) in ORGANIC_BUMPS {
        for _ in 0..count {
            let d = direction(&mut rng);
            let a = amplitude * (2.0 * rng.uniform() - 1.0);
            terms.push((d, width, a));
        }
    }
    let ridges: Vec<(V3, f64)> = (0..ORGANIC_RIDGES.0)
        .map(|_| (direction(&mut rng), 2.0 * PI * rng.uniform()))
        .collect();
    let radius = |u: V3| {
        let bumps: f64 = terms
            .iter()
            .map(|&(d, w, a)| {
                let angle = geom::dot(u, d).clamp(-1.0, 1.0).acos();
                a * (-0.5 * (angle / w).powi(2)).exp()
            })
            .sum();
        let (_, cycles, amplitude) = ORGANIC_RIDGES;
        let ridge: f64 = ridges
            .iter()
            .map(|&(d, phase)| amplitude * (cycles * geom::dot(u, d) + phase).sin())
            .sum();
        0.5 * (1.0 + bumps + ridge)
    };
    let mut mesh = icosphere(ORGANIC_LEVEL);
    for v in &mut mesh.verts {
        *v = geom::scale(*v, radius(*v));
    }
    mesh.normalize_unit_box()
        .expect("the displaced sphere has a non-degenerate box");
    mesh
}

/// Moves the mesh's box's min corner to the origin (no scaling: the
/// shapes are built with a largest extent of 1).
fn shift_to_origin(mesh: &mut Mesh) {
    let lo = mesh.bbox().lo;
    for v in &mut mesh.verts {
        *v = geom::sub(*v, lo);
    }
}

/// The absolute thickness that is `sigmas` noise σ, with σ = `noise` times
/// the diagonal of the mesh `build(thickness)` gives: a fixed point, found
/// in a few steps because the thickness hardly changes the diagonal.
pub fn thickness_for(sigmas: f64, noise: f64, build: impl Fn(f64) -> Mesh) -> f64 {
    let mut t = 0.0;
    for _ in 0..4 {
        t = sigmas * noise * build(t).bbox().diagonal();
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// Every edge of a closed, consistently wound mesh is used once in each
    /// direction (coordinates welded).
    fn closed_and_consistent(m: &Mesh) -> bool {
        let key = |v: V3| v.map(|c| (c + 0.0).to_bits());
        let mut edges: HashMap<([u64; 3], [u64; 3]), i32> = HashMap::new();
        for t in 0..m.tris.len() {
            let c = m.corners(t);
            for k in 0..3 {
                let (a, b) = (key(c[k]), key(c[(k + 1) % 3]));
                let (e, s) = if a < b { ((a, b), 1) } else { ((b, a), -1) };
                *edges.entry(e).or_insert(0) += s;
            }
        }
        edges.values().all(|&s| s == 0)
    }

    #[test]
    fn plate_is_closed_thin_and_in_the_unit_box() {
        let m = thin_plate(0.02);
        assert!(closed_and_consistent(&m));
        let bb = m.bbox();
        assert_eq!(bb.lo, [0.0; 3]);
        assert!((bb.hi[0] - 1.0).abs() < 1e-12 && bb.hi[1] <= PLATE_WIDTH + 1e-12);
        // Both faces are sheets of area about 0.5 each; the rims add
        // 2 × 1.5 × 0.02.
        let area = m.area();
        assert!(area > 1.0 && area < 1.1, "{area}");
        // Rim edges on both faces: sharp.
        assert!(m.sharp_edges(30.0).len() >= 2 * 2 * (96 + 48));
    }

    #[test]
    fn fin_is_closed_with_sharp_foot_and_rim() {
        let m = fin(0.02);
        assert!(closed_and_consistent(&m));
        let bb = m.bbox();
        assert_eq!(bb.lo, [0.0; 3]);
        assert_eq!(bb.hi, [1.0, 0.5, FIN_BODY_HEIGHT + FIN_HEIGHT]);
        // The body's 12 edges (cut into pieces), the fin's foot and rim.
        let sharp = m.sharp_edges(30.0);
        let on_foot = sharp
            .iter()
            .filter(|[a, b]| a[2] == FIN_BODY_HEIGHT && b[2] == FIN_BODY_HEIGHT)
            .filter(|[a, _]| a[0] >= FIN_X[0] && a[0] <= FIN_X[1] && a[1] > 0.2 && a[1] < 0.3)
            .count();
        assert_eq!(on_foot, 4);
    }

    #[test]
    fn organic_is_seeded_closed_and_smooth() {
        let a = organic(1);
        assert_eq!(a.verts, organic(1).verts);
        assert_ne!(a.verts, organic(2).verts);
        let bb = a.bbox();
        assert_eq!(bb.lo, [0.0; 3]);
        let e = bb.extent();
        assert!((e[0].max(e[1]).max(e[2]) - 1.0).abs() < 1e-12);
        assert!(a.sharp_edges(30.0).is_empty());
    }

    #[test]
    fn thickness_in_sigmas() {
        let t = thickness_for(4.0, 0.005, thin_plate);
        let diag = thin_plate(t).bbox().diagonal();
        assert!((t - 4.0 * 0.005 * diag).abs() < 1e-12 * diag, "{t} {diag}");
    }
}
