//! The shipped generation recipe (MeshPad's inference as the pilot measured it): for every
//! job, `candidates` sequences are sampled with distinct seeds, each valid candidate is merged
//! with the kept mesh, rendered in the job's view and compared with the input strokes
//! ([`SketchMatch`]: stroke Chamfer, stroke precision and recall, silhouette overlap) and, in
//! 3D, with the job's neighbours from the shape prior ([`crate::prior`]), and the best under
//! the settings' [`Rerank`] rule is chosen. Every operation that adds geometry, and
//! the evaluation, goes through [`generate_jobs`].

use meshpad_engine::{CancelToken, DecodeStats, FinishReason};
use meshpad_mesh::{ops, tokenizer, QuantizedMesh};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use rayon::prelude::*;

use crate::error::PipelineError;
use crate::models::{AddRequest, Adder, CandidateTokens, FaceEvent};
use crate::prior::{Neighbours, ShapePrior};
use crate::rerank::{Rerank, SketchMatch, SketchTarget};
use crate::settings::GenerationSettings;

/// Tokens of the smallest addition: one triangle, three vertices of three coordinates.
pub const MIN_NEW_TOKENS: usize = 9;

/// One generation request in the model frame: a sketch in a view, the mesh kept (empty for
/// generation from scratch) and a seed. The view both conditions the model and renders the
/// candidates for reranking.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Kept strokes (`I_k`, channel 0) and new strokes (`I_r`, channel 1), at the model's
    /// image size.
    pub strokes: StrokeSet,
    /// The view the sketch was drawn in.
    pub camera: Camera,
    /// `M_k`, on the grid of the sketch's frame.
    pub kept: QuantizedMesh,
    /// Seed of candidate 0 (see [`crate::settings::candidate_seed`]).
    pub seed: u64,
    /// The shape prior's shapes nearest to the sketch ([`crate::ShapePrior::neighbours`]),
    /// which [`Rerank::Neighbours`] compares the candidates with; empty: none known.
    pub neighbours: Vec<QuantizedMesh>,
}

impl Job {
    /// Generation from scratch: every stroke is a new stroke (channel 1), as the training
    /// samples of generation from scratch have it, whatever colour the user drew in.
    pub fn scratch(strokes: &StrokeSet, camera: Camera, seed: u64) -> Job {
        let (w, h) = strokes.dimensions();
        Job {
            strokes: StrokeSet {
                keep: Bitmap::new(w, h),
                edit: strokes.all(),
            },
            camera,
            kept: QuantizedMesh::empty(),
            seed,
            neighbours: Vec::new(),
        }
    }

    /// The same job with the neighbours `prior` finds for its strokes (kept and new) in its
    /// view, when `rule` reads them and a prior is given; unchanged otherwise.
    pub fn with_prior(
        mut self,
        prior: Option<&ShapePrior>,
        rule: Rerank,
    ) -> Result<Job, PipelineError> {
        if let Some(p) = prior.filter(|_| rule.uses_prior()) {
            self.neighbours = p.neighbours(&self.strokes.all(), &self.camera)?;
        }
        Ok(self)
    }
}

/// One sampled candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Generated tokens.
    pub tokens: Vec<u16>,
    /// Why decoding stopped (`None`: the model refused the request, or it was dropped).
    pub finish: Option<FinishReason>,
    /// Not run to its end ([`CandidateTokens::dropped`]): never scored nor chosen.
    pub dropped: bool,
    /// Decode steps it took part in.
    pub steps: usize,
    /// The generated part `M_r`, `None` when the tokens do not decode to a non-empty mesh
    /// (an invalid output) or the candidate was dropped.
    pub added: Option<QuantizedMesh>,
    /// `merge(M_k, added)`, `None` when invalid.
    pub merged: Option<QuantizedMesh>,
    /// How the render of `merged` in the job's view matches the input strokes; `None` when
    /// invalid.
    pub sketch: Option<SketchMatch>,
}

impl Candidate {
    /// Whether the candidate decoded to a non-empty mesh.
    pub fn is_valid(&self) -> bool {
        self.added.is_some()
    }

    /// 2D Chamfer x1e-3 between the input strokes and the candidate's edge map; `None` when
    /// invalid.
    pub fn sketch_cd_1e3(&self) -> Option<f64> {
        self.sketch.map(|m| m.chamfer_1e3)
    }
}

/// The candidates of one job and the one chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// In seed order: candidate 0 is what a one-candidate request gives. With spare seeds
    /// ([`GenerationSettings::spare_candidates`]) the dropped ones are here too.
    pub candidates: Vec<Candidate>,
    /// Index of the valid candidate closest to the sketch; `None` when none is valid.
    pub chosen: Option<usize>,
    /// Decode steps the job's candidates took from the first joining to the job's end
    /// ([`crate::models::Added::steps`]).
    pub steps: usize,
}

impl Outcome {
    /// The chosen candidate, if any is valid.
    pub fn best(&self) -> Option<&Candidate> {
        self.chosen.and_then(|i| self.candidates.get(i))
    }

    /// Candidate 0: the single-sample result.
    pub fn first(&self) -> Option<&Candidate> {
        self.candidates.first()
    }
}

/// The addition request of `job` under `settings`.
pub fn add_request(job: &Job, settings: &GenerationSettings) -> AddRequest {
    AddRequest {
        kept: job.kept.clone(),
        strokes: job.strokes.clone(),
        camera: job.camera,
        candidates: (0..settings.seeds())
            .map(|c| settings.sampling(job.seed, c))
            .collect(),
        enough: settings.candidates,
        use_speculator: settings.use_speculator,
        max_faces: settings.max_faces,
        // An addition is only asked for with non-empty new strokes (paper Sec. 3.1), so an
        // empty result is never right: require at least one triangle (3 vertices).
        min_new_tokens: MIN_NEW_TOKENS,
        hold: settings.hold,
    }
}

/// Generates every job with `settings` (candidates, sampling, speculator) through `adder`,
/// reranks each job's candidates, and returns the outcomes in job order with the decoding
/// totals. `on_face` sees every face as it is generated.
pub fn generate_jobs(
    adder: &dyn Adder,
    jobs: &[Job],
    settings: &GenerationSettings,
    cancel: &CancelToken,
    on_face: &mut (dyn FnMut(FaceEvent) + Send),
) -> Result<(Vec<Outcome>, DecodeStats), PipelineError> {
    settings.validate()?;
    let size = adder.image_size();
    for job in jobs {
        let (w, h) = job.strokes.dimensions();
        if w != size || h != size {
            return Err(PipelineError::invalid(
                "sketch",
                format!("is {w}x{h}, the model reads {size}x{size}"),
            ));
        }
    }
    let requests: Vec<AddRequest> = jobs.iter().map(|j| add_request(j, settings)).collect();
    let added = adder
        .add_batch(&requests, cancel, on_face)
        .map_err(PipelineError::Addition)?;
    let stats = added.first().map(|a| a.stats).unwrap_or_default();
    // Scoring renders every candidate: independent work, spread over the cores.
    let outcomes = jobs
        .par_iter()
        .zip(added.into_par_iter())
        .map(|(job, a)| {
            rerank(job, a.candidates, size, settings.rerank).map(|o| Outcome {
                steps: a.steps,
                ..o
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((outcomes, stats))
}

/// Decodes, merges and scores a job's candidates and picks the best under `rule`.
pub fn rerank(
    job: &Job,
    candidates: Vec<CandidateTokens>,
    size: u32,
    rule: Rerank,
) -> Result<Outcome, PipelineError> {
    let target = SketchTarget::new(job.strokes.all());
    // Sampled once for every candidate.
    let neighbours = Neighbours::new(&job.neighbours);
    // Each candidate renders and measures on its own: a request alone uses every core.
    let candidates = candidates
        .into_par_iter()
        .map(|d| {
            // A dropped candidate's tokens end mid-mesh: it is no candidate.
            let added = tokenizer::detokenize(&d.tokens)
                .ok()
                .filter(|m| !m.is_empty() && !d.dropped);
            let merged = added.as_ref().map(|a| ops::merge(&job.kept, a));
            let sketch = merged
                .as_ref()
                .map(|m| target.score(m, &job.camera, size, &neighbours))
                .transpose()?;
            Ok(Candidate {
                tokens: d.tokens,
                finish: d.finish,
                dropped: d.dropped,
                steps: d.steps,
                added,
                merged,
                sketch,
            })
        })
        .collect::<Result<Vec<_>, PipelineError>>()?;
    let scores: Vec<Option<SketchMatch>> = candidates.iter().map(|c| c.sketch).collect();
    let chosen = rule.choose(&scores);
    Ok(Outcome {
        candidates,
        chosen,
        steps: 0,
    })
}
