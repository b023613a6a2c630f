//! The pipeline's errors: what was wrong with a request, or which model failed and how.

/// Why a model (in process or behind a service) could not answer.
///
/// The variants are the distinctions a caller acts on: retry later, give up, or fix the
/// request. A gRPC implementation maps its status codes onto them and the orchestrator maps
/// them back.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The request was cancelled by its caller.
    #[error("cancelled")]
    Cancelled,
    /// The request's deadline passed.
    #[error("deadline exceeded")]
    DeadlineExceeded,
    /// The model refused the request as malformed (too long, bad sketch size, ...).
    #[error("the model refused the request: {0}")]
    Rejected(String),
    /// The model is overloaded; the request may be retried later.
    #[error("the model is overloaded: {0}")]
    Overloaded(String),
    /// The model cannot be reached or is not ready.
    #[error("the model is unavailable: {0}")]
    Unavailable(String),
    /// The model failed while running.
    #[error("the model failed: {0}")]
    Internal(String),
}

impl From<meshpad_engine::DecodeError> for ModelError {
    fn from(e: meshpad_engine::DecodeError) -> Self {
        use meshpad_engine::backend::BackendError;
        use meshpad_engine::DecodeError as D;
        match e {
            D::Cancelled => ModelError::Cancelled,
            D::NonFiniteLogits | D::UnknownSequence(_) => ModelError::Internal(e.to_string()),
            D::Backend(ref b) => match b {
                BackendError::OutOfMemory { .. } => ModelError::Overloaded(e.to_string()),
                BackendError::DeviceLost(_) | BackendError::Unavailable(_) => {
                    ModelError::Unavailable(e.to_string())
                }
                _ => ModelError::Internal(e.to_string()),
            },
            other => ModelError::Rejected(other.to_string()),
        }
    }
}

/// Why a pipeline operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A field of the request is invalid; `field` names it as the API does (`mesh`,
    /// `old_sketch`, `view.azimuth_deg`, ...).
    #[error("invalid {field}: {reason}")]
    InvalidArgument {
        /// The request field.
        field: &'static str,
        /// What is wrong with it, for a person.
        reason: String,
    },
    /// The deletion model failed.
    #[error("deletion failed: {0}")]
    Deletion(#[source] ModelError),
    /// The addition model failed.
    #[error("addition failed: {0}")]
    Addition(#[source] ModelError),
    /// No sampled candidate decoded to a non-empty mesh.
    #[error("none of the {candidates} candidate(s) decoded to a non-empty mesh")]
    NoValidCandidate {
        /// How many candidates were sampled.
        candidates: usize,
    },
    /// A model directory has no `config.json`.
    #[error("no model in {dir} (expected config.json and model.safetensors); pass --models DIR or ship models/")]
    MissingModel {
        /// The directory looked at.
        dir: std::path::PathBuf,
    },
    /// A model directory exists but could not be loaded.
    #[error("cannot load the model in {dir}")]
    Load {
        /// The directory.
        dir: std::path::PathBuf,
        /// The engine's reason.
        source: meshpad_engine::LoadError,
    },
    /// Rendering a sketch failed.
    #[error("rendering a sketch failed")]
    Render(#[from] meshpad_sketch::SketchError),
    /// Encoding a mesh failed.
    #[error("encoding the mesh failed")]
    Export(#[from] meshpad_mesh::ExportError),
    /// A library (its file, or the folder it is built from) cannot be read or written.
    #[error("library {path}: {reason}")]
    Library {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl PipelineError {
    /// An [`PipelineError::InvalidArgument`] for `field`.
    pub fn invalid(field: &'static str, reason: impl Into<String>) -> PipelineError {
        PipelineError::InvalidArgument {
            field,
            reason: reason.into(),
        }
    }

    /// True when the request itself was at fault (the caller must change it).
    pub fn is_invalid_argument(&self) -> bool {
        matches!(self, PipelineError::InvalidArgument { .. })
            || matches!(
                self,
                PipelineError::Deletion(ModelError::Rejected(_))
                    | PipelineError::Addition(ModelError::Rejected(_))
            )
    }
}
