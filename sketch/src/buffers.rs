//! What a renderer produces, and the trait both renderers implement.

use glam::Vec3;

use crate::{Camera, SketchError};

/// Largest accepted render or sketch size in pixels (per side).
pub const MAX_SIZE: u32 = 4096;

/// Per-pixel render outputs of one view, all `size * size`, row-major, `y` down.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderBuffers {
    size: u32,
    depth: Vec<f32>,
    normal: Vec<Vec3>,
    face_id: Vec<Option<u32>>,
}

impl RenderBuffers {
    /// Assembles buffers; every vector must hold `size * size` pixels.
    ///
    /// `depth` is the view depth (`f32::INFINITY` on background), `normal` the unit view-space
    /// normal of the visible face turned toward the camera (zero on background), `face_id` the
    /// index of the visible face.
    pub fn new(
        size: u32,
        depth: Vec<f32>,
        normal: Vec<Vec3>,
        face_id: Vec<Option<u32>>,
    ) -> Result<RenderBuffers, SketchError> {
        check_size(size)?;
        let n = size as usize * size as usize;
        for (what, len) in [
            ("depth buffer", depth.len()),
            ("normal buffer", normal.len()),
            ("face id buffer", face_id.len()),
        ] {
            if len != n {
                return Err(SketchError::SizeMismatch {
                    what,
                    expected: n,
                    actual: len,
                });
            }
        }
        Ok(RenderBuffers {
            size,
            depth,
            normal,
            face_id,
        })
    }

    /// Builds the buffers from a face-id image and per-face data (what both renderers
    /// produce internally): background where `face_id` is `None`.
    pub(crate) fn from_faces(
        size: u32,
        depth: Vec<f32>,
        face_id: Vec<Option<u32>>,
        face_normals: &[Vec3],
    ) -> RenderBuffers {
        let normal = face_id
            .iter()
            .map(|f| {
                f.and_then(|f| face_normals.get(f as usize).copied())
                    .unwrap_or(Vec3::ZERO)
            })
            .collect();
        RenderBuffers {
            size,
            depth,
            normal,
            face_id,
        }
    }

    /// Side length in pixels.
    pub fn size(&self) -> u32 {
        self.size
    }

    /// View depth per pixel, `f32::INFINITY` on background.
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// View-space unit normal per pixel (facing the camera), zero on background.
    pub fn normal(&self) -> &[Vec3] {
        &self.normal
    }

    /// Visible face per pixel, `None` on background.
    pub fn face_id(&self) -> &[Option<u32>] {
        &self.face_id
    }

    /// Number of pixels covered by the mesh.
    pub fn coverage(&self) -> usize {
        self.face_id.iter().filter(|f| f.is_some()).count()
    }
}

/// Renders the depth, normal and face-id buffers of a triangle mesh seen by a [`Camera`].
///
/// Faces are two-sided (winding is not trusted) and flat-shaded: the normal of a pixel is the
/// normal of its face, so creases show as normal discontinuities. Meshes are expected unit-cube
/// normalised; faces reaching nearer than [`crate::camera::NEAR`] are skipped.
pub trait Renderer {
    /// Renders a `size x size` view.
    fn render(
        &self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        camera: &Camera,
        size: u32,
    ) -> Result<RenderBuffers, SketchError>;

    /// Renders a [`meshpad_mesh::Mesh`] as given (normalise it first: [`Mesh::normalized`]).
    ///
    /// [`Mesh::normalized`]: meshpad_mesh::Mesh::normalized
    fn render_mesh(
        &self,
        mesh: &meshpad_mesh::Mesh,
        camera: &Camera,
        size: u32,
    ) -> Result<RenderBuffers, SketchError> {
        self.render(mesh.vertices(), mesh.faces(), camera, size)
    }
}

/// Checks a render or sketch size.
pub(crate) fn check_size(size: u32) -> Result<(), SketchError> {
    if size == 0 || size > MAX_SIZE {
        return Err(SketchError::InvalidSize {
            size,
            max: MAX_SIZE,
        });
    }
    Ok(())
}

/// Checks what both renderers rely on: finite vertices and in-range face indices.
pub(crate) fn check_mesh(vertices: &[Vec3], faces: &[[u32; 3]]) -> Result<(), SketchError> {
    if let Some(vertex) = vertices.iter().position(|v| !v.is_finite()) {
        return Err(SketchError::NonFiniteVertex { vertex });
    }
    for (face, f) in faces.iter().enumerate() {
        for &index in f {
            if index as usize >= vertices.len() {
                return Err(SketchError::FaceOutOfRange {
                    face,
                    index,
                    vertex_count: vertices.len(),
                });
            }
        }
    }
    Ok(())
}

/// View-space face normals, unit length and turned toward the camera (zero for degenerate
/// faces). `view` holds the view-space vertex positions; indices must be checked.
pub(crate) fn view_face_normals(view: &[Vec3], faces: &[[u32; 3]]) -> Vec<Vec3> {
    faces
        .iter()
        .map(|&[a, b, c]| {
            let (a, b, c) = (view[a as usize], view[b as usize], view[c as usize]);
            let n = (b - a).cross(c - a).normalize_or_zero();
            // The camera is at the view-space origin: flip normals that face away from it.
            let to_camera = -(a + b + c);
            if n.dot(to_camera) < 0.0 {
                -n
            } else {
                n
            }
        })
        .collect()
}
