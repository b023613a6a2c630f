//! The paper's topology statistics (Table "mesh statistics"): faces, vertices, components,
//! non-manifold edges and self-intersections; and the cheap edge counts of a grid mesh
//! ([`edge_stats`]) that reranking reads per candidate.

use std::collections::HashMap;

use crate::metrics::intersect;
use crate::{Mesh, QuantizedMesh};

/// Topology statistics of a mesh.
///
/// Vertices with bit-identical positions are treated as one vertex throughout (file formats
/// such as STL or multi-object OBJ duplicate them), and only vertices used by a face count.
#[derive(Debug, Clone, PartialEq)]
pub struct TopologyStats {
    /// Number of faces.
    pub faces: usize,
    /// Number of distinct vertex positions used by faces.
    pub vertices: usize,
    /// Number of connected components (faces connected through shared vertices).
    pub components: usize,
    /// Percentage (0 to 100) of distinct edges shared by more than two faces; 0 without edges.
    pub non_manifold_edges_pct: f64,
    /// Number of self-intersecting face pairs. Zero-area faces are ignored; faces sharing no
    /// vertex count when they touch at all; faces sharing a vertex count when they meet
    /// anywhere else; faces sharing an edge count only when coplanar with overlapping
    /// interiors; faces on the same three vertices always count.
    pub self_intersections: usize,
}

/// Computes [`TopologyStats`]; candidate pairs for self-intersection come from a BVH, so the
/// cost is about `n log n` for ordinary meshes.
pub fn topology(mesh: &Mesh) -> TopologyStats {
    // Weld by position.
    let mut id_of: HashMap<[u32; 3], u32> = HashMap::new();
    let weld: Vec<u32> = mesh
        .vertices()
        .iter()
        .map(|v| {
            let key = v.to_array().map(|c| if c == 0.0 { 0 } else { c.to_bits() });
            let next = id_of.len() as u32;
            *id_of.entry(key).or_insert(next)
        })
        .collect();
    let faces: Vec<[u32; 3]> = mesh
        .faces()
        .iter()
        .map(|f| f.map(|i| weld[i as usize]))
        .collect();
    let n = id_of.len();
    let mut used = vec![false; n];
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for f in &faces {
        for k in 0..3 {
            used[f[k] as usize] = true;
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            parent[ra as usize] = rb;
            if a != b {
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    let components = (0..n as u32)
        .filter(|&v| used[v as usize] && find(&mut parent, v) == v)
        .count();
    let non_manifold = edges.values().filter(|&&c| c > 2).count();
    let non_manifold_edges_pct = if edges.is_empty() {
        0.0
    } else {
        100.0 * non_manifold as f64 / edges.len() as f64
    };
    let tris: Vec<_> = mesh
        .faces()
        .iter()
        .map(|&f| mesh.triangle(f).map(|v| v.as_dvec3()))
        .collect();
    TopologyStats {
        faces: faces.len(),
        vertices: used.iter().filter(|&&u| u).count(),
        components,
        non_manifold_edges_pct,
        self_intersections: intersect::count(&tris, &faces),
    }
}

/// How the faces of a grid mesh share their edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EdgeStats {
    /// Distinct edges.
    pub edges: usize,
    /// Edges used by exactly one face: the rim of a hole or of an open sheet.
    pub boundary_edges: usize,
    /// Edges shared by more than two faces.
    pub non_manifold_edges: usize,
}

impl EdgeStats {
    /// `boundary_edges / edges`: 0 for a closed surface, 1 for triangles touching at most
    /// at corners; 0 without edges.
    pub fn boundary_ratio(&self) -> f64 {
        if self.edges == 0 {
            0.0
        } else {
            self.boundary_edges as f64 / self.edges as f64
        }
    }
}

/// Counts the edges of `mesh` by how many faces use them. A [`QuantizedMesh`] has one vertex
/// per grid position, so edges are keyed by vertex index and no welding is needed; this is
/// linear in the faces, cheap enough to run on every candidate of a request.
pub fn edge_stats(mesh: &QuantizedMesh) -> EdgeStats {
    let mut uses: HashMap<(u32, u32), u32> = HashMap::with_capacity(mesh.faces().len() * 3 / 2);
    for f in mesh.faces() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a != b {
                *uses.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    EdgeStats {
        edges: uses.len(),
        boundary_edges: uses.values().filter(|&&c| c == 1).count(),
        non_manifold_edges: uses.values().filter(|&&c| c > 2).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;

    #[test]
    fn edge_stats_of_a_tetrahedron_a_fin_and_nothing() {
        let v = vec![[0, 0, 0], [9, 0, 0], [0, 9, 0], [0, 0, 9], [5, 5, 40]];
        let closed = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        let s = edge_stats(&QuantizedMesh::from_grid(v.clone(), closed.clone()).unwrap());
        assert_eq!((s.edges, s.boundary_edges, s.non_manifold_edges), (6, 0, 0));
        assert_eq!(s.boundary_ratio(), 0.0);
        // A fin on edge (0, 1): that edge has three faces, the fin's two others one each.
        let mut fin = closed;
        fin.push([0, 1, 4]);
        let s = edge_stats(&QuantizedMesh::from_grid(v, fin).unwrap());
        assert_eq!((s.edges, s.boundary_edges, s.non_manifold_edges), (8, 2, 1));
        assert!((s.boundary_ratio() - 0.25).abs() < 1e-12);
        assert_eq!(edge_stats(&QuantizedMesh::empty()), EdgeStats::default());
        assert_eq!(EdgeStats::default().boundary_ratio(), 0.0);
    }

    #[test]
    fn two_tetrahedra_and_a_fin() {
        let mut v = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        let mut f = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        // A disjoint second tetrahedron, with duplicated (unwelded) corners for one face.
        let off = Vec3::splat(5.0);
        v.extend(v.clone().iter().map(|&p| p + off));
        f.extend([[4, 6, 5], [4, 5, 7], [4, 7, 6], [5, 6, 7]]);
        v.extend([v[4], v[5]]);
        f[4] = [8, 6, 9];
        // A fin on edge (0, 1) makes it non-manifold.
        v.push(Vec3::new(0.5, -1.0, 0.0));
        f.push([0, 1, 10]);
        let s = topology(&Mesh::new(v, f).unwrap());
        assert_eq!(s.faces, 9);
        assert_eq!(s.vertices, 9);
        assert_eq!(s.components, 2);
        // 6 + 6 + 2 edges, one of them shared by three faces.
        assert!((s.non_manifold_edges_pct - 100.0 / 14.0).abs() < 1e-9);
        assert_eq!(s.self_intersections, 0);
    }
}
