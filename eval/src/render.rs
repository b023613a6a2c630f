//! Normal-shaded tiles of meshes for the gallery, with the sketch crate's deterministic CPU
//! renderer. Edge maps (sketches of meshes) are the pipeline's
//! ([`meshpad_pipeline::render::grid_edge_sketch`]).

use image::{Rgb, RgbImage};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::render::positions;
use meshpad_sketch::{Camera, CpuRenderer, Renderer};

use crate::error::EvalError;

/// `mesh` seen by `camera`, each pixel coloured by its view-space normal (`(n + 1) / 2` as
/// RGB) on white: the shading MeshGPT-style galleries use.
pub fn shaded(mesh: &QuantizedMesh, camera: &Camera, size: u32) -> Result<RgbImage, EvalError> {
    let mut img = RgbImage::from_pixel(size, size, Rgb([255, 255, 255]));
    if mesh.is_empty() {
        return Ok(img);
    }
    let buffers = CpuRenderer.render(&positions(mesh), mesh.faces(), camera, size)?;
    for ((p, n), f) in img
        .pixels_mut()
        .zip(buffers.normal())
        .zip(buffers.face_id())
    {
        if f.is_some() {
            let c = |v: f32| ((v + 1.0) * 0.5 * 255.0).round().clamp(0.0, 255.0) as u8;
            *p = Rgb([c(n.x), c(n.y), c(n.z)]);
        }
    }
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_pipeline::render::grid_edge_sketch;
    use meshpad_sketch::View;

    fn cube_corner() -> QuantizedMesh {
        QuantizedMesh::from_grid(
            vec![[20, 20, 20], [100, 20, 20], [20, 100, 20], [20, 20, 100]],
            vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]],
        )
        .unwrap()
    }

    #[test]
    fn renders_edges_and_shading_of_a_tetrahedron() {
        let cam = Camera::view(View::TopFront);
        let edges = grid_edge_sketch(&cube_corner(), &cam, 64).unwrap();
        assert!(edges.count() > 0);
        assert!(grid_edge_sketch(&QuantizedMesh::empty(), &cam, 64)
            .unwrap()
            .is_empty());
        let img = shaded(&cube_corner(), &cam, 64).unwrap();
        assert!(img.pixels().any(|p| p.0 != [255, 255, 255]));
    }
}
