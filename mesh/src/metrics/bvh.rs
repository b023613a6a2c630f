//! A bounding-volume hierarchy over triangles: overlap queries (self-intersection candidates)
//! and nearest-surface queries (point-to-mesh distance for the Chamfer distance).

use glam::DVec3;

/// Triangles per leaf.
const LEAF: usize = 4;

/// An axis-aligned box.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Aabb {
    pub(crate) lo: DVec3,
    pub(crate) hi: DVec3,
}

impl Aabb {
    pub(crate) fn of(t: &[DVec3; 3]) -> Aabb {
        Aabb {
            lo: t[0].min(t[1]).min(t[2]),
            hi: t[0].max(t[1]).max(t[2]),
        }
    }

    fn union(self, o: Aabb) -> Aabb {
        Aabb {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }

    pub(crate) fn overlaps(&self, o: &Aabb) -> bool {
        self.lo.cmple(o.hi).all() && o.lo.cmple(self.hi).all()
    }

    /// Squared distance from `p` to the box (0 inside).
    fn distance_sq(&self, p: DVec3) -> f64 {
        (self.lo - p)
            .max(p - self.hi)
            .max(DVec3::ZERO)
            .length_squared()
    }
}

#[derive(Debug)]
struct Node {
    bbox: Aabb,
    /// Leaf: range `a..b` into `order`; inner: children `a`, `b`.
    a: usize,
    b: usize,
    leaf: bool,
}

/// A BVH over a subset of triangles (median split on the widest axis of the box centres).
#[derive(Debug)]
pub(crate) struct Bvh {
    order: Vec<usize>,
    nodes: Vec<Node>,
}

impl Bvh {
    /// Builds over the triangles `items` (indices into `boxes`).
    pub(crate) fn new(items: Vec<usize>, boxes: &[Aabb]) -> Bvh {
        let mut bvh = Bvh {
            order: items,
            nodes: Vec::new(),
        };
        let n = bvh.order.len();
        if n > 0 {
            build(&mut bvh.order, 0, n, boxes, &mut bvh.nodes);
        }
        bvh
    }

    /// Calls `f` for every item whose box overlaps `query`.
    pub(crate) fn for_each_overlap(&self, query: &Aabb, boxes: &[Aabb], mut f: impl FnMut(usize)) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = vec![0usize];
        while let Some(ni) = stack.pop() {
            let node = &self.nodes[ni];
            if !node.bbox.overlaps(query) {
                continue;
            }
            if node.leaf {
                for &j in &self.order[node.a..node.b] {
                    if boxes[j].overlaps(query) {
                        f(j);
                    }
                }
            } else {
                stack.push(node.a);
                stack.push(node.b);
            }
        }
    }

    /// Squared distance from `p` to the nearest triangle; infinity when empty.
    pub(crate) fn nearest_sq(&self, p: DVec3, tris: &[[DVec3; 3]]) -> f64 {
        let mut best = f64::INFINITY;
        if self.nodes.is_empty() {
            return best;
        }
        let mut stack = vec![(0usize, self.nodes[0].bbox.distance_sq(p))];
        while let Some((ni, bound)) = stack.pop() {
            if bound >= best {
                continue;
            }
            let node = &self.nodes[ni];
            if node.leaf {
                for &j in &self.order[node.a..node.b] {
                    best = best.min(closest_point(p, &tris[j]).distance_squared(p));
                }
            } else {
                let (da, db) = (
                    self.nodes[node.a].bbox.distance_sq(p),
                    self.nodes[node.b].bbox.distance_sq(p),
                );
                // Nearer child popped first.
                if da < db {
                    stack.push((node.b, db));
                    stack.push((node.a, da));
                } else {
                    stack.push((node.a, da));
                    stack.push((node.b, db));
                }
            }
        }
        best
    }
}

fn build(
    order: &mut [usize],
    start: usize,
    end: usize,
    boxes: &[Aabb],
    nodes: &mut Vec<Node>,
) -> usize {
    let bbox = order[start..end]
        .iter()
        .map(|&i| boxes[i])
        .reduce(Aabb::union)
        .unwrap_or(Aabb {
            lo: DVec3::ZERO,
            hi: DVec3::ZERO,
        });
    let id = nodes.len();
    nodes.push(Node {
        bbox,
        a: start,
        b: end,
        leaf: true,
    });
    if end - start <= LEAF {
        return id;
    }
    let ext = bbox.hi - bbox.lo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let centre = |i: usize| boxes[i].lo[axis] + boxes[i].hi[axis];
    let mid = (end - start) / 2;
    order[start..end].select_nth_unstable_by(mid, |&a, &b| centre(a).total_cmp(&centre(b)));
    let left = build(order, start, start + mid, boxes, nodes);
    let right = build(order, start + mid, end, boxes, nodes);
    nodes[id] = Node {
        bbox,
        a: left,
        b: right,
        leaf: false,
    };
    id
}

/// The point of triangle `t` closest to `p` (Ericson, Real-Time Collision Detection, 5.1.5).
pub(crate) fn closest_point(p: DVec3, t: &[DVec3; 3]) -> DVec3 {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = va + vb + vc;
    if denom == 0.0 {
        // Degenerate triangle: the closest of its corners (edges are covered above).
        return a;
    }
    let (v, w) = (vb / denom, vc / denom);
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closest_point_regions() {
        let t = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let near = |p: DVec3, want: DVec3| {
            let got = closest_point(p, &t);
            assert!(got.distance(want) < 1e-12, "{p} -> {got}, want {want}");
        };
        near(DVec3::new(0.2, 0.2, 1.0), DVec3::new(0.2, 0.2, 0.0));
        near(DVec3::new(-1.0, -1.0, 0.0), DVec3::ZERO);
        near(DVec3::new(0.5, -1.0, 0.0), DVec3::new(0.5, 0.0, 0.0));
        near(DVec3::new(1.0, 1.0, 0.0), DVec3::new(0.5, 0.5, 0.0));
        near(DVec3::new(3.0, -1.0, 2.0), DVec3::X);
    }

    #[test]
    fn nearest_matches_brute_force() {
        let mut tris = Vec::new();
        for k in 0..200 {
            let o = DVec3::new(f64::from(k % 10), f64::from(k / 10 % 5), f64::from(k / 50));
            tris.push([
                o,
                o + DVec3::new(0.7, 0.1, 0.0),
                o + DVec3::new(0.0, 0.6, 0.3),
            ]);
        }
        let boxes: Vec<Aabb> = tris.iter().map(Aabb::of).collect();
        let bvh = Bvh::new((0..tris.len()).collect(), &boxes);
        for k in 0..100 {
            let p = DVec3::new(
                f64::from(k) * 0.13 - 2.0,
                f64::from(k % 7) * 0.9,
                f64::from(k % 5) - 0.5,
            );
            let brute = tris
                .iter()
                .map(|t| closest_point(p, t).distance_squared(p))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(bvh.nearest_sq(p, &tris), brute);
        }
    }
}
