//! Building the result mesh in the client's frame: the client's remaining faces exactly as
//! given (positions, order, winding), then the generated faces, welded onto kept vertices
//! that share their grid bin and wound consistently with their kept neighbours.

use std::collections::{HashMap, HashSet};

use meshpad_mesh::{ops, Mesh, QuantizedMesh, Vec3};

use crate::frame::Frame;

/// The assembled mesh and how it relates to the input.
#[derive(Debug, Clone, PartialEq)]
pub struct Assembled {
    /// Kept faces first (the input's order), added faces after.
    pub mesh: Mesh,
    /// Faces of the input that are in `mesh` (its first `kept_faces` faces).
    pub kept_faces: usize,
    /// Faces generated (the last ones of `mesh`).
    pub added_faces: usize,
    /// For each input vertex, its index in `mesh` (`None`: every face using it was removed).
    pub vertex_map: Vec<Option<u32>>,
}

fn sorted(f: [u32; 3]) -> [u32; 3] {
    let mut f = f;
    f.sort_unstable();
    f
}

fn sorted_bins(f: [[u8; 3]; 3]) -> [[u8; 3]; 3] {
    let mut f = f;
    f.sort_unstable();
    f
}

/// Removes the faces flagged in `removed` from `input`, then appends `added` (a grid mesh in
/// `frame`).
///
/// A vertex is dropped only when faces used it and all of them were removed; vertices keep
/// their relative order and exact positions. An added vertex on the grid bin of a kept vertex
/// becomes that vertex (the first such in input order); an added face that repeats a kept
/// face on the grid is dropped.
pub fn assemble(
    input: &Mesh,
    removed: &[bool],
    added: Option<&QuantizedMesh>,
    frame: Frame,
) -> Assembled {
    let nv = input.vertices().len();
    let mut used = vec![false; nv];
    let mut used_by_kept = vec![false; nv];
    for (fi, f) in input.faces().iter().enumerate() {
        let keep = !removed.get(fi).copied().unwrap_or(false);
        for &v in f {
            used[v as usize] = true;
            used_by_kept[v as usize] |= keep;
        }
    }
    let mut vertices: Vec<Vec3> = Vec::with_capacity(nv);
    let mut vertex_map = vec![None; nv];
    for (v, &p) in input.vertices().iter().enumerate() {
        if !used[v] || used_by_kept[v] {
            vertex_map[v] = Some(vertices.len() as u32);
            vertices.push(p);
        }
    }
    let mut faces: Vec<[u32; 3]> = input
        .faces()
        .iter()
        .enumerate()
        .filter(|(fi, _)| !removed.get(*fi).copied().unwrap_or(false))
        // Every vertex of a kept face is kept, so the map has it.
        .map(|(_, f)| f.map(|v| vertex_map[v as usize].unwrap_or(0)))
        .collect();
    let kept_faces = faces.len();

    let mut added_faces = 0;
    if let Some(added) = added.filter(|a| !a.is_empty()) {
        // Bins of the kept vertices that kept faces use, first vertex of a bin wins.
        let mut weld: HashMap<[u8; 3], u32> = HashMap::new();
        let mut bin_of_out: HashMap<u32, [u8; 3]> = HashMap::new();
        for f in &faces {
            for &v in f {
                let bin = frame.bin(vertices[v as usize]);
                bin_of_out.insert(v, bin);
            }
        }
        let mut kept_sorted: Vec<u32> = bin_of_out.keys().copied().collect();
        kept_sorted.sort_unstable();
        for v in kept_sorted {
            weld.entry(bin_of_out[&v]).or_insert(v);
        }
        let kept_face_bins: HashSet<[[u8; 3]; 3]> = faces
            .iter()
            .map(|f| sorted_bins(f.map(|v| bin_of_out[&v])))
            .collect();
        let index: Vec<u32> = added
            .vertices()
            .iter()
            .map(|&bin| {
                *weld.entry(bin).or_insert_with(|| {
                    vertices.push(frame.bin_position(bin));
                    (vertices.len() - 1) as u32
                })
            })
            .collect();
        let mut new_faces: Vec<[u32; 3]> = Vec::new();
        let mut seen = HashSet::new();
        for f in added.faces() {
            let bins = sorted_bins(f.map(|v| added.vertices()[v as usize]));
            let mapped = f.map(|v| index[v as usize]);
            if kept_face_bins.contains(&bins) || !seen.insert(sorted(mapped)) {
                continue;
            }
            new_faces.push(mapped);
        }
        orient_added(&vertices, &faces, &mut new_faces);
        added_faces = new_faces.len();
        faces.extend(new_faces);
    }
    // Positions are the input's (finite) or bin centres mapped by a finite frame, and every
    // index points into `vertices`.
    let mesh = Mesh::new(vertices, faces).unwrap_or_else(|_| input.clone());
    Assembled {
        mesh,
        kept_faces,
        added_faces,
        vertex_map,
    }
}

/// Winds the generated faces: each edge-connected component consistently (outward where
/// decidable, [`ops::orient_faces`]), then flipped as a whole when most of the edges it shares
/// with kept faces run the same way as theirs (two consistently wound neighbours traverse a
/// shared edge in opposite directions).
fn orient_added(vertices: &[Vec3], kept: &[[u32; 3]], added: &mut [[u32; 3]]) {
    if added.is_empty() {
        return;
    }
    let Ok(part) = Mesh::new(vertices.to_vec(), added.to_vec()) else {
        return;
    };
    let oriented = ops::orient_faces(&part);
    added.copy_from_slice(oriented.faces());
    let kept_edges: HashSet<(u32, u32)> = kept
        .iter()
        .flat_map(|f| (0..3).map(move |k| (f[k], f[(k + 1) % 3])))
        .collect();
    // Components of the added faces across shared edges (union-find).
    let mut parent: Vec<usize> = (0..added.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let mut edge_face: HashMap<(u32, u32), usize> = HashMap::new();
    for (fi, f) in added.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if let Some(&other) = edge_face.get(&(a.min(b), a.max(b))) {
                let (ra, rb) = (find(&mut parent, fi), find(&mut parent, other));
                parent[ra] = rb;
            } else {
                edge_face.insert((a.min(b), a.max(b)), fi);
            }
        }
    }
    let mut votes: HashMap<usize, i64> = HashMap::new();
    for (fi, f) in added.iter().enumerate() {
        let root = find(&mut parent, fi);
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if kept_edges.contains(&(b, a)) {
                *votes.entry(root).or_default() += 1;
            } else if kept_edges.contains(&(a, b)) {
                *votes.entry(root).or_default() -= 1;
            }
        }
    }
    for (fi, face) in added.iter_mut().enumerate() {
        let root = find(&mut parent, fi);
        if votes.get(&root).copied().unwrap_or(0) < 0 {
            face.swap(1, 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_mesh::QuantizedMesh;

    fn quad() -> Mesh {
        // Two triangles far from the unit cube, counter-clockwise seen from +z.
        Mesh::new(
            vec![
                Vec3::new(100.0, 0.0, 0.0),
                Vec3::new(107.0, 0.0, 0.0),
                Vec3::new(107.0, 7.0, 0.0),
                Vec3::new(100.0, 7.0, 0.0),
                Vec3::new(55.0, 55.0, 55.0), // unreferenced: stays
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn removal_keeps_order_positions_and_winding() {
        let m = quad();
        let a = assemble(&m, &[true, false], None, Frame::of(&m));
        assert_eq!(a.kept_faces, 1);
        // Vertex 1 was only used by the removed face.
        assert_eq!(a.vertex_map, vec![Some(0), None, Some(1), Some(2), Some(3)]);
        assert_eq!(a.mesh.faces(), &[[0, 1, 2]]);
        assert_eq!(a.mesh.vertices()[1], m.vertices()[2]);
        assert_eq!(a.mesh.vertices()[3], m.vertices()[4]);
    }

    #[test]
    fn added_faces_weld_onto_kept_bins_and_follow_kept_winding() {
        let m = quad();
        let frame = Frame::of(&m);
        // Remove the second triangle and "generate" it again on the grid (plus a duplicate
        // of the kept one, which must be dropped).
        let keep = assemble(&m, &[false, true], None, frame);
        let bins: Vec<[u8; 3]> = m.vertices()[..4].iter().map(|&v| frame.bin(v)).collect();
        let added = QuantizedMesh::from_grid(bins, vec![[0, 2, 3], [0, 1, 2]]).unwrap();
        let a = assemble(&m, &[false, true], Some(&added), frame);
        assert_eq!(a.kept_faces, 1);
        assert_eq!(a.added_faces, 1);
        // Corners 0 and 2 weld onto kept vertices; input vertex 3 was dropped with the removed
        // face, so it comes back as a new vertex at its bin centre.
        assert_eq!(&a.mesh.faces()[..1], keep.mesh.faces());
        let f = a.mesh.faces()[1];
        // Shares edge 0-2 with the kept face [0, 1, 2] (which runs 2 -> 0), so it must run
        // 0 -> 2.
        let runs = |x: u32, y: u32| (0..3).any(|k| f[k] == x && f[(k + 1) % 3] == y);
        assert!(runs(0, 2), "{f:?}");
        assert_eq!(a.mesh.vertices().len(), 5);
    }
}
