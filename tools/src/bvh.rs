//! A bounding-volume hierarchy over axis-aligned boxes for exact
//! nearest-primitive queries (branch and bound: a subtree is skipped only when
//! its box is farther than the best distance found so far, so the answer is
//! the same as a brute-force scan).

use crate::geom::{self, V3};

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: V3,
    hi: V3,
    /// Leaf: index of the first primitive in `order`; inner: index of the
    /// left child (the right child is `left + 1`).
    start: u32,
    /// Number of primitives for a leaf, 0 for an inner node.
    count: u32,
}

/// A BVH over primitives given by their bounding boxes.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const LEAF_SIZE: usize = 4;

#[inline]
fn box_dist2(p: V3, lo: V3, hi: V3) -> f64 {
    let mut d = 0.0;
    for k in 0..3 {
        let e = if p[k] < lo[k] {
            lo[k] - p[k]
        } else if p[k] > hi[k] {
            p[k] - hi[k]
        } else {
            0.0
        };
        d += e * e;
    }
    d
}

impl Bvh {
    /// Builds over `boxes[i] = (lo, hi)` of primitive `i`; `ids` selects which
    /// primitives to include (e.g. all non-degenerate triangles).
    pub fn build(boxes: &[(V3, V3)], ids: Vec<u32>) -> Bvh {
        let mut order = ids;
        let cent: Vec<V3> = boxes
            .iter()
            .map(|(lo, hi)| geom::scale(geom::add(*lo, *hi), 0.5))
            .collect();
        let mut nodes = Vec::with_capacity(2 * order.len() / LEAF_SIZE + 2);
        nodes.push(Node {
            lo: [0.0; 3],
            hi: [0.0; 3],
            start: 0,
            count: 0,
        });
        if !order.is_empty() {
            let n = order.len();
            build_rec(&mut nodes, 0, &mut order, 0, n, boxes, &cent);
        } else {
            nodes[0].lo = [f64::INFINITY; 3];
            nodes[0].hi = [f64::NEG_INFINITY; 3];
        }
        Bvh { nodes, order }
    }

    /// Number of primitives in the tree.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// True if the tree holds no primitive.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The primitive nearest to `p`: `(id, closest point, squared distance)`,
    /// where `closest(id, p)` gives the closest point of primitive `id`. `None`
    /// for an empty tree. Exact: equal to a scan over all primitives.
    pub fn nearest<F>(&self, p: V3, closest: F) -> Option<(u32, V3, f64)>
    where
        F: Fn(u32, V3) -> V3,
    {
        self.nearest_within(p, f64::INFINITY, closest)
    }

    /// As [`Bvh::nearest`], considering only primitives with squared distance
    /// `< max_d2`.
    pub fn nearest_within<F>(&self, p: V3, max_d2: f64, closest: F) -> Option<(u32, V3, f64)>
    where
        F: Fn(u32, V3) -> V3,
    {
        if self.order.is_empty() {
            return None;
        }
        let mut best: Option<(u32, V3)> = None;
        let mut best_d2 = max_d2;
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        let root = &self.nodes[0];
        stack.push((0, box_dist2(p, root.lo, root.hi)));
        while let Some((ni, lb)) = stack.pop() {
            if lb >= best_d2 {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.start as usize;
                for &id in &self.order[s..s + node.count as usize] {
                    let q = closest(id, p);
                    let d2 = geom::dist2(p, q);
                    if d2 < best_d2 {
                        best_d2 = d2;
                        best = Some((id, q));
                    }
                }
            } else {
                let l = node.start;
                let r = l + 1;
                let (nl, nr) = (&self.nodes[l as usize], &self.nodes[r as usize]);
                let dl = box_dist2(p, nl.lo, nl.hi);
                let dr = box_dist2(p, nr.lo, nr.hi);
                // Push the farther child first so the nearer is visited next.
                if dl <= dr {
                    stack.push((r, dr));
                    stack.push((l, dl));
                } else {
                    stack.push((l, dl));
                    stack.push((r, dr));
                }
            }
        }
        best.map(|(id, q)| (id, q, best_d2))
    }
}

fn build_rec(
    nodes: &mut Vec<Node>,
    ni: usize,
    order: &mut [u32],
    start: usize,
    end: usize,
    boxes: &[(V3, V3)],
    cent: &[V3],
) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut clo = [f64::INFINITY; 3];
    let mut chi = [f64::NEG_INFINITY; 3];
    for &id in &order[start..end] {
        let (blo, bhi) = boxes[id as usize];
        let c = cent[id as usize];
        for k in 0..3 {
            lo[k] = lo[k].min(blo[k]);
            hi[k] = hi[k].max(bhi[k]);
            clo[k] = clo[k].min(c[k]);
            chi[k] = chi[k].max(c[k]);
        }
    }
    nodes[ni].lo = lo;
    nodes[ni].hi = hi;
    let n = end - start;
    let ext = geom::sub(chi, clo);
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    if n <= LEAF_SIZE || ext[axis].is_nan() || ext[axis] <= 0.0 {
        nodes[ni].start = start as u32;
        nodes[ni].count = n as u32;
        return;
    }
    let mid = n / 2;
    order[start..end].select_nth_unstable_by(mid, |&a, &b| {
        cent[a as usize][axis].total_cmp(&cent[b as usize][axis])
    });
    let left = nodes.len();
    let blank = Node {
        lo: [0.0; 3],
        hi: [0.0; 3],
        start: 0,
        count: 0,
    };
    nodes.push(blank);
    nodes.push(blank);
    nodes[ni].start = left as u32;
    nodes[ni].count = 0;
    build_rec(nodes, left, order, start, start + mid, boxes, cent);
    build_rec(nodes, left + 1, order, start + mid, end, boxes, cent);
}

/// Bounding box of a triangle.
pub fn tri_box(a: V3, b: V3, c: V3) -> (V3, V3) {
    let mut lo = a;
    let mut hi = a;
    for v in [b, c] {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::closest_point_triangle;
    use crate::rng::Rng;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn bvh_equals_brute_force() {
        let mut r = Rng::new(5, 0);
        // A soup of small random triangles plus a few big ones.
        let mut tris: Vec<[V3; 3]> = Vec::new();
        for i in 0..3000 {
            let s = if i % 500 == 0 { 1.0 } else { 0.05 };
            let o = [r.uniform(), r.uniform(), r.uniform()];
            let mut t = [o; 3];
            for v in t.iter_mut().skip(1) {
                for k in 0..3 {
                    v[k] += (r.uniform() - 0.5) * s;
                }
            }
            tris.push(t);
        }
        let boxes: Vec<_> = tris.iter().map(|t| tri_box(t[0], t[1], t[2])).collect();
        let bvh = Bvh::build(&boxes, (0..tris.len() as u32).collect());
        let f = |id: u32, p: V3| {
            let t = &tris[id as usize];
            closest_point_triangle(p, t[0], t[1], t[2])
        };
        for _ in 0..2000 {
            let p = [
                r.uniform() * 1.6 - 0.3,
                r.uniform() * 1.6 - 0.3,
                r.uniform() * 1.6 - 0.3,
            ];
            let (_, _, d2) = bvh.nearest(p, f).unwrap();
            let brute = (0..tris.len() as u32)
                .map(|i| geom::dist2(p, f(i, p)))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(d2, brute);
        }
    }

    #[test]
    fn empty_tree() {
        let bvh = Bvh::build(&[], Vec::new());
        assert!(bvh.nearest([0.0; 3], |_, p| p).is_none());
    }
}
