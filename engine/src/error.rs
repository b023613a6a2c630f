//! Error types, one enum per layer: loading a model ([`LoadError`]) and running it
//! ([`DecodeError`]); both carry the device failures of [`BackendError`].

use std::path::PathBuf;

use crate::backend::BackendError;

/// Why a model directory could not be loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// A file of the model directory could not be read or mapped.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// `config.json` is not valid JSON or lacks a field.
    #[error("invalid config.json: {0}")]
    ConfigSyntax(#[from] serde_json::Error),
    /// `config.json` parsed but one of its values is not supported.
    #[error("invalid config.json: {field}: {reason}")]
    Config {
        /// The offending field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// `model.safetensors` is not a valid safetensors file.
    #[error("invalid model.safetensors: {0}")]
    Safetensors(String),
    /// The config names a model type other than the one being loaded.
    #[error("model type is {found:?}, expected {expected:?}")]
    WrongModelType {
        /// The type the loader expects.
        expected: String,
        /// The type in `config.json`.
        found: String,
    },
    /// A tensor the spec requires is not in the file.
    #[error("missing tensor {name}")]
    MissingTensor {
        /// The tensor name.
        name: String,
    },
    /// The file holds a tensor the spec does not name.
    #[error("unexpected tensor {name}")]
    UnexpectedTensor {
        /// The tensor name.
        name: String,
    },
    /// A tensor has the wrong shape.
    #[error("tensor {name} has shape {found:?}, expected {expected:?}")]
    TensorShape {
        /// The tensor name.
        name: String,
        /// The shape the spec gives.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A tensor is stored in a dtype other than F32, BF16 or F16, or differs from the file's
    /// other tensors.
    #[error("tensor {name} has dtype {found}, expected {expected}")]
    TensorDtype {
        /// The tensor name.
        name: String,
        /// The accepted dtype(s).
        expected: String,
        /// The dtype in the file.
        found: String,
    },
    /// A weight holds a NaN or infinite value.
    #[error("tensor {name} holds a non-finite value")]
    NonFinite {
        /// The tensor name.
        name: String,
    },
    /// The backend could not hold the weights (out of device memory, device lost).
    #[error("uploading the weights failed: {0}")]
    Backend(#[from] BackendError),
}

/// Why a request could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The sketch bitmap does not have `2 * S * S` values.
    #[error("sketch has {found} values, expected {expected} (2 x {size} x {size})")]
    SketchSize {
        /// Expected number of values.
        expected: usize,
        /// Number given.
        found: usize,
        /// The image side `S`.
        size: usize,
    },
    /// The sketch holds a NaN or infinite value.
    #[error("sketch holds a non-finite value")]
    SketchNotFinite,
    /// The model is camera-conditioned (`view_features` > 0) and the request carries no view.
    #[error("the model is camera-conditioned: the request must carry the sketch's view")]
    MissingView,
    /// The view's azimuth or elevation is NaN or infinite.
    #[error("the view angles must be finite")]
    ViewNotFinite,
    /// The model takes vertex features (`vertex_features` > 0) and none were given.
    #[error("the model takes vertex features: pass the vertex features of every token")]
    MissingVertexCounts,
    /// The vertex features do not have one row per token of the body.
    #[error("vertex counts have {found} rows, the body has {expected} tokens")]
    VertexCountsLength {
        /// Tokens in the body.
        expected: usize,
        /// Rows given.
        found: usize,
    },
    /// A vertex feature exceeds its largest value (`2r + 1` for a window count, 31 for a
    /// distance, 1 for the hidden flag).
    #[error("vertex feature {feature} is {count} at token {position}, above its maximum {max}")]
    VertexCountRange {
        /// Index in the body.
        position: usize,
        /// Feature index (keep r1, edit r1, keep r3, edit r3, keep r6, edit r6, keep distance,
        /// edit distance, hidden).
        feature: usize,
        /// The count given.
        count: u8,
        /// The largest valid count.
        max: u8,
    },
    /// A token of the input sequence is not a coordinate or `&`.
    #[error("token {token} at position {position} is not a coordinate or split token")]
    InvalidToken {
        /// Index in the given sequence.
        position: usize,
        /// The token id.
        token: u32,
    },
    /// The input sequence does not decode to whole vertices in runs of at least three.
    #[error("input sequence is malformed: {0}")]
    MalformedSequence(&'static str),
    /// The input sequence leaves no room to generate under `max_seq_len`.
    #[error("input has {tokens} tokens, the model allows at most {max} in total")]
    SequenceTooLong {
        /// Tokens the request needs.
        tokens: usize,
        /// The model's limit.
        max: usize,
    },
    /// A sampling parameter is out of range.
    #[error("invalid sampling parameter {name}: {reason}")]
    Sampling {
        /// The parameter.
        name: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The speculator was requested from a model that has none.
    #[error("the model has no speculator")]
    NoSpeculator,
    /// No sequence with this id is in the batch.
    #[error("no sequence {0} in the batch")]
    UnknownSequence(u64),
    /// The model produced a non-finite logit.
    #[error("the model produced non-finite logits")]
    NonFiniteLogits,
    /// The request was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// The device the model runs on failed; the request itself may be fine.
    #[error("the backend failed: {0}")]
    Backend(#[from] BackendError),
}

impl DecodeError {
    /// True where the request is not at fault: a device failure that retrying (here or on
    /// another replica) may get past.
    pub fn is_backend(&self) -> bool {
        matches!(self, Self::Backend(_))
    }
}
