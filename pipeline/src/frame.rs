//! The two frames of a request: the client's (its own coordinates, vertex order and winding)
//! and the models' (the input mesh centred and scaled into the unit cube, snapped to the
//! 128-bin grid, cleaned and sorted).
//!
//! The models only ever see a [`ModelCopy`]; what they decide is mapped back onto the
//! client's mesh through the per-vertex grid bins kept here, so the client's own data is
//! never rewritten.

use std::collections::HashMap;

use glam::{DVec3, Vec3};
use meshpad_mesh::{dequantize, quantize, Mesh, QuantizedMesh};

/// A similarity transform between a client frame and the unit-cube frame the models and
/// sketches use: `model = (client - centre) / scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    centre: DVec3,
    scale: f64,
}

impl Frame {
    /// The unit cube itself (generation from nothing happens here).
    pub const IDENTITY: Frame = Frame {
        centre: DVec3::ZERO,
        scale: 1.0,
    };

    /// The frame that normalises `mesh` exactly as [`Mesh::normalized`] does: bounding-box
    /// centre to the origin, longest extent to 1. An empty mesh gets the identity.
    pub fn of(mesh: &Mesh) -> Frame {
        let (centre, scale) = mesh.normalization();
        Frame { centre, scale }
    }

    /// A client position in the model frame.
    pub fn to_model(&self, p: Vec3) -> Vec3 {
        let n = ((p.as_dvec3() - self.centre) / self.scale).as_vec3();
        if n.is_finite() {
            n
        } else {
            Vec3::ZERO
        }
    }

    /// A model-frame position in the client frame.
    pub fn to_client(&self, p: Vec3) -> Vec3 {
        (p.as_dvec3() * self.scale + self.centre).as_vec3()
    }

    /// The grid bin of a client position.
    pub fn bin(&self, p: Vec3) -> [u8; 3] {
        quantize(self.to_model(p))
    }

    /// The client position of a grid bin's centre.
    pub fn bin_position(&self, bin: [u8; 3]) -> Vec3 {
        self.to_client(dequantize(bin))
    }
}

/// What the models see of a client mesh, and how to find the client's vertices again.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCopy {
    /// The grid bin of every client vertex.
    bins: Vec<[u8; 3]>,
    grid: QuantizedMesh,
    /// Grid vertex index of each bin that survived clean-up.
    grid_index: HashMap<[u8; 3], u32>,
}

impl ModelCopy {
    /// Quantizes `mesh` in `frame` (normally [`Frame::of`] the mesh the request started from).
    pub fn new(mesh: &Mesh, frame: Frame) -> ModelCopy {
        let bins: Vec<[u8; 3]> = mesh.vertices().iter().map(|&v| frame.bin(v)).collect();
        // Bins are in 0..128 and the client's indices were checked by `Mesh`, so this holds.
        let grid = QuantizedMesh::from_grid(bins.clone(), mesh.faces().to_vec())
            .unwrap_or_else(|_| QuantizedMesh::empty());
        let grid_index = grid
            .vertices()
            .iter()
            .enumerate()
            .map(|(i, &b)| (b, i as u32))
            .collect();
        ModelCopy {
            bins,
            grid,
            grid_index,
        }
    }

    /// The quantized, cleaned, canonically ordered mesh the models read.
    pub fn grid(&self) -> &QuantizedMesh {
        &self.grid
    }

    /// The grid bin of client vertex `v`.
    pub fn bin(&self, v: u32) -> [u8; 3] {
        self.bins.get(v as usize).copied().unwrap_or([0; 3])
    }

    /// The grid vertex client vertex `v` became, if any face of the grid uses it (a vertex
    /// only on faces that collapse on the grid has none).
    pub fn grid_vertex(&self, v: u32) -> Option<u32> {
        self.grid_index.get(&self.bin(v)).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_matches_mesh_normalized_and_round_trips() {
        let mesh = Mesh::new(
            vec![
                Vec3::new(100.0, 3.0, -7.0),
                Vec3::new(107.0, 3.0, -7.0),
                Vec3::new(100.0, 8.0, -2.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        let f = Frame::of(&mesh);
        let n = mesh.normalized();
        for (v, w) in mesh.vertices().iter().zip(n.vertices()) {
            assert_eq!(f.to_model(*v), *w);
            assert!((f.to_client(*w) - *v).length() < 1e-4);
        }
        let copy = ModelCopy::new(&mesh, f);
        assert_eq!(copy.grid(), &QuantizedMesh::from_mesh(&mesh));
        assert!(copy.grid_vertex(0).is_some());
    }
}
