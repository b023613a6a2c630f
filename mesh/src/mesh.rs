//! The validated float mesh and MeshAnything V2 normalisation.

use glam::{DVec3, Vec3};

use crate::MeshError;

/// A triangle mesh with float coordinates.
///
/// Invariants, checked by [`Mesh::new`]: every coordinate is finite and every face index is in
/// range. Faces may still be degenerate (files contain such faces); clean-up happens on the
/// quantized grid ([`crate::QuantizedMesh`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    vertices: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
}

impl Mesh {
    /// Builds a mesh, checking that coordinates are finite and face indices in range.
    pub fn new(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Result<Mesh, MeshError> {
        if u32::try_from(vertices.len()).is_err() {
            return Err(MeshError::TooManyVertices {
                vertex_count: vertices.len(),
            });
        }
        if let Some(vertex) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NonFiniteVertex { vertex });
        }
        check_faces(&faces, vertices.len())?;
        Ok(Mesh { vertices, faces })
    }

    /// Builds a mesh whose invariants the caller has already established.
    pub(crate) fn from_parts_unchecked(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Mesh {
        debug_assert!(vertices.iter().all(|v| v.is_finite()));
        debug_assert!(check_faces(&faces, vertices.len()).is_ok());
        Mesh { vertices, faces }
    }

    /// The vertex positions.
    pub fn vertices(&self) -> &[Vec3] {
        &self.vertices
    }

    /// The faces, as triples of vertex indices.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// True when the mesh has no face.
    pub fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// The axis-aligned bounding box `(min, max)` of the vertices, `None` without vertices.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), &v| (lo.min(v), hi.max(v))),
        )
    }

    /// The similarity [`Mesh::normalized`] applies, as `(centre, scale)`: a position `p`
    /// becomes `(p - centre) / scale`, computed in f64 (extents of large coordinates lose
    /// precision in f32). A mesh without vertices gets `(0, 1)`; one whose extent is zero (a
    /// single point) is only centred.
    pub fn normalization(&self) -> (DVec3, f64) {
        let Some((lo, hi)) = self.bounds() else {
            return (DVec3::ZERO, 1.0);
        };
        let (lo, hi) = (lo.as_dvec3(), hi.as_dvec3());
        let extent = (hi - lo).max_element();
        let scale = if extent > 0.0 && extent.is_finite() {
            extent
        } else {
            1.0
        };
        ((lo + hi) * 0.5, scale)
    }

    /// The mesh centred on its bounding-box centre and divided by its largest extent, as
    /// MeshAnything V2 does: it then fits in `[-0.5, 0.5]^3` with its longest side equal to 1
    /// (see [`Mesh::normalization`]).
    pub fn normalized(&self) -> Mesh {
        let (centre, scale) = self.normalization();
        let vertices = self
            .vertices
            .iter()
            .map(|v| {
                let n = ((v.as_dvec3() - centre) / scale).as_vec3();
                // Overflowing extents (e.g. +-f32::MAX) could still produce inf; clamp keeps
                // the invariant without changing any ordinary mesh.
                if n.is_finite() {
                    n
                } else {
                    Vec3::ZERO
                }
            })
            .collect();
        Mesh::from_parts_unchecked(vertices, self.faces.clone())
    }

    /// The same mesh with its faces replaced; indices are checked.
    pub fn with_faces(&self, faces: Vec<[u32; 3]>) -> Result<Mesh, MeshError> {
        check_faces(&faces, self.vertices.len())?;
        Ok(Mesh {
            vertices: self.vertices.clone(),
            faces,
        })
    }

    /// The total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|&f| {
                let [a, b, c] = self.triangle(f);
                triangle_area(a, b, c)
            })
            .sum()
    }

    /// The three corner positions of a face of this mesh.
    pub(crate) fn triangle(&self, f: [u32; 3]) -> [Vec3; 3] {
        f.map(|i| self.vertices[i as usize])
    }

    /// Consumes the mesh into its vertices and faces.
    pub fn into_parts(self) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        (self.vertices, self.faces)
    }
}

/// Area of a triangle, computed in f64.
pub(crate) fn triangle_area(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let (a, b, c) = (a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    0.5 * (b - a).cross(c - a).length()
}

fn check_faces(faces: &[[u32; 3]], vertex_count: usize) -> Result<(), MeshError> {
    for (face, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i as usize >= vertex_count) {
            return Err(MeshError::FaceIndexOutOfRange {
                face,
                index,
                vertex_count,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_non_finite_and_out_of_range() {
        let err = Mesh::new(vec![Vec3::ZERO, Vec3::NAN], vec![]).unwrap_err();
        assert_eq!(err, MeshError::NonFiniteVertex { vertex: 1 });
        let err = Mesh::new(vec![Vec3::ZERO; 3], vec![[0, 1, 2], [0, 1, 3]]).unwrap_err();
        assert_eq!(
            err,
            MeshError::FaceIndexOutOfRange {
                face: 1,
                index: 3,
                vertex_count: 3
            }
        );
    }

    #[test]
    fn normalized_fits_unit_cube_with_longest_side_one() {
        let m = Mesh::new(
            vec![
                Vec3::new(1.0, 2.0, 3.0),
                Vec3::new(5.0, 3.0, 3.5),
                Vec3::new(2.0, 2.5, 4.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        let n = m.normalized();
        let (lo, hi) = n.bounds().unwrap();
        assert!((hi.x - lo.x - 1.0).abs() < 1e-6);
        assert!((lo.x + 0.5).abs() < 1e-6 && (hi.x - 0.5).abs() < 1e-6);
        assert!(((lo.y + hi.y) * 0.5).abs() < 1e-6);
        assert!(((lo.z + hi.z) * 0.5).abs() < 1e-6);
    }

    #[test]
    fn normalizing_a_point_stays_finite() {
        let m = Mesh::new(vec![Vec3::splat(7.0); 3], vec![[0, 1, 2]]).unwrap();
        assert!(m.normalized().vertices().iter().all(|v| *v == Vec3::ZERO));
    }
}
