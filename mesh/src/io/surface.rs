//! The surface that the glTF and OBJ writers carry: flat (per-face) normals for the low-poly
//! look and, on request, texture coordinates from a chart atlas (`uvunwrap`).
//!
//! A flat normal belongs to a face, so a vertex shared by faces of different normals is split:
//! every face corner becomes its own vertex, and corners with bit-identical position, normal
//! and texture coordinate are shared again. Positions are copied, never recomputed, so every
//! face keeps its corners' positions bit for bit.

use std::collections::HashMap;

use glam::{DVec3, Vec3};

use crate::{ExportError, Mesh};

/// A face's unit normal: the right-handed normal of its corners in order (glTF's
/// counter-clockwise front face), computed in f64 so it is unit length to f32 precision. A
/// degenerate face, which shows no area, gets +Y so that every normal written is a unit vector.
pub(crate) fn face_normal([a, b, c]: [Vec3; 3]) -> Vec3 {
    let (a, b, c) = (a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    (b - a)
        .cross(c - a)
        .try_normalize()
        .unwrap_or(DVec3::Y)
        .as_vec3()
        // -0.0 becomes 0.0, so coplanar faces' normals compare equal bit for bit.
        + Vec3::ZERO
}

/// Per-vertex attributes of the split mesh, and its triangles.
#[derive(Debug)]
pub(crate) struct Surface {
    pub(crate) positions: Vec<Vec3>,
    pub(crate) normals: Vec<Vec3>,
    /// Present when texture coordinates were asked for: `(0, 0)` is the top-left corner of the
    /// texture, `v` grows downwards (glTF's convention).
    pub(crate) uvs: Option<Vec<[f32; 2]>>,
    pub(crate) triangles: Vec<[u32; 3]>,
}

/// What identifies a split vertex: its position, normal and texture coordinate, bit for bit.
type Key = ([u32; 3], [u32; 3], [u32; 2]);

/// Splits `mesh` per face for flat normals, with a chart atlas's coordinates when `uv`.
pub(crate) fn surface(mesh: &Mesh, uv: bool) -> Result<Surface, ExportError> {
    let face_normals: Vec<Vec3> = mesh
        .faces()
        .iter()
        .map(|&f| face_normal(mesh.triangle(f)))
        .collect();
    let corner_uvs = if uv { Some(atlas(mesh)?) } else { None };
    let mut index: HashMap<Key, u32> = HashMap::new();
    let mut s = Surface {
        positions: Vec::new(),
        normals: Vec::new(),
        uvs: uv.then(Vec::new),
        triangles: Vec::with_capacity(mesh.faces().len()),
    };
    for (fi, f) in mesh.faces().iter().enumerate() {
        if u32::try_from(s.positions.len() + 3).is_err() {
            return Err(ExportError::TooLarge { format: "glTF" });
        }
        let n = face_normals[fi];
        let mut tri = [0u32; 3];
        for (k, &v) in f.iter().enumerate() {
            let p = mesh.vertices()[v as usize];
            let t = corner_uvs.as_ref().map_or([0.0; 2], |c| c[3 * fi + k]);
            let key = (
                p.to_array().map(f32::to_bits),
                n.to_array().map(f32::to_bits),
                t.map(f32::to_bits),
            );
            let push = |s: &mut Surface| {
                s.positions.push(p);
                s.normals.push(n);
                if let Some(uvs) = s.uvs.as_mut() {
                    uvs.push(t);
                }
                // Checked above: fewer than u32::MAX vertices.
                (s.positions.len() - 1) as u32
            };
            let shared = *index.entry(key).or_insert_with(|| push(&mut s));
            // A face whose corners coincide (zero area: some imported files have them) keeps
            // three distinct vertices, so the file holds no triangle with a repeated index.
            tri[k] = if tri[..k].contains(&shared) {
                push(&mut s)
            } else {
                shared
            };
        }
        s.triangles.push(tri);
    }
    Ok(s)
}

/// One texture coordinate per face corner (`3 * face + corner`), from a chart atlas of the
/// whole mesh on one page. Corners of degenerate faces, which no chart holds, get `(0, 0)`.
pub(crate) fn atlas(mesh: &Mesh) -> Result<Vec<[f32; 2]>, ExportError> {
    let positions: Vec<[f32; 3]> = mesh.vertices().iter().map(|v| v.to_array()).collect();
    let indices: Vec<u32> = mesh.faces().iter().flatten().copied().collect();
    let input = uvunwrap::MeshInput::new(&positions, &indices);
    let atlas = uvunwrap::generate(&[input], &uvunwrap::Options::default())
        .map_err(|source| ExportError::Uv { source })?;
    let out = atlas
        .meshes
        .first()
        .ok_or(ExportError::TooLarge { format: "UV atlas" })?;
    Ok(out
        .indices
        .iter()
        .map(|&i| {
            let v = &out.vertices[i as usize];
            if v.chart.is_some() {
                v.uv
            } else {
                [0.0, 0.0]
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two faces of a cube's corner: different normals, a shared edge.
    fn corner() -> Mesh {
        Mesh::new(
            vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(1.0, 0.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.0, 0.0, 1.0),
                Vec3::new(1.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 3, 1], [1, 4, 2]],
        )
        .unwrap()
    }

    #[test]
    fn split_per_face_keeps_positions_and_shares_coplanar_corners() {
        let m = corner();
        let s = surface(&m, false).unwrap();
        assert_eq!(s.triangles.len(), 3);
        // Faces 0 and 2 are coplanar (z = 0) and share the corners 1 and 2; face 1 has its own.
        assert_eq!(s.positions.len(), 7);
        for (f, t) in m.faces().iter().zip(&s.triangles) {
            for k in 0..3 {
                let (a, b) = (m.vertices()[f[k] as usize], s.positions[t[k] as usize]);
                assert_eq!(
                    a.to_array().map(f32::to_bits),
                    b.to_array().map(f32::to_bits)
                );
            }
        }
        assert_eq!(s.normals[s.triangles[0][0] as usize], Vec3::Z);
        assert_eq!(s.normals[s.triangles[1][0] as usize], Vec3::Y);
        assert!(s.uvs.is_none());
    }

    #[test]
    fn degenerate_faces_get_a_unit_normal_and_distinct_corners() {
        let p = Vec3::new(0.5, 0.5, 0.5);
        assert_eq!(face_normal([p, p, p]), Vec3::Y);
        let m = Mesh::new(vec![p, p, Vec3::ZERO], vec![[0, 1, 2], [1, 1, 2]]).unwrap();
        let s = surface(&m, false).unwrap();
        for t in &s.triangles {
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "{t:?}");
        }
        let n = face_normal([
            Vec3::ZERO,
            Vec3::new(1e-3, 0.0, 0.0),
            Vec3::new(0.0, 3.0, 0.0),
        ]);
        assert!((n.length() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn uvs_lie_in_the_page_and_keep_the_faces() {
        let m = corner();
        let s = surface(&m, true).unwrap();
        let uvs = s.uvs.as_ref().unwrap();
        assert_eq!(uvs.len(), s.positions.len());
        assert!(uvs.iter().flatten().all(|c| (0.0..=1.0).contains(c)));
        // Each face maps to a triangle of positive area in the atlas.
        for t in &s.triangles {
            let [a, b, c] = t.map(|i| uvs[i as usize]);
            let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            assert!(area.abs() > 0.0, "{t:?}");
        }
    }
}
