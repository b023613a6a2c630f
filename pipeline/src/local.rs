//! The in-process [`Deleter`] and [`Adder`]: the engine's models in this process, and finding
//! the shipped model directories (`models/addition`, `models/deletion`).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use meshpad_engine::{
    decode_groups, AdditionModel, AdditionRequest, Backend, BatchOptions, CancelToken,
    DeletionModel, DeletionRule, Group, PartRule, RuleKind, ViewAngles,
};
use meshpad_mesh::tokenizer;
use meshpad_sketch::{mesh_vertex_features, Camera};
use rayon::prelude::*;

use crate::constraint::sketch_constraint;
use crate::error::{ModelError, PipelineError};
use crate::models::{AddRequest, Added, CandidateTokens, DeleteRequest, Deleter, Deletion};
use crate::models::{Adder, FaceEvent};
use crate::settings::SHIPPED_PART_RULE;

/// Sub-directory of the addition model.
pub const ADDITION_DIR: &str = "addition";
/// Sub-directory of the deletion model.
pub const DELETION_DIR: &str = "deletion";
/// Sub-directory of the shipped library ([`crate::library`]).
pub const LIBRARY_DIR: &str = "library";

/// Sequences decoded together by default: enough rows per step to amortise the weight reads
/// on a CPU, few enough that the KV caches stay small.
pub const DEFAULT_MAX_BATCH: usize = 32;

/// The models directory used when none is given: `./models` when the working directory has
/// one, else the repository's `models/` (the one this binary was built from).
pub fn default_models_dir() -> PathBuf {
    let local = PathBuf::from("models");
    if local.join(ADDITION_DIR).join("config.json").is_file() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("models")
}

/// Whether `models` holds both models (a `config.json` in each sub-directory).
pub fn models_present(models: &Path) -> bool {
    [ADDITION_DIR, DELETION_DIR]
        .iter()
        .all(|d| models.join(d).join("config.json").is_file())
}

fn check_dir(dir: &Path) -> Result<(), PipelineError> {
    if dir.join("config.json").is_file() {
        Ok(())
    } else {
        Err(PipelineError::MissingModel {
            dir: dir.to_owned(),
        })
    }
}

/// Loads `models/addition`.
pub fn load_addition<B: Backend>(
    models: &Path,
    backend: Arc<B>,
) -> Result<Arc<AdditionModel<B>>, PipelineError> {
    let dir = models.join(ADDITION_DIR);
    check_dir(&dir)?;
    AdditionModel::load(&dir, backend)
        .map(Arc::new)
        .map_err(|source| PipelineError::Load { dir, source })
}

/// The shipped library's file under a models directory (`models/library/library.safetensors`).
pub fn default_library_path(models: &Path) -> std::path::PathBuf {
    models
        .join(LIBRARY_DIR)
        .join(crate::library::file::LIBRARY_FILE)
}

/// Loads the library at `path`, or the models directory's ([`default_library_path`]) when
/// `path` is `None`. Without a library file there (and none asked for) there is `None`: no
/// library candidates, and the neighbours rule falls back to the stroke Chamfer. A file asked
/// for that is missing, or any that is broken, is an error.
pub fn load_library(
    models: &Path,
    path: Option<&Path>,
) -> Result<Option<Arc<crate::Library>>, PipelineError> {
    let (path, explicit) = match path {
        Some(p) => (p.to_path_buf(), true),
        None => (default_library_path(models), false),
    };
    if !explicit && !path.is_file() {
        return Ok(None);
    }
    crate::Library::load(&path).map(|l| Some(Arc::new(l)))
}

/// Loads `models/deletion`.
pub fn load_deletion<B: Backend>(
    models: &Path,
    backend: Arc<B>,
) -> Result<DeletionModel<B>, PipelineError> {
    let dir = models.join(DELETION_DIR);
    check_dir(&dir)?;
    DeletionModel::load(&dir, backend).map_err(|source| PipelineError::Load { dir, source })
}

/// The engine's view of a sketch camera: its azimuth and elevation in degrees.
pub fn view_angles(camera: &Camera) -> ViewAngles {
    ViewAngles {
        azimuth_deg: camera.azimuth_deg(),
        elevation_deg: camera.elevation_deg(),
    }
}

/// The deletion model in this process, with the parameters of each deletion rule: eq. 1 at the
/// model's `delete_threshold`, the part rule at [`SHIPPED_PART_RULE`] unless told otherwise.
#[derive(Debug)]
pub struct LocalDeleter<B: Backend> {
    // The model's scratch buffers are reused across calls; one call runs at a time.
    model: Mutex<DeletionModel<B>>,
    image_size: u32,
    vertex_threshold: f32,
    part: PartRule,
}

impl<B: Backend> LocalDeleter<B> {
    /// Wraps a loaded model.
    pub fn new(model: DeletionModel<B>) -> Self {
        let image_size = model.config().image_size as u32;
        LocalDeleter {
            vertex_threshold: model.config().delete_threshold,
            model: Mutex::new(model),
            image_size,
            part: SHIPPED_PART_RULE,
        }
    }

    /// The same deleter deciding [`RuleKind::Part`] requests with `part`.
    pub fn with_part_rule(self, part: PartRule) -> Self {
        Self { part, ..self }
    }

    /// The parameters a request's rule kind stands for.
    pub fn rule(&self, kind: RuleKind) -> DeletionRule {
        match kind {
            RuleKind::Vertex => DeletionRule::Vertex {
                threshold: self.vertex_threshold,
            },
            RuleKind::Part => DeletionRule::Part(self.part),
        }
    }
}

impl<B: Backend + Send + Sync> Deleter for LocalDeleter<B>
where
    DeletionModel<B>: Send,
{
    fn image_size(&self) -> u32 {
        self.image_size
    }

    fn delete(
        &self,
        req: &DeleteRequest<'_>,
        cancel: &CancelToken,
    ) -> Result<Deletion, ModelError> {
        if cancel.is_cancelled() {
            return Err(ModelError::Cancelled);
        }
        let tokens = tokenizer::tokenize(req.mesh);
        // The vertex features project the mesh into the sketch (engine/MODEL_SPEC.md 2.3).
        let counts = mesh_vertex_features(req.strokes, &req.camera, req.mesh, &tokens.tokens)
            .map_err(|e| ModelError::Rejected(e.to_string()))?;
        let model = self.model.lock().unwrap_or_else(PoisonError::into_inner);
        let mask = model.faces_to_delete(
            &req.strokes.to_model_input(),
            Some(view_angles(&req.camera)),
            req.mesh,
            &tokens,
            Some(&counts),
            Some(self.rule(req.rule)),
        )?;
        Ok(Deletion {
            vertex_prob: mask.vertex_prob,
            vertex_hidden: mask.vertex_hidden,
            vertex_deleted: mask.vertex_deleted,
            face_deleted: mask.face_deleted,
        })
    }
}

/// The addition model in this process: every candidate of every request of a batch decodes
/// together through the engine's continuous batching.
#[derive(Debug)]
pub struct LocalAdder<B: Backend> {
    model: Arc<AdditionModel<B>>,
    max_batch: usize,
    share_prefixes: bool,
}

impl<B: Backend> LocalAdder<B> {
    /// Wraps a loaded model, decoding up to `max_batch` sequences at once.
    pub fn new(model: Arc<AdditionModel<B>>, max_batch: usize) -> Self {
        LocalAdder {
            model,
            max_batch: max_batch.max(1),
            share_prefixes: true,
        }
    }

    /// The same adder with the candidates of a request prefilling their shared prefix once
    /// (the default) or each its own copy ([`BatchOptions::share_prefixes`]; the tokens
    /// are the same either way, only the time differs).
    pub fn with_prefix_sharing(mut self, on: bool) -> Self {
        self.share_prefixes = on;
        self
    }

    /// The model.
    pub fn model(&self) -> &Arc<AdditionModel<B>> {
        &self.model
    }
}

impl<B: Backend + Send + Sync> Adder for LocalAdder<B>
where
    AdditionModel<B>: Send + Sync,
{
    fn image_size(&self) -> u32 {
        self.model.config().image_size as u32
    }

    fn add_batch(
        &self,
        requests: &[AddRequest],
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<Vec<Added>, ModelError> {
        // Flatten (request, candidate) pairs; request i's candidates are contiguous.
        let index: Vec<(usize, usize)> = requests
            .iter()
            .enumerate()
            .flat_map(|(r, req)| (0..req.candidates.len()).map(move |c| (r, c)))
            .collect();
        // A constraint projects the whole grid: the requests' are built in parallel.
        let prepared: Vec<_> = requests
            .par_iter()
            .map(|req| {
                (
                    req.strokes.to_model_input(),
                    tokenizer::tokenize(&req.kept).tokens,
                    sketch_constraint(&req.strokes, &req.camera, req.hold),
                )
            })
            .collect();
        // A request's candidates are one group: it is done when `enough` of them are.
        let groups: Vec<Group> = requests
            .iter()
            .map(|r| Group {
                members: r.candidates.len(),
                enough: r.enough,
            })
            .collect();
        let (decoded, stats) = decode_groups(
            &self.model,
            &groups,
            |i| {
                let (r, c) = index[i];
                let req = &requests[r];
                let (sketch, kept, constraint) = &prepared[r];
                AdditionRequest {
                    sketch: sketch.clone(),
                    // The model is conditioned on the view the sketch was drawn in.
                    view: Some(view_angles(&req.camera)),
                    kept: kept.clone(),
                    sampling: req.candidates[c],
                    use_speculator: req.use_speculator,
                    max_faces: req.max_faces,
                    min_new_tokens: req.min_new_tokens,
                    constraint: constraint.clone(),
                }
            },
            BatchOptions {
                max_batch: self.max_batch,
                share_prefixes: self.share_prefixes,
            },
            cancel,
            |i, ev| {
                if let Some(face) = ev.face {
                    let (request, candidate) = index[i];
                    on_face(FaceEvent {
                        request,
                        candidate,
                        face,
                    });
                }
            },
        );
        if cancel.is_cancelled() {
            return Err(ModelError::Cancelled);
        }
        let mut out: Vec<Added> = requests
            .iter()
            .map(|r| Added {
                candidates: Vec::with_capacity(r.candidates.len()),
                steps: 0,
                stats,
            })
            .collect();
        let mut spans: Vec<Option<std::ops::Range<usize>>> = vec![None; requests.len()];
        for (d, &(r, _)) in decoded.iter().zip(&index) {
            if !d.steps.is_empty() {
                let s = spans[r].get_or_insert(d.steps.clone());
                *s = s.start.min(d.steps.start)..s.end.max(d.steps.end);
            }
        }
        for (a, s) in out.iter_mut().zip(spans) {
            a.steps = s.map_or(0, |s| s.len());
        }
        for (d, &(r, _)) in decoded.into_iter().zip(&index) {
            // A request the engine refuses for every candidate is a malformed request; a
            // single refused candidate among valid ones cannot happen (they share inputs).
            if let Some(e) = d.error {
                return Err(e.into());
            }
            out[r].candidates.push(CandidateTokens {
                tokens: d.tokens,
                finish: d.finish,
                dropped: d.dropped,
                steps: d.steps.len(),
            });
        }
        Ok(out)
    }
}
