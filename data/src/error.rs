//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while building samples or reading and writing shards.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DataError {
    /// A configuration value is out of its valid range.
    #[error("invalid configuration: {field} {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// A file or directory could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The safetensors library rejected a shard while writing or reading it.
    #[error("safetensors: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// The manifest is not valid JSON of the expected shape.
    #[error("manifest json: {0}")]
    Json(#[from] serde_json::Error),
    /// A shard or manifest is readable but breaks the format contract (data/SHARDS.md).
    #[error("shard format: {0}")]
    ShardFormat(String),
    /// The shape generator failed (a seed outside its split, or a generator bug).
    #[error("shape generator: {0}")]
    Shape(#[from] crate::shapes::ShapeError),
    /// The mesh core rejected a mesh (an augmented shape, a token sequence read back).
    #[error("mesh: {0}")]
    Mesh(#[from] meshpad_mesh::MeshError),
    /// A token sequence read back from a shard does not decode.
    #[error("tokens: {0}")]
    Token(#[from] meshpad_mesh::TokenError),
    /// The sketch pipeline failed (camera, render size).
    #[error("sketch: {0}")]
    Sketch(#[from] meshpad_sketch::SketchError),
    /// A complete shape has no finite bounding box after quantization.
    #[error("the complete shape has no finite bounding box")]
    Degenerate,
    /// No draw of shapes and volumes gave a sample within the rules and length limits.
    #[error("sample {index} of {split} seed {seed}: no valid sample after {attempts} shapes")]
    Exhausted {
        /// The split.
        split: &'static str,
        /// The dataset seed.
        seed: u64,
        /// The sample index.
        index: u64,
        /// Shapes tried.
        attempts: u32,
    },
    /// A sample was skipped because another sample of the same batch had already failed.
    #[error("cancelled after another sample failed")]
    Cancelled,
    /// Encoding the dataset card picture failed.
    #[error("image: {0}")]
    Image(#[from] image::ImageError),
}
