//! Sketches of meshes: the edge map (Canny on depth and normals) a mesh shows in a view, as
//! the data crate draws the training sketches, with the deterministic CPU renderer.

use meshpad_mesh::{Mesh, QuantizedMesh, Vec3};
use meshpad_sketch::{edge_map, Bitmap, Camera, CpuRenderer, Renderer};

use crate::error::PipelineError;

/// Dequantized vertex positions: the frame the data crate renders sketches in (the complete
/// mesh's unit cube), so an output rendered here lines up with its input sketch.
pub fn positions(mesh: &QuantizedMesh) -> Vec<Vec3> {
    (0..mesh.vertices().len() as u32)
        .map(|i| mesh.vertex_position(i))
        .collect()
}

/// The edge map of a grid mesh in the model frame seen by `camera`, `size x size`. An empty
/// mesh gives an empty bitmap.
pub fn grid_edge_sketch(
    mesh: &QuantizedMesh,
    camera: &Camera,
    size: u32,
) -> Result<Bitmap, PipelineError> {
    Ok(grid_render(mesh, camera, size)?.edges)
}

/// What a grid mesh shows in a view: its edge map and the pixels it covers.
#[derive(Debug, Clone, PartialEq)]
pub struct GridRender {
    /// The edge map, as [`grid_edge_sketch`] draws it.
    pub edges: Bitmap,
    /// Pixels some face covers.
    pub coverage: Bitmap,
}

/// Renders a grid mesh in the model frame seen by `camera`, `size x size`. An empty mesh gives
/// empty bitmaps.
pub fn grid_render(
    mesh: &QuantizedMesh,
    camera: &Camera,
    size: u32,
) -> Result<GridRender, PipelineError> {
    if mesh.is_empty() {
        return Ok(GridRender {
            edges: Bitmap::new(size, size),
            coverage: Bitmap::new(size, size),
        });
    }
    let buffers = CpuRenderer.render(&positions(mesh), mesh.faces(), camera, size)?;
    let mut coverage = Bitmap::new(size, size);
    for (p, f) in coverage.pixels_mut().iter_mut().zip(buffers.face_id()) {
        *p = f.is_some();
    }
    Ok(GridRender {
        edges: edge_map(&buffers),
        coverage,
    })
}

/// The sketch of a client mesh: its edge map after normalising it into the unit cube (its
/// own [`crate::Frame::of`]), the frame every edit of this mesh will read its sketches in.
pub fn mesh_sketch(mesh: &Mesh, camera: &Camera, size: u32) -> Result<Bitmap, PipelineError> {
    if mesh.is_empty() {
        return Ok(Bitmap::new(size, size));
    }
    let n = mesh.normalized();
    let buffers = CpuRenderer.render(n.vertices(), n.faces(), camera, size)?;
    Ok(edge_map(&buffers))
}

/// A normal-shaded picture of `mesh` in `camera`'s view on white, `size` pixels square: a
/// preview for people (the models never see it).
pub fn shaded(mesh: &Mesh, camera: &Camera, size: u32) -> image::RgbImage {
    let mut img = image::RgbImage::from_pixel(size, size, image::Rgb([255, 255, 255]));
    if mesh.is_empty() {
        return img;
    }
    let n = mesh.normalized();
    let Ok(b) = CpuRenderer.render(n.vertices(), n.faces(), camera, size) else {
        return img;
    };
    for ((p, nrm), f) in img.pixels_mut().zip(b.normal()).zip(b.face_id()) {
        if f.is_some() {
            let c = |v: f32| ((v + 1.0) * 0.5 * 255.0).round().clamp(0.0, 255.0) as u8;
            *p = image::Rgb([c(nrm.x), c(nrm.y), c(nrm.z)]);
        }
    }
    img
}
