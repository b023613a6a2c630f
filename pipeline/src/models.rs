//! The two seams the pipeline is written against: something that deletes and something that
//! adds. [`crate::local`] implements them over the engine in this process; the services
//! implement them over gRPC. Both work in the model frame (a [`QuantizedMesh`] and a sketch at
//! the model's resolution); mapping to and from the client's frame is the pipeline's job.

use meshpad_engine::{CancelToken, DecodeStats, Face, FinishReason, RuleKind, SamplingParams};
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::{Camera, StrokeSet};

use crate::constraint::SketchHold;
use crate::error::ModelError;

/// A deletion request: the mesh, the sketch with the remaining strokes (`keep`) and the
/// erased ones (`edit`), and the view it was drawn in.
#[derive(Debug, Clone, Copy)]
pub struct DeleteRequest<'a> {
    /// The mesh `M` on the grid.
    pub mesh: &'a QuantizedMesh,
    /// `I_k` (remaining strokes) and `I_r` (erased strokes), at the model's image size.
    pub strokes: &'a StrokeSet,
    /// The sketch's camera.
    pub camera: Camera,
    /// How probabilities become deleted faces (the deleter holds each rule's parameters).
    pub rule: RuleKind,
}

/// What the deletion model decided, per vertex and face of the request's mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Deletion {
    /// Deletion probability of each grid vertex.
    pub vertex_prob: Vec<f32>,
    /// Whether each grid vertex is hidden in the sketch's view (the vertex features' flag).
    pub vertex_hidden: Vec<bool>,
    /// Whether each grid vertex is deleted ([`meshpad_engine::Decision::vertex_deleted`]).
    pub vertex_deleted: Vec<bool>,
    /// Whether each grid face is deleted, by the request's rule.
    pub face_deleted: Vec<bool>,
}

/// Something that decides which part of a mesh the erased strokes remove.
pub trait Deleter: Send + Sync {
    /// The side of the square sketch the model reads.
    fn image_size(&self) -> u32;

    /// Runs the deletion model on one request.
    fn delete(&self, req: &DeleteRequest<'_>, cancel: &CancelToken)
        -> Result<Deletion, ModelError>;
}

/// An addition request: the kept mesh, the sketch with kept strokes (`keep`) and new strokes
/// (`edit`), its view, and one set of sampling parameters per candidate.
#[derive(Debug, Clone)]
pub struct AddRequest {
    /// `M_k` on the grid (empty for generation from scratch).
    pub kept: QuantizedMesh,
    /// `I_k` and `I_r`, at the model's image size.
    pub strokes: StrokeSet,
    /// The sketch's camera.
    pub camera: Camera,
    /// One entry per candidate to sample.
    pub candidates: Vec<SamplingParams>,
    /// Candidates that must finish: at most this many decode at once, the others start in
    /// order as those finish, and once this many have finished the request is done (the
    /// others are [`CandidateTokens::dropped`]). `candidates.len()` (or more): every candidate
    /// runs to its end.
    pub enough: usize,
    /// Decode one vertex per step with the speculator (else one token per step).
    pub use_speculator: bool,
    /// The face budget of each candidate.
    pub max_faces: usize,
    /// `eos` is masked until this many tokens were generated.
    pub min_new_tokens: usize,
    /// How the generated vertices are held to the sketch (the adder builds the mask from
    /// `strokes` and `camera`: [`crate::constraint::silhouette_mask`]).
    pub hold: SketchHold,
}

/// One sampled candidate's tokens.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateTokens {
    /// The generated body `S_r` (coordinates and `&`).
    pub tokens: Vec<u16>,
    /// Why decoding stopped; `None` when the model refused this candidate or it was dropped.
    pub finish: Option<FinishReason>,
    /// Not run to its end: the request had [`AddRequest::enough`] finished candidates first.
    /// Its tokens are what it decoded until then (nothing when it never started).
    pub dropped: bool,
    /// Decode steps it took part in.
    pub steps: usize,
}

/// The candidates of one [`AddRequest`], in request order, with decoding totals.
#[derive(Debug, Clone, PartialEq)]
pub struct Added {
    /// One per requested candidate.
    pub candidates: Vec<CandidateTokens>,
    /// Decode steps from the first of the request's candidates joining the batch to the
    /// request's end: its own decoding time in steps, whatever else shared the batch.
    pub steps: usize,
    /// Tokens, steps and time of decoding: the totals of the whole batch the request was
    /// decoded in (every request of one [`Adder::add_batch`] call carries the same).
    pub stats: DecodeStats,
}

/// A face as it is generated: which candidate of which request, and its three grid vertices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaceEvent {
    /// Index of the request in the batch (0 for [`Adder::add`]).
    pub request: usize,
    /// Index of the candidate in its request.
    pub candidate: usize,
    /// The face's vertices on the grid.
    pub face: Face,
}

/// Something that generates new faces for a kept mesh from a sketch.
pub trait Adder: Send + Sync {
    /// The side of the square sketch the model reads.
    fn image_size(&self) -> u32;

    /// Generates the candidates of every request, streaming each face to `on_face` as it is
    /// generated. Implementations may decode all requests together.
    fn add_batch(
        &self,
        requests: &[AddRequest],
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<Vec<Added>, ModelError>;

    /// Generates the candidates of one request.
    fn add(
        &self,
        request: &AddRequest,
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<Added, ModelError> {
        self.add_batch(std::slice::from_ref(request), cancel, on_face)?
            .pop()
            .ok_or_else(|| ModelError::Internal("no result for the request".to_owned()))
    }
}
