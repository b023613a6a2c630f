//! A static 3-d tree over points for nearest-neighbour queries (Chamfer distance).
//!
//! Hand-written rather than a crate because mutable k-d trees in the ecosystem refuse or
//! mishandle many points sharing one coordinate, which flat meshes produce by the thousand.

use glam::DVec3;

/// Leaves hold at most this many points.
const LEAF: usize = 8;

#[derive(Debug)]
enum Node {
    Leaf {
        start: usize,
        end: usize,
    },
    Split {
        axis: usize,
        value: f64,
        left: usize,
        right: usize,
    },
}

/// A balanced k-d tree (median splits on the widest axis).
#[derive(Debug)]
pub(crate) struct KdTree {
    points: Vec<DVec3>,
    nodes: Vec<Node>,
}

impl KdTree {
    pub(crate) fn new(mut points: Vec<DVec3>) -> KdTree {
        let mut nodes = Vec::new();
        let n = points.len();
        build(&mut points, 0, n, &mut nodes);
        KdTree { points, nodes }
    }

    /// Squared distance to the nearest point; `f64::INFINITY` for an empty tree.
    pub(crate) fn nearest_sq(&self, q: DVec3) -> f64 {
        let mut best = f64::INFINITY;
        if self.nodes.is_empty() {
            return best;
        }
        let mut stack: Vec<(usize, f64)> = vec![(0, 0.0)];
        while let Some((node, bound)) = stack.pop() {
            if bound >= best {
                continue;
            }
            match self.nodes[node] {
                Node::Leaf { start, end } => {
                    for p in &self.points[start..end] {
                        best = best.min(p.distance_squared(q));
                    }
                }
                Node::Split {
                    axis,
                    value,
                    left,
                    right,
                } => {
                    let d = q[axis] - value;
                    let (near, far) = if d < 0.0 {
                        (left, right)
                    } else {
                        (right, left)
                    };
                    // Far side first on the stack so the near side is searched first.
                    stack.push((far, bound.max(d * d)));
                    stack.push((near, bound));
                }
            }
        }
        best
    }
}

fn build(points: &mut [DVec3], start: usize, end: usize, nodes: &mut Vec<Node>) -> usize {
    let id = nodes.len();
    if end - start <= LEAF {
        nodes.push(Node::Leaf { start, end });
        return id;
    }
    let slice = &mut points[start..end];
    let (lo, hi) = slice
        .iter()
        .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(l, h), &p| {
            (l.min(p), h.max(p))
        });
    let ext = hi - lo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = slice.len() / 2;
    slice.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
    let value = slice[mid][axis];
    nodes.push(Node::Leaf { start, end });
    // Points left of `mid` are <= value, right are >= value: queries descend by `< value`,
    // and the bound (q - value)^2 is valid for both sides.
    let left = build(points, start, start + mid, nodes);
    let right = build(points, start + mid, end, nodes);
    nodes[id] = Node::Split {
        axis,
        value,
        left,
        right,
    };
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force_with_duplicates() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..500 {
            // Flat in z, many equal x: the cases that break naive trees.
            pts.push(DVec3::new((r() * 4.0).floor(), r(), 0.0));
        }
        let tree = KdTree::new(pts.clone());
        for _ in 0..200 {
            let q = DVec3::new(r() * 4.0, r(), r() - 0.5);
            let brute = pts
                .iter()
                .map(|p| p.distance_squared(q))
                .fold(f64::INFINITY, f64::min);
            assert_eq!(tree.nearest_sq(q), brute);
        }
        assert_eq!(KdTree::new(vec![]).nearest_sq(DVec3::ZERO), f64::INFINITY);
    }
}
