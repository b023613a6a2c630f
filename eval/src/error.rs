//! The evaluation layer's error type.

use std::path::PathBuf;

/// Why an evaluation, a generation or a report could not be produced.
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
    #[error("cannot load the model in {dir}: {source}")]
    Load {
        /// The directory.
        dir: PathBuf,
        /// The engine's reason.
        source: meshpad_engine::LoadError,
    },
    /// The engine refused a request (bad sketch size, sequence too long, ...).
    #[error("decoding failed: {0}")]
    Decode(#[from] meshpad_engine::DecodeError),
    /// A test or training sample could not be built.
    #[error("cannot build a sample: {0}")]
    Data(#[from] meshpad_data::DataError),
    /// Rendering, edge extraction or reading a sketch failed.
    #[error("sketch: {0}")]
    Sketch(#[from] meshpad_sketch::SketchError),
    /// A mesh could not be built or exported.
    #[error("mesh: {0}")]
    Mesh(#[from] meshpad_mesh::MeshError),
    /// A mesh could not be written.
    #[error("cannot write a mesh: {0}")]
    Export(#[from] meshpad_mesh::ExportError),
    /// A report file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The report could not be serialised.
    #[error("cannot serialise the report: {0}")]
    Json(#[from] serde_json::Error),
    /// The gallery image could not be encoded.
    #[error("cannot encode the gallery: {0}")]
    Image(#[from] image::ImageError),
    /// A setting is out of range.
    #[error("invalid setting {name}: {reason}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// No candidate of a generation decoded to a valid mesh.
    #[error("none of the {candidates} candidate(s) decoded to a non-empty mesh")]
    NoValidCandidate {
        /// How many candidates were sampled.
        candidates: usize,
    },
}
