//! Small vector helpers and exact closest-point queries.

pub type V3 = [f64; 3];

#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm2(a: V3) -> f64 {
    dot(a, a)
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn dist2(a: V3, b: V3) -> f64 {
    norm2(sub(a, b))
}
/// `a` scaled to unit length; the zero vector stays zero.
#[inline]
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// Closest point to `p` on segment `ab`.
#[inline]
pub fn closest_point_segment(p: V3, a: V3, b: V3) -> V3 {
    let ab = sub(b, a);
    let l2 = norm2(ab);
    if l2 <= 0.0 {
        return a;
    }
    let t = (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0);
    add(a, scale(ab, t))
}

/// Closest point to `p` on triangle `abc` (Ericson, *Real-Time Collision
/// Detection*, 5.1.5: Voronoi regions of vertices, edges, then the face).
/// A degenerate (zero-area) triangle falls back to its three edges.
pub fn closest_point_triangle(p: V3, a: V3, b: V3, c: V3) -> V3 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a; // vertex region A
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b; // vertex region B
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return add(a, scale(ab, v)); // edge AB
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c; // vertex region C
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return add(a, scale(ac, w)); // edge AC
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return add(b, scale(sub(c, b), w)); // edge BC
    }
    let sum = va + vb + vc;
    if !sum.is_finite() || sum <= 0.0 {
        // Degenerate triangle: the closest point lies on one of its edges.
        let mut best = closest_point_segment(p, a, b);
        for q in [
            closest_point_segment(p, b, c),
            closest_point_segment(p, c, a),
        ] {
            if dist2(p, q) < dist2(p, best) {
                best = q;
            }
        }
        return best;
    }
    let denom = 1.0 / sum;
    let v = vb * denom;
    let w = vc * denom;
    add(a, add(scale(ab, v), scale(ac, w))) // face region
}

/// Unit normal of triangle `abc` (right-hand rule), zero if degenerate.
pub fn triangle_normal(a: V3, b: V3, c: V3) -> V3 {
    normalize(cross(sub(b, a), sub(c, a)))
}

/// Area of triangle `abc`.
pub fn triangle_area(a: V3, b: V3, c: V3) -> f64 {
    0.5 * norm(cross(sub(b, a), sub(c, a)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn rand_v(r: &mut Rng, s: f64) -> V3 {
        [
            (r.uniform() - 0.5) * s,
            (r.uniform() - 0.5) * s,
            (r.uniform() - 0.5) * s,
        ]
    }

    /// An independent exact reference: the nearest of the face projection
    /// (when it falls inside, by barycentric sign test) and the three edge
    /// projections.
    fn reference(p: V3, a: V3, b: V3, c: V3) -> V3 {
        let n = cross(sub(b, a), sub(c, a));
        let mut cands = vec![
            closest_point_segment(p, a, b),
            closest_point_segment(p, b, c),
            closest_point_segment(p, c, a),
        ];
        let nn = norm2(n);
        if nn > 0.0 {
            let q = sub(p, scale(n, dot(sub(p, a), n) / nn));
            let s1 = dot(cross(sub(b, a), sub(q, a)), n);
            let s2 = dot(cross(sub(c, b), sub(q, b)), n);
            let s3 = dot(cross(sub(a, c), sub(q, c)), n);
            if s1 >= 0.0 && s2 >= 0.0 && s3 >= 0.0 {
                cands.push(q);
            }
        }
        let mut best = cands[0];
        for q in cands {
            if dist2(p, q) < dist2(p, best) {
                best = q;
            }
        }
        best
    }

    #[test]
    fn random_points_match_reference() {
        let mut r = Rng::new(11, 0);
        for _ in 0..20_000 {
            let (a, b, c) = (
                rand_v(&mut r, 2.0),
                rand_v(&mut r, 2.0),
                rand_v(&mut r, 2.0),
            );
            let p = rand_v(&mut r, 4.0);
            let q = closest_point_triangle(p, a, b, c);
            let q_ref = reference(p, a, b, c);
            let (d, d_ref) = (dist2(p, q).sqrt(), dist2(p, q_ref).sqrt());
            assert!((d - d_ref).abs() <= 1e-12 * (1.0 + d_ref), "{d} vs {d_ref}");
            // And no dense barycentric sample is closer.
            for i in 0..=8 {
                for j in 0..=(8 - i) {
                    let (u, v) = (i as f64 / 8.0, j as f64 / 8.0);
                    let s = add(a, add(scale(sub(b, a), u), scale(sub(c, a), v)));
                    assert!(dist2(p, s).sqrt() >= d - 1e-12);
                }
            }
        }
    }

    #[test]
    fn constructed_regions() {
        let mut r = Rng::new(12, 0);
        for _ in 0..5_000 {
            let (a, b, c) = (
                rand_v(&mut r, 2.0),
                rand_v(&mut r, 2.0),
                rand_v(&mut r, 2.0),
            );
            let n = triangle_normal(a, b, c);
            if triangle_area(a, b, c) < 1e-3 {
                continue;
            }
            let h = (r.uniform() - 0.5) * 2.0;
            // Face region: interior point lifted along the normal.
            let (mut u, mut v) = (r.uniform(), r.uniform());
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            let f = add(a, add(scale(sub(b, a), u), scale(sub(c, a), v)));
            let q = closest_point_triangle(add(f, scale(n, h)), a, b, c);
            assert!(dist2(q, f).sqrt() < 1e-9, "face");
            // Edge region: point on edge ab pushed outward in-plane.
            let t = r.uniform();
            let e = add(a, scale(sub(b, a), t));
            let out = normalize(cross(sub(b, a), n)); // outward from ab (c is on the other side)
            assert!(dot(out, sub(c, a)) < 0.0);
            let p = add(e, add(scale(out, r.uniform()), scale(n, h)));
            let q = closest_point_triangle(p, a, b, c);
            assert!(dist2(q, e).sqrt() < 1e-9, "edge");
            // Vertex region: beyond a, inside the cone of outward edge normals.
            let o_ab = out;
            let o_ca = normalize(cross(n, sub(c, a)));
            assert!(dot(o_ca, sub(b, a)) < 0.0);
            let w = r.uniform();
            let dir = add(scale(o_ab, w), scale(o_ca, 1.0 - w));
            // The cone of the vertex region is between the two edge normals.
            let p = add(a, add(scale(dir, r.uniform() + 0.01), scale(n, h)));
            let q = closest_point_triangle(p, a, b, c);
            assert!(dist2(q, a).sqrt() < 1e-9, "vertex");
        }
    }

    #[test]
    fn degenerate_triangle() {
        let a = [0.0, 0.0, 0.0];
        let b = [1.0, 0.0, 0.0];
        let c = [2.0, 0.0, 0.0];
        let q = closest_point_triangle([1.5, 1.0, 0.0], a, b, c);
        assert!(dist2(q, [1.5, 0.0, 0.0]) < 1e-24);
        let q = closest_point_triangle([0.5, 1.0, 0.0], a, a, a);
        assert_eq!(q, a);
    }
}
