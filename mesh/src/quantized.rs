//! The quantized mesh on MeshAnything V2's 128-bin grid: quantization, clean-up and ordering.

use glam::Vec3;

use crate::{Mesh, MeshError};

/// A cleaned mesh on the 128-bin grid, in MeshAnything V2's canonical order.
///
/// Invariants (established by every constructor):
/// - vertices are distinct, each referenced by a face, sorted ascending by z, then y, then x
///   (coordinates are stored as `[x, y, z]` bins in `0..128`);
/// - each face's indices are sorted ascending (winding is discarded), faces are sorted
///   lexicographically and distinct;
/// - no face is degenerate on the integer grid (no repeated vertex, no three collinear ones).
///
/// A distinct type from [`Mesh`], so grid and float coordinates cannot be mixed up.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct QuantizedMesh {
    vertices: Vec<[u8; 3]>,
    faces: Vec<[u32; 3]>,
}

impl QuantizedMesh {
    /// Number of bins per axis.
    pub const BINS: u32 = 128;

    /// Normalises (see [`Mesh::normalized`]), quantizes, cleans and sorts a float mesh.
    pub fn from_mesh(mesh: &Mesh) -> QuantizedMesh {
        QuantizedMesh::from_normalized(&mesh.normalized())
    }

    /// Quantizes a mesh that is already in `[-0.5, 0.5]^3`, without renormalising it, then
    /// cleans and sorts it. Coordinates outside the cube are clamped to the border bins.
    pub fn from_normalized(mesh: &Mesh) -> QuantizedMesh {
        let vertices = mesh.vertices().iter().map(|&v| quantize(v)).collect();
        // Mesh guarantees indices in range, so cleaning cannot fail.
        clean(vertices, mesh.faces())
    }

    /// Cleans and sorts a mesh given directly on the grid. Fails when a face index is out of
    /// range or a coordinate is outside `0..128`.
    pub fn from_grid(
        vertices: Vec<[u8; 3]>,
        faces: Vec<[u32; 3]>,
    ) -> Result<QuantizedMesh, MeshError> {
        if u32::try_from(vertices.len()).is_err() {
            return Err(MeshError::TooManyVertices {
                vertex_count: vertices.len(),
            });
        }
        if let Some(vertex) = vertices
            .iter()
            .position(|v| v.iter().any(|&c| u32::from(c) >= Self::BINS))
        {
            return Err(MeshError::GridOutOfRange { vertex });
        }
        for (face, f) in faces.iter().enumerate() {
            if let Some(&index) = f.iter().find(|&&i| i as usize >= vertices.len()) {
                return Err(MeshError::FaceIndexOutOfRange {
                    face,
                    index,
                    vertex_count: vertices.len(),
                });
            }
        }
        Ok(clean(vertices, &faces))
    }

    /// The mesh with no vertex and no face.
    pub fn empty() -> QuantizedMesh {
        QuantizedMesh::default()
    }

    /// The vertices as `[x, y, z]` bins, sorted by z, then y, then x.
    pub fn vertices(&self) -> &[[u8; 3]] {
        &self.vertices
    }

    /// The faces: each sorted ascending, all sorted lexicographically.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// True when the mesh has no face (and therefore no vertex).
    pub fn is_empty(&self) -> bool {
        self.faces.is_empty()
    }

    /// The float mesh with every vertex dequantized (`q / 128 - 0.5`).
    pub fn to_mesh(&self) -> Mesh {
        Mesh::from_parts_unchecked(
            self.vertices.iter().map(|&q| dequantize(q)).collect(),
            self.faces.clone(),
        )
    }

    /// The dequantized position of vertex `i`; `Vec3::ZERO` when `i` is out of range.
    pub fn vertex_position(&self, i: u32) -> Vec3 {
        self.vertices
            .get(i as usize)
            .map_or(Vec3::ZERO, |&q| dequantize(q))
    }

    /// The faces whose entry in `keep` is true (missing entries count as false), on the same
    /// grid, cleaned and sorted (vertices no face uses any more are dropped).
    pub fn select_faces(&self, keep: &[bool]) -> QuantizedMesh {
        let faces: Vec<[u32; 3]> = self
            .faces
            .iter()
            .zip(keep)
            .filter(|(_, &k)| k)
            .map(|(&f, _)| f)
            .collect();
        clean(self.vertices.clone(), &faces)
    }

    /// Consumes the mesh into its vertices and faces.
    pub fn into_parts(self) -> (Vec<[u8; 3]>, Vec<[u32; 3]>) {
        (self.vertices, self.faces)
    }
}

/// Quantizes one normalised coordinate triple: `clip(round((v + 0.5) * 128 - 0.5), 0, 127)`,
/// with round-half-to-even as torch and numpy round.
pub fn quantize(v: Vec3) -> [u8; 3] {
    let bins = QuantizedMesh::BINS as f32;
    v.to_array().map(|c| {
        let q = ((c + 0.5) * bins - 0.5).round_ties_even();
        // Clamp in float first: the cast of NaN would give 0, of huge values saturates, both
        // in range, but the explicit clamp states the rule.
        q.clamp(0.0, bins - 1.0) as u8
    })
}

/// Dequantizes one grid vertex: `q / 128 - 0.5` per axis.
pub fn dequantize(q: [u8; 3]) -> Vec3 {
    let bins = QuantizedMesh::BINS as f32;
    Vec3::from_array(q.map(|c| f32::from(c) / bins - 0.5))
}

/// The z-y-x sort key of a grid vertex.
fn zyx(v: [u8; 3]) -> [u8; 3] {
    [v[2], v[1], v[0]]
}

/// True when the triangle has a repeated vertex or three collinear vertices on the grid.
fn degenerate(a: [u8; 3], b: [u8; 3], c: [u8; 3]) -> bool {
    if a == b || b == c || a == c {
        return true;
    }
    let d = |p: [u8; 3], q: [u8; 3]| -> [i32; 3] {
        [0, 1, 2].map(|k| i32::from(q[k]) - i32::from(p[k]))
    };
    let (u, w) = (d(a, b), d(a, c));
    let cross = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    cross == [0, 0, 0]
}

/// Merges equal vertices, drops degenerate and duplicate faces and unreferenced vertices, and
/// sorts. `faces` must index into `vertices` (checked by every caller).
pub(crate) fn clean(vertices: Vec<[u8; 3]>, faces: &[[u32; 3]]) -> QuantizedMesh {
    // Work on vertex values: merging equal vertices is then implicit.
    let tris: Vec<[[u8; 3]; 3]> = faces
        .iter()
        .filter_map(|f| {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            (!degenerate(a, b, c)).then_some([a, b, c])
        })
        .collect();
    let mut keys: Vec<[u8; 3]> = tris.iter().flatten().map(|&v| zyx(v)).collect();
    keys.sort_unstable();
    keys.dedup();
    let index_of = |v: [u8; 3]| -> u32 {
        // Every corner's key is in `keys` by construction; the vertex count fits u32 because
        // it is at most the (checked) input vertex count.
        keys.binary_search(&zyx(v)).unwrap_or_default() as u32
    };
    let mut out_faces: Vec<[u32; 3]> = tris
        .iter()
        .map(|t| {
            let mut f = t.map(index_of);
            f.sort_unstable();
            f
        })
        .collect();
    out_faces.sort_unstable();
    out_faces.dedup();
    QuantizedMesh {
        vertices: keys.into_iter().map(zyx).collect(),
        faces: out_faces,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantize_matches_reference_formula() {
        assert_eq!(quantize(Vec3::splat(-0.5)), [0, 0, 0]);
        assert_eq!(quantize(Vec3::splat(0.5)), [127, 127, 127]);
        // (0 + 0.5) * 128 - 0.5 = 63.5 rounds half to even: 64.
        assert_eq!(quantize(Vec3::ZERO), [64, 64, 64]);
        assert_eq!(quantize(Vec3::splat(2.0)), [127, 127, 127]);
        assert_eq!(
            dequantize([0, 64, 127]),
            Vec3::new(-0.5, 0.0, 127.0 / 128.0 - 0.5)
        );
    }

    #[test]
    fn clean_merges_drops_and_sorts() {
        let v = vec![
            [0, 0, 1], // 0
            [1, 0, 1], // 1
            [0, 1, 1], // 2
            [0, 0, 1], // 3 duplicate of 0
            [9, 9, 9], // 4 unreferenced
            [2, 0, 1], // 5 collinear with 0,1
            [0, 0, 0], // 6
        ];
        let f = vec![[0, 1, 2], [3, 2, 1], [0, 1, 5], [0, 0, 2], [6, 1, 2]];
        let q = QuantizedMesh::from_grid(v, f).unwrap();
        // Sorted by z then y then x.
        assert_eq!(q.vertices(), &[[0, 0, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]]);
        assert_eq!(q.faces(), &[[0, 2, 3], [1, 2, 3]]);
    }

    #[test]
    fn from_grid_rejects_bad_input() {
        assert!(matches!(
            QuantizedMesh::from_grid(vec![[0, 0, 0]], vec![[0, 0, 1]]),
            Err(MeshError::FaceIndexOutOfRange {
                face: 0,
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            QuantizedMesh::from_grid(vec![[200, 0, 0]], vec![]),
            Err(MeshError::GridOutOfRange { vertex: 0 })
        ));
    }

    #[test]
    fn select_faces_drops_unused_vertices() {
        let q = QuantizedMesh::from_grid(
            vec![[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 5]],
            vec![[0, 1, 2], [0, 1, 3]],
        )
        .unwrap();
        let s = q.select_faces(&[true, false]);
        assert_eq!(s.faces().len(), 1);
        assert_eq!(s.vertices().len(), 3);
        assert!(q.select_faces(&[]).is_empty());
    }
}
