//! Generation with sampled candidates reranked by sketch alignment (MeshPad's inference
//! recipe as the pilot measured it): for every job, `candidates` sequences are sampled with
//! distinct seeds, all jobs' candidates decode together through [`decode_all`], each valid
//! candidate is merged with the kept mesh, rendered in the job's view and compared with the
//! input strokes ([`SketchDistance`]), and the closest is chosen.

use std::sync::Arc;

use meshpad_engine::{AdditionModel, AdditionRequest, Backend, FinishReason};
use meshpad_mesh::{ops, tokenizer, QuantizedMesh};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use rayon::prelude::*;

use crate::decode::{decode_all, view_angles, DecodeStats};
use crate::error::EvalError;
use crate::metrics::SketchDistance;
use crate::render::edge_sketch;
use crate::settings::GenerationSettings;

/// Tokens of the smallest addition: one triangle, three vertices of three coordinates.
pub const MIN_NEW_TOKENS: usize = 9;

/// Sequences decoded together by default: enough rows per step to amortise the weight reads
/// on a CPU, few enough that the KV caches stay small.
pub const DEFAULT_MAX_BATCH: usize = 32;

/// One generation request: a sketch in a view, the mesh kept (empty for generation from
/// scratch) and a seed. The view both conditions the model and renders the candidates for
/// reranking.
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
        }
    }
}

/// One sampled candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Generated tokens.
    pub tokens: Vec<u16>,
    /// Why decoding stopped (`None`: the engine refused the request).
    pub finish: Option<FinishReason>,
    /// The generated part `M_r`, `None` when the tokens do not decode to a non-empty mesh
    /// (an invalid output).
    pub added: Option<QuantizedMesh>,
    /// `merge(M_k, added)`, `None` when invalid.
    pub merged: Option<QuantizedMesh>,
    /// 2D Chamfer x1e-3 between the input strokes and the edge map of `merged` in the job's
    /// view; `None` when invalid.
    pub sketch_cd_1e3: Option<f64>,
}

impl Candidate {
    /// Whether the candidate decoded to a non-empty mesh.
    pub fn is_valid(&self) -> bool {
        self.added.is_some()
    }
}

/// The candidates of one job and the one chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// In seed order: candidate 0 is what a one-candidate request gives.
    pub candidates: Vec<Candidate>,
    /// Index of the valid candidate closest to the sketch; `None` when none is valid.
    pub chosen: Option<usize>,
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

/// Generates every job with `settings` (candidates, sampling, speculator), decoding up to
/// `max_batch` sequences at once; outcomes come back in job order.
pub fn generate_jobs<B: Backend>(
    model: &Arc<AdditionModel<B>>,
    jobs: &[Job],
    settings: &GenerationSettings,
    max_batch: usize,
) -> Result<(Vec<Outcome>, DecodeStats), EvalError> {
    settings.validate()?;
    let size = model.config().image_size;
    let n = settings.candidates;
    let mut prepared = Vec::with_capacity(jobs.len());
    for job in jobs {
        let (w, h) = job.strokes.dimensions();
        if w as usize != size || h as usize != size {
            return Err(EvalError::InvalidSetting {
                name: "sketch",
                reason: format!("is {w}x{h}, the model reads {size}x{size}"),
            });
        }
        prepared.push((
            job.strokes.to_model_input(),
            tokenizer::tokenize(&job.kept).tokens,
        ));
    }
    let (decoded, stats) = decode_all(
        model,
        jobs.len() * n,
        |i| {
            let (j, c) = (i / n, i % n);
            let (sketch, kept) = &prepared[j];
            AdditionRequest {
                sketch: sketch.clone(),
                // The model is conditioned on the view the sketch was drawn in.
                view: Some(view_angles(&jobs[j].camera)),
                kept: kept.clone(),
                sampling: settings.sampling(jobs[j].seed, c),
                use_speculator: settings.use_speculator,
                max_faces: settings.max_faces,
                // An addition is only asked for with non-empty new strokes (paper Sec. 3.1), so
                // an empty result is never right: require at least one triangle (3 vertices).
                min_new_tokens: MIN_NEW_TOKENS,
            }
        },
        max_batch,
    );
    // Scoring renders every candidate: independent work, spread over the cores.
    let outcomes = jobs
        .par_iter()
        .enumerate()
        .map(|(j, job)| {
            let input = SketchDistance::new(&job.strokes.all());
            let candidates = decoded[j * n..(j + 1) * n]
                .iter()
                .map(|d| {
                    let added = tokenizer::detokenize(&d.tokens)
                        .ok()
                        .filter(|m| !m.is_empty());
                    let merged = added.as_ref().map(|a| ops::merge(&job.kept, a));
                    let sketch_cd_1e3 = match &merged {
                        Some(m) => {
                            let edges = edge_sketch(m, &job.camera, size as u32)?;
                            Some(input.chamfer_1e3(&SketchDistance::new(&edges)))
                        }
                        None => None,
                    };
                    Ok(Candidate {
                        tokens: d.tokens.clone(),
                        finish: d.finish,
                        added,
                        merged,
                        sketch_cd_1e3,
                    })
                })
                .collect::<Result<Vec<_>, EvalError>>()?;
            let chosen = candidates
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.sketch_cd_1e3.map(|d| (i, d)))
                // Ties go to the lower seed index, so the choice is deterministic.
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
                .map(|(i, _)| i);
            Ok(Outcome { candidates, chosen })
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    Ok((outcomes, stats))
}
