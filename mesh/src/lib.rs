//! `meshpad-mesh`: the mesh core of MeshPad.
//!
//! Owns:
//! - the float mesh type [`Mesh`] (finite coordinates, indices in range) and the distinct
//!   quantized type [`QuantizedMesh`] (128-bin grid, cleaned and canonically ordered exactly as
//!   MeshAnything V2 does: normalise, quantize, merge, drop degenerate/duplicate faces and
//!   unreferenced vertices, z-y-x vertex sort, face sort);
//! - the Adjacent Mesh Tokenization [`tokenizer`] with its versioned sequence layout `amt-v1`;
//! - the editing operations in [`ops`]: crop by a volume, merge on the grid, re-orientation;
//! - a mesh's [`parts`] (faces joined through shared edges) and the edges a removal opens;
//! - file import and export in [`io`] (OBJ, PLY, STL, OFF, glTF/GLB in; GLB, glTF, OBJ, PLY, STL out:
//!   glTF and OBJ with flat normals, glTF with a PBR material, optional UVs),
//!   with size [`io::Limits`] enforced before allocation;
//! - geometry [`metrics`]: Chamfer distance (x1e-3) and the paper's topology statistics.
//!
//! It does not own rendering or sketches (`meshpad-sketch`), the procedural corpus
//! (`meshpad-data`) or any model (`meshpad-engine`). Errors are typed, one enum per layer:
//! [`MeshError`], [`TokenError`], [`ImportError`], [`ExportError`], [`MetricError`].
//!
//! ```
//! use meshpad_mesh::{tokenizer, Mesh, QuantizedMesh, Vec3};
//!
//! let mesh = Mesh::new(
//!     vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
//!     vec![[0, 1, 2]],
//! )?;
//! let q = QuantizedMesh::from_mesh(&mesh);
//! let tokens = tokenizer::tokenize(&q);
//! assert_eq!(tokens.tokens.len(), 9);
//! assert_eq!(tokenizer::detokenize(&tokens.tokens)?, q);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![deny(missing_docs)]
#![forbid(unsafe_code)]

mod error;
pub mod io;
mod mesh;
pub mod metrics;
pub mod ops;
pub mod parts;
mod quantized;
pub mod tokenizer;

pub use error::{ExportError, ImportError, MeshError, MetricError, TokenError};
pub use glam::Vec3;
pub use mesh::Mesh;
pub use quantized::{dequantize, quantize, QuantizedMesh};
