//! The evaluation layer's error type.

use std::path::PathBuf;

/// Why an evaluation, a generation or a report could not be produced.
///
/// Wrapped errors are exposed as [`std::error::Error::source`], not repeated in the message,
/// so a caller printing the chain (anyhow's `{:#}`) shows each cause once.
///
/// Per-sample failures of the model (a candidate that does not decode, an empty output) are
/// not errors: they are counted as invalid outputs in the report. These variants are for
/// what stops the whole run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A model directory is missing (no `config.json` in it).
    #[error("no model in {dir} (expected config.json and model.safetensors); pass --models DIR or ship models/")]
    MissingModel {
        /// The directory looked at.
        dir: PathBuf,
    },
    /// A model directory exists but could not be loaded.
    #[error("cannot load the model in {dir}")]
    Load {
        /// The directory.
        dir: PathBuf,
        /// The engine's reason.
        source: meshpad_engine::LoadError,
    },
    /// The engine refused a request (bad sketch size, sequence too long, ...).
    #[error("decoding failed")]
    Decode(#[from] meshpad_engine::DecodeError),
    /// A test or training sample could not be built.
    #[error("cannot build a sample")]
    Data(#[from] meshpad_data::DataError),
    /// Rendering, edge extraction or reading a sketch failed.
    #[error("rendering or reading a sketch failed")]
    Sketch(#[from] meshpad_sketch::SketchError),
    /// A mesh could not be built or exported.
    #[error("invalid mesh")]
    Mesh(#[from] meshpad_mesh::MeshError),
    /// A mesh could not be written.
    #[error("cannot write a mesh")]
    Export(#[from] meshpad_mesh::ExportError),
    /// A report file could not be written.
    #[error("cannot write {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The report could not be serialised.
    #[error("cannot serialise the report")]
    Json(#[from] serde_json::Error),
    /// The gallery image could not be encoded.
    #[error("cannot encode the gallery")]
    Image(#[from] image::ImageError),
    /// The directory of `--meshes` cannot be read.
    #[error("cannot read the mesh directory {dir}")]
    MeshesDir {
        /// The directory.
        dir: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The directory of `--meshes` has no mesh to evaluate.
    #[error("no mesh to evaluate in {dir}: {reason}")]
    NoMeshes {
        /// The directory.
        dir: PathBuf,
        /// Why: no file of an importable format, or none that imports.
        reason: String,
    },
    /// A setting is out of range.
    #[error("invalid setting {name}: {reason}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The pipeline (generation, deletion, model loading) failed.
    #[error(transparent)]
    Pipeline(#[from] meshpad_pipeline::PipelineError),
}
