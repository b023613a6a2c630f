//! Mesh operations the editing loop needs: crop by a volume, merge on the grid, re-orientation.

use std::collections::HashMap;

use glam::{DVec3, Vec3};

use crate::quantized::clean;
use crate::{Mesh, QuantizedMesh};

/// Per face of `mesh`, whether it lies in the volume: a triangle is inside when ANY of its
/// vertices is (`inside` is called once per vertex, on dequantized positions).
pub fn crop_mask(mesh: &QuantizedMesh, inside: impl Fn(Vec3) -> bool) -> Vec<bool> {
    let vertex_inside: Vec<bool> = (0..mesh.vertices().len() as u32)
        .map(|i| inside(mesh.vertex_position(i)))
        .collect();
    mesh.faces()
        .iter()
        .map(|f| f.iter().any(|&i| vertex_inside[i as usize]))
        .collect()
}

/// Merges a kept mesh with added faces on the same grid: vertices with equal bins are welded,
/// duplicate and degenerate faces dropped, and the result sorted canonically.
pub fn merge(kept: &QuantizedMesh, added: &QuantizedMesh) -> QuantizedMesh {
    let offset = kept.vertices().len() as u32;
    let mut vertices = kept.vertices().to_vec();
    vertices.extend_from_slice(added.vertices());
    let mut faces = kept.faces().to_vec();
    faces.extend(added.faces().iter().map(|f| f.map(|i| i + offset)));
    clean(vertices, &faces)
}

/// Gives every edge-connected component a consistent winding, and turns it outward where that
/// is decidable.
///
/// Winding: faces are visited breadth-first across shared edges, each neighbour flipped if
/// needed so the shared edge runs in opposite directions in the two faces. Across a
/// non-manifold edge (more than two faces) the first orientation reached wins; a non-orientable
/// component (a Moebius strip) keeps the first orientation reached for each face.
///
/// Outward: the component's signed volume with respect to its centroid is computed; when it is
/// negative the whole component is flipped. When it is zero up to rounding (a flat or symmetric
/// open patch) the direction is not decidable and the seed face's winding is kept.
pub fn orient_faces(mesh: &Mesh) -> Mesh {
    let faces = mesh.faces();
    let mut edge_faces: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (fi, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a != b {
                edge_faces.entry((a.min(b), a.max(b))).or_default().push(fi);
            }
        }
    }
    let mut out: Vec<[u32; 3]> = faces.to_vec();
    let mut done = vec![false; faces.len()];
    let mut queue = std::collections::VecDeque::new();
    for seed in 0..faces.len() {
        if done[seed] {
            continue;
        }
        done[seed] = true;
        queue.push_back(seed);
        let mut component = vec![seed];
        while let Some(fi) = queue.pop_front() {
            let f = out[fi];
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                let Some(neigh) = edge_faces.get(&(a.min(b), a.max(b))) else {
                    continue;
                };
                for &g in neigh {
                    if done[g] {
                        continue;
                    }
                    // Consistent when g traverses the edge as b -> a.
                    if has_directed_edge(out[g], a, b) {
                        out[g].swap(1, 2);
                    }
                    done[g] = true;
                    component.push(g);
                    queue.push_back(g);
                }
            }
        }
        if signed_volume(mesh.vertices(), &out, &component) < 0.0 {
            for &fi in &component {
                out[fi].swap(1, 2);
            }
        }
    }
    Mesh::from_parts_unchecked(mesh.vertices().to_vec(), out)
}

fn has_directed_edge(f: [u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| f[k] == a && f[(k + 1) % 3] == b)
}

/// Six times the signed volume of the component's faces, relative to its centroid; values
/// within rounding noise of zero are returned as zero.
fn signed_volume(vertices: &[Vec3], faces: &[[u32; 3]], component: &[usize]) -> f64 {
    let corners = component.len() as f64 * 3.0;
    let centroid = component
        .iter()
        .flat_map(|&fi| faces[fi])
        .fold(DVec3::ZERO, |s, i| s + vertices[i as usize].as_dvec3())
        / corners;
    let mut volume = 0.0;
    let mut scale = 0.0;
    for &fi in component {
        let [a, b, c] = faces[fi].map(|i| vertices[i as usize].as_dvec3() - centroid);
        volume += a.dot(b.cross(c));
        scale += a.length() * b.length() * c.length();
    }
    if volume.abs() <= 1e-9 * scale {
        0.0
    } else {
        volume
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra(flip_some: bool) -> Mesh {
        let v = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        // Outward winding.
        let mut f = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        if flip_some {
            f[1].swap(1, 2);
            f[3].swap(1, 2);
        }
        Mesh::new(v, f).unwrap()
    }

    #[test]
    fn orient_restores_outward_tetrahedron() {
        let want = tetra(false);
        let got = orient_faces(&tetra(true));
        assert!(signed_volume(got.vertices(), got.faces(), &[0, 1, 2, 3]) > 0.0);
        for (g, w) in got.faces().iter().zip(want.faces()) {
            let rotations = [*w, [w[1], w[2], w[0]], [w[2], w[0], w[1]]];
            assert!(rotations.contains(g), "{g:?} vs {w:?}");
        }
        // Fully inverted input is turned outward too.
        let inverted = Mesh::new(
            want.vertices().to_vec(),
            want.faces().iter().map(|f| [f[0], f[2], f[1]]).collect(),
        )
        .unwrap();
        assert_eq!(orient_faces(&inverted).faces(), orient_faces(&want).faces());
    }

    #[test]
    fn crop_and_merge() {
        let q = QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [10, 0, 0],
                [0, 10, 0],
                [100, 100, 100],
                [110, 100, 100],
                [100, 110, 100],
            ],
            vec![[0, 1, 2], [3, 4, 5]],
        )
        .unwrap();
        let mask = crop_mask(&q, |p| p.x > 0.0);
        assert_eq!(mask, vec![false, true]);
        let kept = q.select_faces(&mask.iter().map(|m| !m).collect::<Vec<_>>());
        let added = q.select_faces(&mask);
        assert_eq!(merge(&kept, &added), q);
        assert_eq!(merge(&q, &q), q);
    }
}
