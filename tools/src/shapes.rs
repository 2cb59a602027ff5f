//! Test models: a mesh read from a file, or an analytic shape with its
//! ground-truth triangle mesh. All are in final coordinates: the unit box
//! (min corner at the origin, largest extent 1).

use std::collections::HashMap;
use std::f64::consts::PI;

use anyhow::Result;

use crate::geom::{self, V3};
use crate::mesh::{Aabb, Mesh};
use crate::rng::Rng;
use crate::sample::MeshSampler;

/// The analytic shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// The unit square at z = 0 (two triangles).
    Plane,
    /// The sphere of radius 1/2 centred at (1/2, 1/2, 1/2), sampled exactly
    /// on the sphere; ground truth: an icosphere of 81 920 triangles.
    Sphere,
    /// The surface of the unit cube (twelve triangles, sharp edges).
    Cube,
    /// A gently undulating height field with four box buildings (flat roofs,
    /// vertical walls).
    Terrain,
}

/// A model to sample: ground-truth mesh, its surface's bounding box (whose
/// diagonal scales the noise), and how to draw surface points.
pub struct Model {
    pub mesh: Mesh,
    pub bbox: Aabb,
    sphere: Option<(V3, f64)>,
}

/// Icosphere subdivision level for [`Shape::Sphere`]: 20·4^6 = 81 920
/// triangles (see [`Model::shape`] for the mesh-to-sphere error).
pub const SPHERE_LEVEL: u32 = 6;

impl Model {
    /// A mesh model: the mesh is scaled into the unit box first.
    pub fn from_mesh(mut mesh: Mesh) -> Result<Model> {
        mesh.normalize_unit_box()?;
        let bbox = mesh.bbox();
        Ok(Model {
            mesh,
            bbox,
            sphere: None,
        })
    }

    /// An analytic shape.
    pub fn shape(shape: Shape) -> Model {
        match shape {
            Shape::Plane => {
                let mesh = Mesh {
                    verts: vec![
                        [0.0, 0.0, 0.0],
                        [1.0, 0.0, 0.0],
                        [1.0, 1.0, 0.0],
                        [0.0, 1.0, 0.0],
                    ],
                    tris: vec![[0, 1, 2], [0, 2, 3]],
                };
                let bbox = mesh.bbox();
                Model {
                    mesh,
                    bbox,
                    sphere: None,
                }
            }
            Shape::Sphere => {
                let c = [0.5, 0.5, 0.5];
                let r = 0.5;
                let mut mesh = icosphere(SPHERE_LEVEL);
                // Push the vertices slightly outside the sphere so the facets
                // straddle it (mean signed distance about 0) instead of being
                // inscribed: this halves the largest and quarters the mean
                // mesh-to-sphere error. The deviation of a facet from the
                // sphere is quadratic, 0 at its corners and 1 - d at its
                // centre (d: distance of its plane from the centre); its area
                // mean is about 3/4 of that.
                let dev: f64 = mesh
                    .tris
                    .iter()
                    .enumerate()
                    .map(|(t, _)| {
                        let [a, b, cc] = mesh.corners(t);
                        1.0 - geom::dot(geom::triangle_normal(a, b, cc), a)
                    })
                    .sum::<f64>()
                    / mesh.tris.len() as f64;
                let rv = r * (1.0 + 0.75 * dev);
                for v in &mut mesh.verts {
                    *v = geom::add(c, geom::scale(*v, rv));
                }
                Model {
                    mesh,
                    bbox: Aabb {
                        lo: [0.0; 3],
                        hi: [1.0; 3],
                    },
                    sphere: Some((c, r)),
                }
            }
            Shape::Cube => {
                let mesh = cube();
                let bbox = mesh.bbox();
                Model {
                    mesh,
                    bbox,
                    sphere: None,
                }
            }
            Shape::Terrain => {
                let mut mesh = terrain();
                // Already 1 wide in x and y; this only moves min z to 0.
                mesh.normalize_unit_box()
                    .expect("the terrain mesh has a non-degenerate box");
                let bbox = mesh.bbox();
                Model {
                    mesh,
                    bbox,
                    sphere: None,
                }
            }
        }
    }

    /// `n` clean surface samples.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> Result<Vec<V3>> {
        if let Some((c, r)) = self.sphere {
            return Ok((0..n)
                .map(|_| loop {
                    let g = [rng.normal(), rng.normal(), rng.normal()];
                    let l = geom::norm(g);
                    if l > 1e-12 {
                        break geom::add(c, geom::scale(g, r / l));
                    }
                })
                .collect());
        }
        let s = MeshSampler::new(&self.mesh)?;
        Ok((0..n).map(|_| s.sample(rng).1).collect())
    }
}

/// Unit icosphere (radius 1, centre 0) after `level` midpoint subdivisions,
/// outward winding.
pub fn icosphere(level: u32) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut verts: Vec<V3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|v| geom::normalize(*v))
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(tris.len() * 4);
        let mut midpoint = |a: u32, b: u32, verts: &mut Vec<V3>| -> u32 {
            let key = if a < b { (a, b) } else { (b, a) };
            *mid.entry(key).or_insert_with(|| {
                let m = geom::normalize(geom::add(verts[a as usize], verts[b as usize]));
                verts.push(m);
                (verts.len() - 1) as u32
            })
        };
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut verts);
            let bc = midpoint(b, c, &mut verts);
            let ca = midpoint(c, a, &mut verts);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    Mesh { verts, tris }
}

/// Unit cube surface, 12 outward-wound triangles.
pub fn cube() -> Mesh {
    let mut verts = Vec::new();
    for i in 0..8u32 {
        verts.push([(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64]);
    }
    // Quads wound counter-clockwise seen from outside.
    let quads: [[u32; 4]; 6] = [
        [0, 2, 3, 1], // z = 0
        [4, 5, 7, 6], // z = 1
        [0, 1, 5, 4], // y = 0
        [2, 6, 7, 3], // y = 1
        [0, 4, 6, 2], // x = 0
        [1, 3, 7, 5], // x = 1
    ];
    let mut tris = Vec::new();
    for q in quads {
        tris.push([q[0], q[1], q[2]]);
        tris.push([q[0], q[2], q[3]]);
    }
    Mesh { verts, tris }
}

/// Grid resolution of the terrain (cells per side).
pub const TERRAIN_CELLS: usize = 64;

/// Buildings of the terrain: cell ranges `[i0, i1) x [j0, j1)` and the height
/// of the flat roof above the highest ground point of the footprint.
pub const TERRAIN_BUILDINGS: [(usize, usize, usize, usize, f64); 4] = [
    (8, 20, 10, 22, 0.15),
    (30, 38, 34, 56, 0.25),
    (44, 58, 8, 18, 0.10),
    (10, 22, 40, 48, 0.20),
];

/// The terrain's ground height.
pub fn terrain_height(x: f64, y: f64) -> f64 {
    0.06 + 0.03 * (2.0 * PI * (0.8 * x + 0.1)).sin() * (2.0 * PI * (0.6 * y - 0.2)).cos()
        + 0.015 * (2.0 * PI * (1.7 * x + 1.3 * y)).sin()
}

/// Terrain ground-truth mesh: the triangulated height field outside the
/// building footprints, and for each building a flat roof (triangulated on
/// the same grid) and vertical walls from the ground polyline to the roof, so
/// all edges are shared (no T-junctions) and face winding is outward/upward.
pub fn terrain() -> Mesh {
    let g = TERRAIN_CELLS;
    let h = 1.0 / g as f64;
    let gid = |i: usize, j: usize| (j * (g + 1) + i) as u32;
    let mut verts: Vec<V3> = Vec::with_capacity((g + 1) * (g + 1));
    for j in 0..=g {
        for i in 0..=g {
            let (x, y) = (i as f64 * h, j as f64 * h);
            verts.push([x, y, terrain_height(x, y)]);
        }
    }
    let in_building = |i: usize, j: usize| {
        TERRAIN_BUILDINGS
            .iter()
            .any(|&(i0, i1, j0, j1, _)| i >= i0 && i < i1 && j >= j0 && j < j1)
    };
    let mut tris = Vec::new();
    let quad = |tris: &mut Vec<[u32; 3]>, a: u32, b: u32, c: u32, d: u32| {
        // a b c d counter-clockwise seen from the front.
        tris.push([a, b, c]);
        tris.push([a, c, d]);
    };
    for j in 0..g {
        for i in 0..g {
            if !in_building(i, j) {
                quad(
                    &mut tris,
                    gid(i, j),
                    gid(i + 1, j),
                    gid(i + 1, j + 1),
                    gid(i, j + 1),
                );
            }
        }
    }
    for &(i0, i1, j0, j1, height) in &TERRAIN_BUILDINGS {
        let mut top = f64::NEG_INFINITY;
        for j in j0..=j1 {
            for i in i0..=i1 {
                top = top.max(verts[gid(i, j) as usize][2]);
            }
        }
        let roof_z = top + height;
        let w = i1 - i0 + 1;
        let base = verts.len() as u32;
        for j in j0..=j1 {
            for i in i0..=i1 {
                verts.push([i as f64 * h, j as f64 * h, roof_z]);
            }
        }
        let rid = |i: usize, j: usize| base + ((j - j0) * w + (i - i0)) as u32;
        for j in j0..j1 {
            for i in i0..i1 {
                quad(
                    &mut tris,
                    rid(i, j),
                    rid(i + 1, j),
                    rid(i + 1, j + 1),
                    rid(i, j + 1),
                );
            }
        }
        // Walls: walk the footprint boundary counter-clockwise seen from
        // above, from grid point p to q; the quad (ground p, ground q, roof q,
        // roof p) then faces outward.
        let wall = |tris: &mut Vec<[u32; 3]>, p: (usize, usize), q: (usize, usize)| {
            quad(
                tris,
                gid(p.0, p.1),
                gid(q.0, q.1),
                rid(q.0, q.1),
                rid(p.0, p.1),
            );
        };
        for i in i0..i1 {
            wall(&mut tris, (i, j0), (i + 1, j0)); // south, faces -y
            wall(&mut tris, (i + 1, j1), (i, j1)); // north, faces +y
        }
        for j in j0..j1 {
            wall(&mut tris, (i1, j), (i1, j + 1)); // east, faces +x
            wall(&mut tris, (i0, j + 1), (i0, j)); // west, faces -x
        }
    }
    Mesh { verts, tris }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edge_use(m: &Mesh) -> HashMap<(u32, u32), i32> {
        // +1 for u->v, -1 for v->u, keyed by (min, max): a closed,
        // consistently wound mesh has every interior edge at 0.
        let mut e = HashMap::new();
        for t in &m.tris {
            for k in 0..3 {
                let (u, v) = (t[k], t[(k + 1) % 3]);
                let (key, s) = if u < v { ((u, v), 1) } else { ((v, u), -1) };
                *e.entry(key).or_insert(0) += s;
            }
        }
        e
    }

    #[test]
    fn cube_closed_and_outward() {
        let m = cube();
        assert!(edge_use(&m).values().all(|&s| s == 0));
        for (t, n) in m.face_normals().iter().enumerate() {
            let [a, b, c] = m.corners(t);
            let cen = geom::scale(geom::add(a, geom::add(b, c)), 1.0 / 3.0);
            assert!(geom::dot(*n, geom::sub(cen, [0.5; 3])) > 0.0);
        }
        assert_eq!(m.sharp_edges(30.0).len(), 12);
    }

    #[test]
    fn sphere_mesh() {
        let model = Model::shape(Shape::Sphere);
        assert!(model.mesh.tris.len() >= 20_000);
        assert!(edge_use(&model.mesh).values().all(|&s| s == 0));
        for (t, n) in model.mesh.face_normals().iter().enumerate() {
            let [a, _, _] = model.mesh.corners(t);
            assert!(geom::dot(*n, geom::sub(a, [0.5; 3])) > 0.0);
        }
        assert!(model.mesh.sharp_edges(30.0).is_empty());
    }

    #[test]
    fn terrain_mesh() {
        let model = Model::shape(Shape::Terrain);
        let m = &model.mesh;
        let e = edge_use(m);
        // Consistent winding everywhere; the only boundary is the grid border.
        assert!(e.values().all(|&s| s.abs() <= 1));
        let boundary = e.values().filter(|&&s| s != 0).count();
        assert_eq!(boundary, 4 * TERRAIN_CELLS);
        for n in m.face_normals() {
            assert!(n[2] > -1e-12, "no downward face");
        }
        assert!(model.bbox.lo == [0.0; 3]);
        assert!((model.bbox.hi[0] - 1.0).abs() < 1e-15 && model.bbox.hi[2] < 0.5);
        // Sharp edges: roof rims, wall corners, wall feet; none on the ground.
        let sharp = m.sharp_edges(30.0);
        let mut expect = 0;
        for &(i0, i1, j0, j1, _) in &TERRAIN_BUILDINGS {
            let per = 2 * (i1 - i0) + 2 * (j1 - j0);
            expect += 2 * per + 4; // rim + foot + 4 vertical corners
        }
        assert_eq!(sharp.len(), expect);
    }
}
