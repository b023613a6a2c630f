//! `meshpad-sketch`: everything that turns meshes into sketches and sketches into model input.
//!
//! Owns the sketch [`Camera`] and its conventions ([`camera`]), the renderers of depth, normal
//! and face-id buffers behind the [`Renderer`] trait ([`CpuRenderer`], the deterministic
//! reference, and [`WgpuRenderer`], the GPU path found at run time), edge extraction
//! ([`edge_map`]: Canny on depth and normals), stroke sets ([`StrokeSet`]: kept strokes `I_k`
//! in black, edit strokes `I_r` in red, their PNG form and the model's `[2, S, S]` input),
//! reading user sketches of any size and colour ([`StrokeSet::from_png`]), the sketch
//! [`diff`], the 2D sketch Chamfer [`distance`], the enclosed [`silhouette`] of a drawing, the training [`augment`]ations and image conditioning ([`photo_to_sketch`]), and
//! the deletion model's per-vertex features ([`vertex_features()`]).
//!
//! It does not own meshes or mesh files (`meshpad-mesh`), the corpus or sample generation
//! (`meshpad-data`), or any model (`meshpad-engine`).
//!
//! ```
//! use meshpad_sketch::{edge_map, shapes, split_strokes, Camera, CpuRenderer, Renderer, View};
//!
//! let (vertices, faces) = shapes::chair();
//! let buffers = CpuRenderer.render(&vertices, &faces, &Camera::view(View::TopFront), 128)?;
//! let edges = edge_map(&buffers);
//! // Mark the backrest (the last 12 faces) as the edited part M_r.
//! let edited: Vec<bool> = (0..faces.len()).map(|i| i >= faces.len() - 12).collect();
//! let strokes = split_strokes(&edges, &buffers, &edited);
//! assert!(strokes.keep.count() > 0 && strokes.edit.count() > 0);
//! let input = strokes.to_model_input(); // [2, 128, 128], what the engine consumes
//! assert_eq!(input.len(), 2 * 128 * 128);
//! # Ok::<(), meshpad_sketch::SketchError>(())
//! ```

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod augment;
mod bitmap;
mod buffers;
pub mod camera;
pub mod diff;
pub mod distance;
mod edges;
mod error;
mod gpu;
mod photo;
mod raster;
pub mod shapes;
pub mod silhouette;
mod strokes;
mod user;
pub mod vertex_features;

pub use bitmap::Bitmap;
pub use buffers::{RenderBuffers, Renderer, MAX_SIZE};
pub use camera::{Camera, View};
pub use edges::{edge_map, edge_map_with, EdgeParams};
pub use error::SketchError;
pub use gpu::{AutoRenderer, WgpuRenderer};
pub use photo::photo_to_sketch;
pub use raster::CpuRenderer;
pub use strokes::{
    split_strokes, visibility_mask, StrokeSet, EDIT_RGB, KEEP_RGB, MASK_DILATION_PX,
};
pub use user::{decode_image, png_dimensions, ImageLimits};
pub use vertex_features::{
    mesh_vertex_features, vertex_features, HIDDEN_DEPTH_TOLERANCE, STROKE_DISTANCE_MAX,
    VERTEX_FEATURES, VERTEX_FEATURE_DIVISORS, VERTEX_FEATURE_RADII,
};
