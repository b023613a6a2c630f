//! Error types of the mesh core: one enum per layer (validation, tokens, import, export, metrics).

use std::path::PathBuf;

/// A float or quantized mesh failed validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFiniteVertex {
        /// Index of the offending vertex.
        vertex: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but the mesh has {vertex_count} vertices")]
    FaceIndexOutOfRange {
        /// Index of the offending face.
        face: usize,
        /// The out-of-range vertex index.
        index: u32,
        /// Number of vertices in the mesh.
        vertex_count: usize,
    },
    /// A grid coordinate is outside `0..128`.
    #[error("grid vertex {vertex} has a coordinate outside 0..128")]
    GridOutOfRange {
        /// Index of the offending vertex.
        vertex: usize,
    },
    /// The mesh has more vertices than a `u32` face index can address.
    #[error("the mesh has {vertex_count} vertices, more than a u32 index can address")]
    TooManyVertices {
        /// Number of vertices supplied.
        vertex_count: usize,
    },
}

/// A token sequence could not be decoded into a mesh.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TokenError {
    /// A token id is outside the 132-id vocabulary.
    #[error("token {token} at position {position} is outside the vocabulary (0..132)")]
    OutOfVocabulary {
        /// Position of the token in the input slice.
        position: usize,
        /// The token id.
        token: u16,
    },
    /// A control token (bos, eos or pad) appears where only coordinates or `&` may.
    #[error("control token {token} at position {position} is not allowed there")]
    MisplacedControl {
        /// Position of the token in the input slice.
        position: usize,
        /// The token id.
        token: u16,
    },
    /// A run ends inside a vertex (its coordinate count is not a multiple of 3).
    #[error("run ending at position {position} is cut inside a vertex")]
    TruncatedVertex {
        /// Position just past the run's last token.
        position: usize,
    },
    /// A run has fewer than 3 vertices, so it closes no face (this includes empty runs from a
    /// leading, doubled or trailing `&`).
    #[error("run ending at position {position} has {vertices} vertices, at least 3 are needed")]
    ShortRun {
        /// Position just past the run's last token.
        position: usize,
        /// Number of complete vertices in the run.
        vertices: usize,
    },
}

/// A mesh file could not be imported.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImportError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file extension names no supported format.
    #[error("unsupported file format {extension:?} (expected obj, ply, stl, off, gltf or glb)")]
    UnsupportedFormat {
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// The file is larger than [`crate::io::Limits::max_bytes`].
    #[error("file is {bytes} bytes, over the limit of {limit}")]
    FileTooLarge {
        /// Size of the file.
        bytes: u64,
        /// The configured limit.
        limit: u64,
    },
    /// The file declares or contains more vertices than [`crate::io::Limits::max_vertices`].
    #[error("mesh has {count} vertices, over the limit of {limit}")]
    TooManyVertices {
        /// Number of vertices declared or found.
        count: u64,
        /// The configured limit.
        limit: usize,
    },
    /// The file declares or contains more faces than [`crate::io::Limits::max_faces`].
    #[error("mesh has {count} faces, over the limit of {limit}")]
    TooManyFaces {
        /// Number of faces declared or found (after triangulation).
        count: u64,
        /// The configured limit.
        limit: usize,
    },
    /// The file is syntactically broken.
    #[error("malformed {format} file: {message}")]
    Malformed {
        /// The format being parsed.
        format: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The file holds no geometry at all.
    #[error("the file contains no geometry")]
    Empty,
    /// The file holds vertices but no faces (a point cloud).
    #[error("the file is a point cloud ({vertices} vertices, no faces)")]
    PointCloud {
        /// Number of vertices found.
        vertices: usize,
    },
    /// The file holds only line or point primitives.
    #[error("the file contains only lines or points, no triangles")]
    LinesOnly,
    /// The geometry is invalid (a non-finite coordinate, an index out of range, ...).
    #[error("invalid geometry: {0}")]
    Invalid(#[from] MeshError),
}

/// A mesh could not be exported.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file extension names no supported export format.
    #[error("unsupported export format {extension:?} (expected glb, gltf, obj, ply or stl)")]
    UnsupportedFormat {
        /// The extension found (empty when there is none).
        extension: String,
    },
    /// The mesh is too large for the format (e.g. GLB's 32-bit lengths).
    #[error("mesh too large for {format}")]
    TooLarge {
        /// The target format.
        format: &'static str,
    },
    /// No texture atlas could be made for the mesh.
    #[error("cannot make a UV atlas: {source}")]
    Uv {
        /// The unwrapper's error.
        #[source]
        source: uvunwrap::Error,
    },
}

/// A metric could not be computed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricError {
    /// A mesh has no face of positive area to sample from.
    #[error("mesh {which} has no surface to sample (no face of positive area)")]
    NoSurface {
        /// `"a"` or `"b"`.
        which: &'static str,
    },
    /// Zero samples were requested.
    #[error("the number of samples must be positive")]
    NoSamples,
    /// Two prepared meshes of a Chamfer distance were sampled with different samples or seeds.
    #[error("the two meshes were sampled with different samples or seeds")]
    SamplingMismatch,
}
