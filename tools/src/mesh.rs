//! Triangle meshes: OFF input/output, the unit-box transform, face normals,
//! sharp edges, and an exact closest-triangle index.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context, Result};

use crate::bvh::{tri_box, Bvh};
use crate::geom::{self, V3};

/// An indexed triangle mesh.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub verts: Vec<V3>,
    pub tris: Vec<[u32; 3]>,
}

/// Axis-aligned bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub lo: V3,
    pub hi: V3,
}

impl Aabb {
    pub fn of_points<'a>(pts: impl IntoIterator<Item = &'a V3>) -> Aabb {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Aabb { lo, hi }
    }
    pub fn extent(&self) -> V3 {
        geom::sub(self.hi, self.lo)
    }
    pub fn diagonal(&self) -> f64 {
        geom::norm(self.extent())
    }
}

impl Mesh {
    /// The three corners of triangle `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [V3; 3] {
        let [a, b, c] = self.tris[t];
        [
            self.verts[a as usize],
            self.verts[b as usize],
            self.verts[c as usize],
        ]
    }

    /// Bounds of the vertices that some triangle uses.
    pub fn bbox(&self) -> Aabb {
        let mut used = vec![false; self.verts.len()];
        for t in &self.tris {
            for &v in t {
                used[v as usize] = true;
            }
        }
        Aabb::of_points(
            self.verts
                .iter()
                .zip(&used)
                .filter(|(_, &u)| u)
                .map(|(v, _)| v),
        )
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.tris.len())
            .map(|t| {
                let [a, b, c] = self.corners(t);
                geom::triangle_area(a, b, c)
            })
            .sum()
    }

    /// The unit-box transform shared by the generator and the evaluator:
    /// translate the bounding box's min corner to the origin and scale
    /// uniformly so the largest extent is 1. Returns `(offset, scale)` with
    /// `p' = (p - offset) * scale`.
    pub fn unit_box_transform(&self) -> Result<(V3, f64)> {
        let bb = self.bbox();
        let e = bb.extent();
        let m = e[0].max(e[1]).max(e[2]);
        if !m.is_finite() || m <= 0.0 {
            bail!("mesh has an empty or degenerate bounding box (largest extent {m})");
        }
        Ok((bb.lo, 1.0 / m))
    }

    /// Applies [`Mesh::unit_box_transform`] in place.
    pub fn normalize_unit_box(&mut self) -> Result<()> {
        let (o, s) = self.unit_box_transform()?;
        for v in &mut self.verts {
            *v = geom::scale(geom::sub(*v, o), s);
        }
        Ok(())
    }

    /// Unit normal of every triangle (zero for a degenerate one).
    pub fn face_normals(&self) -> Vec<V3> {
        (0..self.tris.len())
            .map(|t| {
                let [a, b, c] = self.corners(t);
                geom::triangle_normal(a, b, c)
            })
            .collect()
    }

    /// Sharp edges: interior edges shared by exactly two faces whose normals
    /// differ by more than `angle_deg` degrees. Boundary edges (one face) and
    /// non-manifold edges (three or more) are never sharp. Vertices with
    /// identical coordinates are treated as one, and a neighbour traversing
    /// the shared edge in the same direction (inconsistent winding) has its
    /// normal flipped before comparing. Returns vertex-position pairs.
    pub fn sharp_edges(&self, angle_deg: f64) -> Vec<[V3; 2]> {
        // Weld exactly coincident vertices.
        let mut canon: HashMap<[u64; 3], u32> = HashMap::new();
        let ids: Vec<u32> = self
            .verts
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let key = [
                    (v[0] + 0.0).to_bits(),
                    (v[1] + 0.0).to_bits(),
                    (v[2] + 0.0).to_bits(),
                ];
                *canon.entry(key).or_insert(i as u32)
            })
            .collect();
        let normals = self.face_normals();
        // edge (lo, hi) -> list of (face, forward?)
        let mut edges: HashMap<(u32, u32), Vec<(u32, bool)>> = HashMap::new();
        for (f, t) in self.tris.iter().enumerate() {
            let c = [ids[t[0] as usize], ids[t[1] as usize], ids[t[2] as usize]];
            if c[0] == c[1] || c[1] == c[2] || c[0] == c[2] {
                continue; // collapsed face
            }
            for k in 0..3 {
                let (u, v) = (c[k], c[(k + 1) % 3]);
                let key = if u < v { (u, v) } else { (v, u) };
                edges.entry(key).or_default().push((f as u32, u < v));
            }
        }
        let cos_thr = angle_deg.to_radians().cos();
        let mut out = Vec::new();
        let mut keys: Vec<_> = edges.into_iter().collect();
        keys.sort_unstable_by_key(|(k, _)| *k);
        for ((u, v), fs) in keys {
            if fs.len() != 2 {
                continue;
            }
            let (fa, da) = fs[0];
            let (fb, db) = fs[1];
            let na = normals[fa as usize];
            let mut nb = normals[fb as usize];
            if geom::norm2(na) == 0.0 || geom::norm2(nb) == 0.0 {
                continue;
            }
            if da == db {
                nb = geom::scale(nb, -1.0);
            }
            if geom::dot(na, nb) < cos_thr {
                out.push([self.verts[u as usize], self.verts[v as usize]]);
            }
        }
        out
    }
}

/// Reads an OFF file (`OFF` header, optional `#` comments, counts, vertex
/// lines of which the first three numbers are used, face lines `n i0 .. in-1`
/// triangulated as fans; trailing colours are ignored).
pub fn read_off(path: &Path) -> Result<Mesh> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_off(&text).with_context(|| format!("parsing OFF file {}", path.display()))
}

/// Parses OFF text; see [`read_off`].
pub fn parse_off(text: &str) -> Result<Mesh> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim()))
        .filter(|(_, l)| !l.is_empty());
    let (ln, first) = lines.next().context("empty file")?;
    let mut toks: Vec<&str> = first.split_whitespace().collect();
    let head = toks.remove(0);
    if !head.ends_with("OFF") {
        bail!("line {ln}: expected an OFF header, found {head:?}");
    }
    if head.contains('n') || head.contains('4') {
        bail!("line {ln}: OFF variant {head:?} is not supported");
    }
    if toks.is_empty() {
        let (_, l) = lines.next().context("missing vertex/face counts")?;
        toks = l.split_whitespace().collect();
    }
    if toks.len() < 2 {
        bail!("malformed counts line {toks:?}");
    }
    let nv: usize = toks[0]
        .parse()
        .with_context(|| format!("bad vertex count {:?}", toks[0]))?;
    let nf: usize = toks[1]
        .parse()
        .with_context(|| format!("bad face count {:?}", toks[1]))?;
    let mut verts = Vec::with_capacity(nv);
    for i in 0..nv {
        let (ln, l) = lines
            .next()
            .with_context(|| format!("file ends at vertex {i} of {nv}"))?;
        let mut it = l.split_whitespace();
        let mut v = [0.0; 3];
        for x in v.iter_mut() {
            let t = it
                .next()
                .with_context(|| format!("line {ln}: vertex needs 3 coordinates"))?;
            let val: f64 = t
                .parse()
                .with_context(|| format!("line {ln}: bad coordinate {t:?}"))?;
            if !val.is_finite() {
                bail!("line {ln}: non-finite coordinate {t:?}");
            }
            *x = val;
        }
        verts.push(v);
    }
    let mut tris = Vec::with_capacity(nf);
    for i in 0..nf {
        let (ln, l) = lines
            .next()
            .with_context(|| format!("file ends at face {i} of {nf}"))?;
        let mut it = l.split_whitespace();
        let t = it.next().context("empty face line")?;
        let n: usize = t
            .parse()
            .with_context(|| format!("line {ln}: bad face size {t:?}"))?;
        let mut idx = Vec::with_capacity(n);
        for _ in 0..n {
            let t = it
                .next()
                .with_context(|| format!("line {ln}: face has fewer than {n} indices"))?;
            let k: usize = t
                .parse()
                .with_context(|| format!("line {ln}: bad vertex index {t:?}"))?;
            if k >= nv {
                bail!("line {ln}: vertex index {k} out of range (0..{nv})");
            }
            idx.push(k as u32);
        }
        for j in 1..n.saturating_sub(1) {
            tris.push([idx[0], idx[j], idx[j + 1]]);
        }
    }
    Ok(Mesh { verts, tris })
}

/// Writes `mesh` as OFF with shortest round-trip decimal coordinates, so a
/// reader gets the same doubles back. `comment` lines are written as `#`.
pub fn write_off(path: &Path, mesh: &Mesh, comment: &str) -> Result<()> {
    let mut s = String::with_capacity(64 * (mesh.verts.len() + mesh.tris.len()));
    s.push_str("OFF\n");
    for l in comment.lines() {
        let _ = writeln!(s, "# {l}");
    }
    let _ = writeln!(s, "{} {} 0", mesh.verts.len(), mesh.tris.len());
    for v in &mesh.verts {
        let _ = writeln!(s, "{} {} {}", v[0], v[1], v[2]);
    }
    for t in &mesh.tris {
        let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// Exact closest-triangle queries on a mesh (BVH over its non-degenerate
/// triangles; a zero-area triangle is covered by its neighbours' edges).
pub struct MeshIndex<'a> {
    pub mesh: &'a Mesh,
    pub normals: Vec<V3>,
    bvh: Bvh,
}

impl<'a> MeshIndex<'a> {
    pub fn new(mesh: &'a Mesh) -> MeshIndex<'a> {
        let normals = mesh.face_normals();
        let boxes: Vec<_> = (0..mesh.tris.len())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                tri_box(a, b, c)
            })
            .collect();
        let ids: Vec<u32> = (0..mesh.tris.len() as u32)
            .filter(|&t| geom::norm2(normals[t as usize]) > 0.0)
            .collect();
        let bvh = Bvh::build(&boxes, ids);
        MeshIndex { mesh, normals, bvh }
    }

    /// Number of triangles indexed (non-degenerate ones).
    pub fn len(&self) -> usize {
        self.bvh.len()
    }

    /// True if no triangle is indexed.
    pub fn is_empty(&self) -> bool {
        self.bvh.is_empty()
    }

    /// `(triangle, closest point, distance)` for `p`.
    pub fn closest(&self, p: V3) -> Option<(u32, V3, f64)> {
        self.bvh
            .nearest(p, |t, p| {
                let [a, b, c] = self.mesh.corners(t as usize);
                geom::closest_point_triangle(p, a, b, c)
            })
            .map(|(t, q, d2)| (t, q, d2.sqrt()))
    }
}

/// Exact distance-to-nearest-segment queries (used for sharp edges).
pub struct SegmentIndex {
    segs: Vec<[V3; 2]>,
    bvh: Bvh,
}

impl SegmentIndex {
    pub fn new(segs: Vec<[V3; 2]>) -> SegmentIndex {
        let boxes: Vec<_> = segs.iter().map(|s| tri_box(s[0], s[1], s[1])).collect();
        let bvh = Bvh::build(&boxes, (0..segs.len() as u32).collect());
        SegmentIndex { segs, bvh }
    }

    pub fn len(&self) -> usize {
        self.segs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.segs.is_empty()
    }

    /// True if some segment is within distance `r` of `p` (inclusive).
    pub fn within(&self, p: V3, r: f64) -> bool {
        // nearest_within keeps strictly-closer primitives: widen the search
        // slightly, then test the exact distance inclusively.
        let r2 = r * r;
        self.bvh
            .nearest_within(p, r2 * (1.0 + 1e-9) + f64::MIN_POSITIVE, |i, p| {
                let s = &self.segs[i as usize];
                geom::closest_point_segment(p, s[0], s[1])
            })
            .is_some_and(|(_, _, d2)| d2 <= r2)
    }

    /// Distance from `p` to the nearest segment (infinite if none).
    pub fn distance(&self, p: V3) -> f64 {
        self.bvh
            .nearest(p, |i, p| {
                let s = &self.segs[i as usize];
                geom::closest_point_segment(p, s[0], s[1])
            })
            .map_or(f64::INFINITY, |(_, _, d2)| d2.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_round_trip() {
        let text = "OFF\n# comment\n4 1 0\n0 0 0\n1 0 0 # tail\n1 1 0\n0 1 0\n4 0 1 2 3 255 0 0\n";
        let m = parse_off(text).unwrap();
        assert_eq!(m.verts.len(), 4);
        assert_eq!(m.tris, vec![[0, 1, 2], [0, 2, 3]]);
        let m2 = parse_off("OFF 3 1 0\n0.1 0.2 0.3\n1e-3 2 3\n4 5 6\n3 0 1 2\n").unwrap();
        assert_eq!(m2.verts[1], [1e-3, 2.0, 3.0]);
        assert!(parse_off("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n").is_err());
        assert!(parse_off("PLY\n").is_err());
        let dir = std::env::temp_dir().join(format!("msdn-off-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("m.off");
        let mut m3 = m.clone();
        m3.verts[2] = [0.1 + 0.2, 1.0 / 3.0, 1e-300];
        write_off(&p, &m3, "a\nb").unwrap();
        let back = read_off(&p).unwrap();
        assert_eq!(back.verts, m3.verts);
        assert_eq!(back.tris, m3.tris);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unit_box() {
        let mut m = Mesh {
            verts: vec![[1.0, 2.0, 3.0], [5.0, 2.0, 3.0], [1.0, 4.0, 4.0]],
            tris: vec![[0, 1, 2]],
        };
        m.normalize_unit_box().unwrap();
        assert_eq!(m.bbox().lo, [0.0, 0.0, 0.0]);
        assert_eq!(m.bbox().hi, [1.0, 0.5, 0.25]);
    }
}
