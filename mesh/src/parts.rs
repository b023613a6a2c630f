//! A mesh's parts and the edges a face removal opens.
//!
//! A *part* is a set of faces joined through edges that exactly two faces use: the edges inside
//! one surface. Where separate surfaces meet on the grid they share vertices (a backrest
//! standing on a seat's back corners) or an edge that four faces use (the backrest's bottom
//! edge lying on the seat's back edge), and neither joins them: to an artist the backrest and
//! the seat are two things, whatever the grid merged. Faces joined through a two-face edge are
//! one surface, which an edit can still cut (the deletion rule decides face by face there).

use std::collections::HashMap;

use petgraph::unionfind::UnionFind;

/// An undirected edge as its two vertex indices, smaller first.
pub type Edge = (u32, u32);

/// The three edges of a face (a degenerate edge, `a == b`, is skipped).
fn face_edges(f: &[u32; 3]) -> impl Iterator<Item = Edge> + '_ {
    (0..3).filter_map(move |k| {
        let (a, b) = (f[k], f[(k + 1) % 3]);
        (a != b).then_some((a.min(b), a.max(b)))
    })
}

/// How many faces use each edge.
fn edge_use<'a>(faces: impl Iterator<Item = &'a [u32; 3]>) -> HashMap<Edge, u32> {
    let mut uses: HashMap<Edge, u32> = HashMap::new();
    for f in faces {
        for e in face_edges(f) {
            *uses.entry(e).or_default() += 1;
        }
    }
    uses
}

/// The parts of a mesh: which part each face is in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Parts {
    /// Per face, its part: `0..count`, numbered in the order of each part's first face.
    pub face_part: Vec<u32>,
    /// Number of parts.
    pub count: usize,
}

impl Parts {
    /// Faces joined through edges that exactly two faces use (see the module docs).
    pub fn of_faces(faces: &[[u32; 3]]) -> Parts {
        let mut sets = UnionFind::<usize>::new(faces.len());
        let mut users: HashMap<Edge, Vec<usize>> = HashMap::new();
        for (fi, f) in faces.iter().enumerate() {
            for e in face_edges(f) {
                users.entry(e).or_default().push(fi);
            }
        }
        for u in users.values() {
            if let [a, b] = u[..] {
                sets.union(a, b);
            }
        }
        let mut number: HashMap<usize, u32> = HashMap::new();
        let face_part = (0..faces.len())
            .map(|fi| {
                let next = number.len() as u32;
                *number.entry(sets.find(fi)).or_insert(next)
            })
            .collect();
        Parts {
            face_part,
            count: number.len(),
        }
    }

    /// The faces of each part, in face order.
    pub fn faces_by_part(&self) -> Vec<Vec<usize>> {
        let mut out = vec![Vec::new(); self.count];
        for (fi, &p) in self.face_part.iter().enumerate() {
            out[p as usize].push(fi);
        }
        out
    }
}

/// The edges a removal opens: edges of the faces that remain which more than one face of the
/// whole mesh used and exactly one remaining face uses (new boundary). `removed` holds one
/// flag per face of `faces`. Removing a whole part that only touched the rest at vertices opens
/// none; cutting through a surface opens the cut.
pub fn opened_edges(faces: &[[u32; 3]], removed: &[bool]) -> Vec<Edge> {
    let before = edge_use(faces.iter());
    let after = edge_use(
        faces
            .iter()
            .zip(removed.iter().chain(std::iter::repeat(&false)))
            .filter(|(_, &r)| !r)
            .map(|(f, _)| f),
    );
    let mut out: Vec<Edge> = after
        .iter()
        .filter(|(e, &n)| n == 1 && before.get(*e).is_some_and(|&b| b > 1))
        .map(|(&e, _)| e)
        .collect();
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quad (two faces sharing edge 1-2), a triangle touching it at vertex 3 only, and a
    /// triangle sharing no vertex.
    fn faces() -> Vec<[u32; 3]> {
        vec![[0, 1, 2], [1, 3, 2], [3, 4, 5], [6, 7, 8]]
    }

    #[test]
    fn parts_join_shared_edges_and_keep_vertex_contacts_apart() {
        let p = Parts::of_faces(&faces());
        assert_eq!(p.count, 3);
        assert_eq!(p.face_part, vec![0, 0, 1, 2]);
        assert_eq!(p.faces_by_part(), vec![vec![0, 1], vec![2], vec![3]]);
        assert_eq!(Parts::of_faces(&[]).count, 0);
    }

    #[test]
    fn an_edge_of_four_faces_joins_nothing() {
        // Two fans of three faces, each using the edge 0-1 twice (as a box's two sides meet
        // there) and joined otherwise through two-face edges; the four uses of 0-1 join
        // nothing, so they are two surfaces.
        let f = vec![
            [0, 1, 2],
            [1, 0, 3],
            [0, 2, 3],
            [0, 1, 4],
            [1, 0, 5],
            [0, 4, 5],
        ];
        let p = Parts::of_faces(&f);
        assert_eq!(p.face_part, vec![0, 0, 0, 1, 1, 1]);
        // Three faces on one edge: none joins through it.
        assert_eq!(Parts::of_faces(&[[0, 1, 2], [0, 1, 3], [0, 1, 4]]).count, 3);
    }

    #[test]
    fn opened_edges_count_only_new_boundary_of_remaining_faces() {
        let f = faces();
        // Removing the part touching at a vertex opens nothing.
        assert!(opened_edges(&f, &[false, false, true, false]).is_empty());
        // Cutting the quad opens its shared edge.
        assert_eq!(opened_edges(&f, &[true, false, false, false]), vec![(1, 2)]);
        // Removing everything leaves no face to open.
        assert!(opened_edges(&f, &[true; 4]).is_empty());
        assert!(opened_edges(&f, &[false; 4]).is_empty());
    }
}
