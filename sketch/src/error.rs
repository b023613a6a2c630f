//! The one error type of this crate.

use thiserror::Error;

/// Everything that can go wrong while rendering meshes or reading sketches.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SketchError {
    /// A camera angle is not finite or lies outside the accepted range.
    #[error("camera {what} {value} deg is outside [{min}, {max}]")]
    InvalidCamera {
        /// Which angle: `azimuth` or `elevation`.
        what: &'static str,
        /// The rejected value in degrees.
        value: f32,
        /// Smallest accepted value.
        min: f32,
        /// Largest accepted value.
        max: f32,
    },
    /// A view name that is not one of the five evaluation views.
    #[error("unknown view {name:?}: the views are {}", crate::View::names())]
    UnknownView {
        /// The name as given.
        name: String,
    },
    /// A render or sketch size of zero or above [`crate::MAX_SIZE`].
    #[error("image size {size} is outside [1, {max}]")]
    InvalidSize {
        /// The requested size in pixels.
        size: u32,
        /// The largest accepted size.
        max: u32,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but the mesh has {vertex_count} vertices")]
    FaceOutOfRange {
        /// Index of the offending face.
        face: usize,
        /// The vertex index it holds.
        index: u32,
        /// Number of vertices given.
        vertex_count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFiniteVertex {
        /// Index of the offending vertex.
        vertex: usize,
    },
    /// Buffers or bitmaps whose sizes do not match each other.
    #[error("size mismatch: {what}: expected {expected}, got {actual}")]
    SizeMismatch {
        /// What was being compared.
        what: &'static str,
        /// The length that was required.
        expected: usize,
        /// The length that was given.
        actual: usize,
    },
    /// A token of an AMT body (see [`crate::vertex_features`]) that is neither a coordinate
    /// (ids 3..=130) nor the split marker `&` (131): bos, eos, pad or an id outside the
    /// vocabulary.
    #[error("token {index} of the AMT body is {token}, not a coordinate or `&`")]
    InvalidBodyToken {
        /// Position of the token in the body.
        index: usize,
        /// The token id found there.
        token: u16,
    },
    /// A vertex of an AMT body with fewer than three coordinate tokens, cut by `&` or by the
    /// end of the body.
    #[error("the vertex starting at token {index} of the AMT body has fewer than 3 coordinates")]
    TruncatedBodyVertex {
        /// Position of the vertex's first token in the body.
        index: usize,
    },
    /// No bytes at all were given as an image (an empty file, or nothing sent).
    #[error("the image is empty (0 bytes)")]
    EmptyData,
    /// The bytes given as a sketch are not a PNG file.
    #[error("not a PNG image")]
    NotPng,
    /// The PNG declares a width or height of zero.
    #[error("image has zero size ({width}x{height})")]
    EmptyImage {
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
    },
    /// The PNG is larger than the limits allow; checked from the header, before any pixel is
    /// decoded, so decompression bombs are refused cheaply.
    #[error("image of {width}x{height} pixels ({bytes} bytes) exceeds the limit: {limit}")]
    ImageTooLarge {
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// Size of the encoded file in bytes.
        bytes: usize,
        /// The limit that was exceeded, in words.
        limit: String,
    },
    /// The PNG header was readable but its pixel data could not be decoded.
    #[error("cannot decode image: {0}")]
    Decode(#[source] image::ImageError),
    /// No GPU adapter (or device) could be obtained for the wgpu renderer.
    #[error("no GPU adapter: {0}")]
    NoGpu(String),
    /// The GPU accepted the work but failed while rendering or reading back.
    #[error("GPU rendering failed: {0}")]
    Gpu(String),
}
