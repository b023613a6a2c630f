//! Self-intersecting triangle pairs: a BVH over face boxes finds candidate pairs, an exact-sign
//! triangle-triangle test decides them.
//!
//! Counting rule (documented on [`crate::metrics::TopologyStats::self_intersections`]):
//! - degenerate (zero-area) faces are skipped;
//! - faces sharing no vertex count when the closed triangles meet at all (touching counts);
//! - faces sharing one vertex count when they meet in more than that vertex;
//! - faces sharing an edge count only when coplanar and folded onto each other (their interiors
//!   overlap); faces with the same three vertices always count.
//!
//! Plane-side tests use Shewchuk's adaptive `orient3d` (crate `robust`), so the decision of
//! which side of a plane a vertex lies on, and whether triangles are coplanar, is exact.

use glam::{DVec2, DVec3};
use robust::{orient3d, Coord3D};

use crate::metrics::bvh::{Aabb, Bvh};

/// Counts self-intersecting pairs among `tris` (indices in `faces` used to detect sharing).
pub(crate) fn count(tris: &[[DVec3; 3]], faces: &[[u32; 3]]) -> usize {
    let keep: Vec<usize> = (0..tris.len()).filter(|&i| !degenerate(&tris[i])).collect();
    if keep.len() < 2 {
        return 0;
    }
    let boxes: Vec<Aabb> = tris.iter().map(Aabb::of).collect();
    let bvh = Bvh::new(keep.clone(), &boxes);
    let mut total = 0;
    for &i in &keep {
        bvh.for_each_overlap(&boxes[i], &boxes, |j| {
            if j > i && pair_intersects(tris, faces, i, j) {
                total += 1;
            }
        });
    }
    total
}

fn c3(p: DVec3) -> Coord3D<f64> {
    Coord3D {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// Exact sign of the side of `d` relative to the plane through `a`, `b`, `c`.
fn side(t: &[DVec3; 3], d: DVec3) -> i8 {
    let o = orient3d(c3(t[0]), c3(t[1]), c3(t[2]), c3(d));
    if o > 0.0 {
        1
    } else if o < 0.0 {
        -1
    } else {
        0
    }
}

fn degenerate(t: &[DVec3; 3]) -> bool {
    (t[1] - t[0]).cross(t[2] - t[0]) == DVec3::ZERO
}

fn pair_intersects(tris: &[[DVec3; 3]], faces: &[[u32; 3]], i: usize, j: usize) -> bool {
    let (fi, fj) = (faces[i], faces[j]);
    let shared: Vec<u32> = fi.iter().copied().filter(|v| fj.contains(v)).collect();
    let (t1, t2) = (&tris[i], &tris[j]);
    let s1 = t1.map(|p| side(t2, p));
    let s2 = t2.map(|p| side(t1, p));
    let coplanar = s1 == [0, 0, 0];
    match shared.len() {
        3 => true,
        2 => coplanar && coplanar_overlap_area(t1, t2),
        1 => {
            if coplanar {
                return coplanar_overlap_area(t1, t2);
            }
            let v = shared[0];
            shared_vertex_meet(t1, fi, &s1, t2, fj, &s2, v)
        }
        _ => {
            if coplanar {
                return coplanar_touch(t1, t2);
            }
            if s1.iter().all(|&s| s > 0) || s1.iter().all(|&s| s < 0) {
                return false;
            }
            if s2.iter().all(|&s| s > 0) || s2.iter().all(|&s| s < 0) {
                return false;
            }
            let dir = normal(t1).cross(normal(t2));
            let (a0, a1) = interval(t1, &s1, t2, dir);
            let (b0, b1) = interval(t2, &s2, t1, dir);
            // Closed intervals: touching counts for faces that share nothing.
            let tol = 1e-12 * (a1.abs() + a0.abs() + b0.abs() + b1.abs() + 1.0);
            a0.max(b0) <= a1.min(b1) + tol
        }
    }
}

fn normal(t: &[DVec3; 3]) -> DVec3 {
    (t[1] - t[0]).cross(t[2] - t[0])
}

/// Signed distance (unnormalised) of `p` to the plane of `t`.
fn dist(t: &[DVec3; 3], p: DVec3) -> f64 {
    normal(t).dot(p - t[0])
}

/// The parameter interval, along `dir`, of the part of `t` lying on the plane of `other`;
/// `sides` are the exact sides of `t`'s vertices relative to that plane (not all equal).
fn interval(t: &[DVec3; 3], sides: &[i8; 3], other: &[DVec3; 3], dir: DVec3) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut add = |p: DVec3| {
        let s = dir.dot(p);
        lo = lo.min(s);
        hi = hi.max(s);
    };
    for k in 0..3 {
        let (a, b) = (k, (k + 1) % 3);
        if sides[a] == 0 {
            add(t[a]);
        }
        if sides[a] * sides[b] < 0 {
            let (da, db) = (dist(other, t[a]), dist(other, t[b]));
            let denom = da - db;
            let w = if denom != 0.0 { da / denom } else { 0.5 };
            add(t[a] + (t[b] - t[a]) * w.clamp(0.0, 1.0));
        }
    }
    (lo, hi)
}

/// Non-coplanar triangles sharing exactly vertex `v`: each meets the other's plane in a segment
/// from `v` (or only in `v`); they meet beyond `v` iff both segments exist and point the same
/// way along the planes' common line.
fn shared_vertex_meet(
    t1: &[DVec3; 3],
    f1: [u32; 3],
    s1: &[i8; 3],
    t2: &[DVec3; 3],
    f2: [u32; 3],
    s2: &[i8; 3],
    v: u32,
) -> bool {
    let far_point =
        |t: &[DVec3; 3], f: [u32; 3], s: &[i8; 3], other: &[DVec3; 3]| -> Option<DVec3> {
            let k = f.iter().position(|&x| x == v)?;
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            match (s[a], s[b]) {
                (0, 0) => None, // both on the plane would make the triangles coplanar
                (0, _) => Some(t[a]),
                (_, 0) => Some(t[b]),
                (x, y) if x == y => None,
                _ => {
                    let (da, db) = (dist(other, t[a]), dist(other, t[b]));
                    let denom = da - db;
                    let w = if denom != 0.0 { da / denom } else { 0.5 };
                    Some(t[a] + (t[b] - t[a]) * w.clamp(0.0, 1.0))
                }
            }
        };
    let (Some(q1), Some(q2)) = (far_point(t1, f1, s1, t2), far_point(t2, f2, s2, t1)) else {
        return false;
    };
    let k1 = f1.iter().position(|&x| x == v).unwrap_or(0);
    let p = t1[k1];
    let (d1, d2) = (q1 - p, q2 - p);
    d1.dot(d2) > 1e-12 * d1.length() * d2.length()
}

/// Projects coplanar triangles to 2-d by dropping the normal's dominant axis.
fn project(t1: &[DVec3; 3], t2: &[DVec3; 3]) -> ([DVec2; 3], [DVec2; 3]) {
    let n = normal(t1).abs();
    let drop = if n.x >= n.y && n.x >= n.z {
        0
    } else if n.y >= n.z {
        1
    } else {
        2
    };
    let p = |v: DVec3| match drop {
        0 => DVec2::new(v.y, v.z),
        1 => DVec2::new(v.z, v.x),
        _ => DVec2::new(v.x, v.y),
    };
    (t1.map(p), t2.map(p))
}

/// Clips convex polygon `poly` by the triangle `t` (counter-clockwise), keeping boundary points.
fn clip(mut poly: Vec<DVec2>, t: &[DVec2; 3]) -> Vec<DVec2> {
    for k in 0..3 {
        let (a, b) = (t[k], t[(k + 1) % 3]);
        let inside = |p: DVec2| (b - a).perp_dot(p - a);
        let mut out = Vec::with_capacity(poly.len() + 1);
        for m in 0..poly.len() {
            let (p, q) = (poly[m], poly[(m + 1) % poly.len()]);
            let (dp, dq) = (inside(p), inside(q));
            if dp >= 0.0 {
                out.push(p);
            }
            if (dp >= 0.0) != (dq >= 0.0) {
                out.push(p + (q - p) * (dp / (dp - dq)));
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    poly
}

fn ccw(mut t: [DVec2; 3]) -> [DVec2; 3] {
    if (t[1] - t[0]).perp_dot(t[2] - t[0]) < 0.0 {
        t.swap(1, 2);
    }
    t
}

fn area(poly: &[DVec2]) -> f64 {
    (0..poly.len())
        .map(|k| poly[k].perp_dot(poly[(k + 1) % poly.len()]))
        .sum::<f64>()
        .abs()
        * 0.5
}

/// Coplanar triangles whose interiors overlap (intersection of positive area).
fn coplanar_overlap_area(t1: &[DVec3; 3], t2: &[DVec3; 3]) -> bool {
    let (a, b) = project(t1, t2);
    let (a, b) = (ccw(a), ccw(b));
    let inter = clip(a.to_vec(), &b);
    let scale = area(&a).min(area(&b));
    inter.len() >= 3 && area(&inter) > 1e-9 * scale
}

/// Coplanar closed triangles that meet at all.
fn coplanar_touch(t1: &[DVec3; 3], t2: &[DVec3; 3]) -> bool {
    let (a, b) = project(t1, t2);
    !clip(ccw(a).to_vec(), &ccw(b)).is_empty()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(p: [[f64; 3]; 3]) -> [DVec3; 3] {
        p.map(DVec3::from_array)
    }

    fn pair(a: [[f64; 3]; 3], b: [[f64; 3]; 3], fa: [u32; 3], fb: [u32; 3]) -> usize {
        count(&[t(a), t(b)], &[fa, fb])
    }

    #[test]
    fn crossing_and_separate() {
        let a = [[0., 0., 0.], [1., 0., 0.], [0., 1., 0.]];
        let piercing = [[0.2, 0.2, -1.], [0.2, 0.2, 1.], [0.3, 0.25, 1.]];
        assert_eq!(pair(a, piercing, [0, 1, 2], [3, 4, 5]), 1);
        let above = [[0.2, 0.2, 0.5], [0.6, 0.2, 0.5], [0.2, 0.6, 0.7]];
        assert_eq!(pair(a, above, [0, 1, 2], [3, 4, 5]), 0);
        // Near miss: box overlaps, triangle passes beside the hypotenuse.
        let beside = [[0.8, 0.8, -1.], [0.8, 0.8, 1.], [0.9, 0.7, 0.]];
        assert_eq!(pair(a, beside, [0, 1, 2], [3, 4, 5]), 0);
    }

    #[test]
    fn adjacency_rules() {
        let a = [[0., 0., 0.], [1., 0., 0.], [0., 1., 0.]];
        // Shared edge, folded up: not an intersection.
        let hinge = [[0., 0., 0.], [1., 0., 0.], [0.5, -0.5, 0.5]];
        assert_eq!(pair(a, hinge, [0, 1, 2], [0, 1, 3]), 0);
        // Shared edge, coplanar, folded onto a: overlap counts.
        let folded = [[0., 0., 0.], [1., 0., 0.], [0.3, 0.3, 0.]];
        assert_eq!(pair(a, folded, [0, 1, 2], [0, 1, 3]), 1);
        // Shared edge, coplanar, other side: a flat quad, fine.
        let flat = [[0., 0., 0.], [1., 0., 0.], [0.5, -0.5, 0.]];
        assert_eq!(pair(a, flat, [0, 1, 2], [0, 1, 3]), 0);
        // Shared vertex, fan neighbour: fine.
        let fan = [[0., 0., 0.], [-1., 0., 0.5], [0., -1., 0.5]];
        assert_eq!(pair(a, fan, [0, 1, 2], [0, 3, 4]), 0);
        // Shared vertex, passing through a: counts.
        let through = [[0., 0., 0.], [0.5, 0.5, 1.], [0.5, 0.2, -1.]];
        assert_eq!(pair(a, through, [0, 1, 2], [0, 3, 4]), 1);
        // Same three vertices.
        assert_eq!(pair(a, a, [0, 1, 2], [2, 1, 0]), 1);
    }

    #[test]
    fn grid_of_disjoint_triangles_has_none() {
        let mut tris = Vec::new();
        let mut faces = Vec::new();
        for k in 0..400u32 {
            let (x, y) = (f64::from(k % 20), f64::from(k / 20));
            tris.push(t([[x, y, 0.], [x + 0.9, y, 0.], [x, y + 0.9, 0.1]]));
            faces.push([3 * k, 3 * k + 1, 3 * k + 2]);
        }
        assert_eq!(count(&tris, &faces), 0);
        // One big triangle crossing all of them.
        tris.push(t([[-1., -1., 0.05], [40., -1., 0.05], [-1., 40., 0.05]]));
        faces.push([5000, 5001, 5002]);
        assert_eq!(count(&tris, &faces), 400);
    }
}
