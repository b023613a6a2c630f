//! The operations of the paper (Sec. 3), written once against [`Deleter`] and [`Adder`]:
//! generate, edit (diff, delete, add), add and delete with an explicit stroke split, import,
//! and sequences of edits.

use std::sync::Arc;
use std::time::Instant;

use meshpad_engine::{CancelToken, RuleKind};
use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_sketch::diff::{diff_with, DiffOptions};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use serde::Serialize;

use crate::assemble::{assemble, Assembled};
use crate::error::PipelineError;
use crate::frame::{Frame, ModelCopy};
use crate::input::{check_grid, check_mesh, check_mesh_size};
use crate::library::{Library, LibraryCandidate};
use crate::models::{Adder, DeleteRequest, Deleter, FaceEvent};
use crate::prior::ShapePrior;
use crate::recipe::{generate_jobs, Job};
use crate::render::mesh_sketch;
use crate::settings::GenerationSettings;
use crate::source::{library_wins, LibraryPick, Source, Sources};

/// Which frame result meshes are returned in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputFrame {
    /// The client's own coordinates: kept vertices exactly as given, new ones mapped back.
    #[default]
    Client,
    /// The unit-cube frame the models saw (the input mesh centred and scaled to extent 1);
    /// generated vertices are exactly their grid bins' centres there.
    Normalized,
}

/// Per-request generation options; unset ones come from the shipped settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Options {
    /// Seed of the first candidate.
    pub seed: u64,
    /// Candidates sampled and reranked.
    pub candidates: Option<usize>,
    /// The face budget of what is added.
    pub max_faces: Option<usize>,
    /// The frame of the result.
    pub frame: OutputFrame,
    /// How the deletion's probabilities become deleted faces.
    pub deletion_rule: Option<RuleKind>,
    /// Where a generation's candidates may come from.
    pub sources: Option<Sources>,
}

/// The time one stage of a request took.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stage {
    /// `diff`, `deletion`, `addition`, `assemble`, `sketch`, ...
    pub name: String,
    /// Milliseconds of wall time.
    pub ms: f64,
}

/// Stage timings in the order the stages ran.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Timings {
    /// The stages.
    pub stages: Vec<Stage>,
}

impl Timings {
    fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        self.stages.push(Stage {
            name: name.to_owned(),
            ms: t.elapsed().as_secs_f64() * 1000.0,
        });
        out
    }

    /// The stages on one line: `diff 0 ms, deletion 42 ms, ...`.
    pub fn summary(&self) -> String {
        let parts: Vec<String> = self
            .stages
            .iter()
            .map(|s| format!("{} {:.0} ms", s.name, s.ms))
            .collect();
        parts.join(", ")
    }

    /// Milliseconds of all stages.
    pub fn total_ms(&self) -> f64 {
        self.stages.iter().map(|s| s.ms).sum()
    }
}

/// Counts describing a result.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Stats {
    /// Faces of the input mesh.
    pub faces_in: usize,
    /// Input faces the deletion removed.
    pub faces_removed: usize,
    /// Faces generated and added.
    pub faces_added: usize,
    /// Faces of the result.
    pub faces: usize,
    /// Vertices of the result.
    pub vertices: usize,
    /// Erased stroke pixels the diff found (model resolution).
    pub erased_px: usize,
    /// Added stroke pixels the diff found.
    pub added_px: usize,
    /// Tokens generated over all candidates.
    pub tokens: usize,
    /// Candidates run to their ends and scored (0 when nothing was added); with spare seeds,
    /// those dropped unfinished are not counted.
    pub candidates: usize,
    /// Candidates that decoded to a mesh.
    pub valid_candidates: usize,
    /// Index of the chosen candidate.
    pub chosen: Option<usize>,
    /// Sketch Chamfer x1e-3 of the chosen candidate against its strokes.
    pub sketch_cd_1e3: Option<f64>,
    /// Milliseconds to the first generated face.
    pub first_face_ms: Option<f64>,
}

/// The result of any operation: the new mesh, what changed, and the sketch for the next edit.
#[derive(Debug, Clone, PartialEq)]
pub struct EditOutcome {
    /// The new mesh: the input's remaining faces first, in their order and winding, then the
    /// generated faces.
    pub mesh: Mesh,
    /// Input faces removed, ascending.
    pub removed_faces: Vec<u32>,
    /// `mesh.faces()[..kept_faces]` are the input's remaining faces.
    pub kept_faces: usize,
    /// For each input vertex, its index in `mesh` (`None`: removed with its faces).
    pub vertex_map: Vec<Option<u32>>,
    /// Deletion probability of each input vertex (empty when no deletion ran; 0 for a
    /// vertex the models could not see because its faces collapse on the grid).
    pub vertex_delete_prob: Vec<f32>,
    /// The sketch of `mesh` in the request's view, ready to be the next edit's old sketch.
    pub sketch: Bitmap,
    /// The view of `sketch`.
    pub camera: Camera,
    /// Counts.
    pub stats: Stats,
    /// Stage timings.
    pub timings: Timings,
    /// Where the new geometry came from (`None`: nothing was added).
    pub source: Option<Source>,
    /// The library item the result was made from, when it was.
    pub library_item: Option<LibraryPick>,
}

impl EditOutcome {
    /// The regenerated sketch as PNG bytes (black strokes on white).
    pub fn sketch_png(&self) -> Vec<u8> {
        StrokeSet::keep_only(self.sketch.clone()).to_png()
    }
}

/// An imported mesh and its sketch.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The mesh as the file has it (or normalised, if asked).
    pub mesh: Mesh,
    /// Its sketch in the requested view.
    pub sketch: Bitmap,
    /// Faces left on the grid after clean-up (what the models will see).
    pub grid_faces: usize,
}

/// What an edit does to a mesh: strokes to delete with and strokes to add with, both at the
/// models' resolution (`keep` the black strokes, `edit` the red ones).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Change {
    /// Deletion input: remaining strokes and erased strokes.
    pub delete: Option<StrokeSet>,
    /// Addition input: kept strokes and new strokes.
    pub add: Option<StrokeSet>,
}

/// One step of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// A new mesh from a sketch, replacing the current one.
    Generate {
        /// The sketch (all strokes are new strokes).
        sketch: StrokeSet,
    },
    /// The user's edited sketch; the old one is the current mesh's sketch in the step's view
    /// unless given.
    Edit {
        /// The sketch before the edit (`None`: regenerated from the current mesh).
        old: Option<Bitmap>,
        /// The sketch after the edit.
        new: Bitmap,
    },
    /// Addition with an explicit split (black kept, red new).
    Add {
        /// The strokes.
        strokes: StrokeSet,
    },
    /// Deletion with an explicit split (black remaining, red erased).
    Delete {
        /// The strokes.
        strokes: StrokeSet,
    },
}

/// A step with its view and options.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceStep {
    /// What to do.
    pub step: Step,
    /// The view the sketches are in.
    pub camera: Camera,
    /// Seed, candidates, face budget, frame.
    pub options: Options,
}

/// Where a sequence stands between steps: the current mesh and the sketch regenerated by the
/// last step (an edit without an old sketch reads it when the view is the same).
#[derive(Debug, Clone, Default)]
pub struct SequenceState {
    /// The current mesh.
    pub mesh: Mesh,
    /// The last step's view and regenerated sketch.
    pub last_sketch: Option<(Camera, Bitmap)>,
}

impl SequenceState {
    /// A sequence starting from `mesh` (empty: from nothing).
    pub fn new(mesh: Mesh) -> SequenceState {
        SequenceState {
            mesh,
            last_sketch: None,
        }
    }
}

/// The pipeline: the shipped recipe over a deleter and an adder. Holds no state between
/// calls; cheap to share.
#[derive(Clone)]
pub struct Pipeline {
    deleter: Arc<dyn Deleter>,
    adder: Arc<dyn Adder>,
    library: Option<Arc<Library>>,
    settings: GenerationSettings,
    diff: DiffOptions,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline")
            .field("settings", &self.settings)
            .field("image_size", &self.image_size())
            .field("library_items", &self.library.as_ref().map(|l| l.len()))
            .finish_non_exhaustive()
    }
}

impl Pipeline {
    /// A pipeline with the shipped settings. The two models must read sketches of one size.
    pub fn new(
        deleter: Arc<dyn Deleter>,
        adder: Arc<dyn Adder>,
    ) -> Result<Pipeline, PipelineError> {
        if deleter.image_size() != adder.image_size() {
            return Err(PipelineError::invalid(
                "models",
                format!(
                    "the deletion model reads {} px sketches, the addition model {} px",
                    deleter.image_size(),
                    adder.image_size()
                ),
            ));
        }
        Ok(Pipeline {
            deleter,
            adder,
            library: None,
            settings: GenerationSettings::shipped_default(),
            diff: DiffOptions::default(),
        })
    }

    /// The same pipeline with a library: its fitted items are candidates of every
    /// generation, and its shape prior is what [`crate::Rerank::Neighbours`] (the shipped
    /// rule) reads; without one there are only the model's candidates and that rule falls back
    /// to the stroke Chamfer.
    pub fn with_library(mut self, library: Option<Arc<Library>>) -> Pipeline {
        self.library = library;
        self
    }

    /// The library, if the pipeline has one.
    pub fn library(&self) -> Option<&Arc<Library>> {
        self.library.as_ref()
    }

    /// The library's shape prior, if the pipeline has a library.
    pub fn prior(&self) -> Option<&ShapePrior> {
        self.library.as_deref().map(Library::prior)
    }

    /// The same pipeline with other default settings.
    pub fn with_settings(mut self, settings: GenerationSettings) -> Pipeline {
        self.settings = settings;
        self
    }

    /// The side of the square sketches the models read; inputs are read at this size.
    pub fn image_size(&self) -> u32 {
        self.adder.image_size()
    }

    /// The default settings.
    pub fn settings(&self) -> &GenerationSettings {
        &self.settings
    }

    fn settings_for(&self, o: &Options) -> Result<GenerationSettings, PipelineError> {
        let mut s = self.settings;
        if let Some(c) = o.candidates {
            s = s.with_candidates(c);
        }
        if let Some(m) = o.max_faces {
            s = s.with_max_faces(m);
        }
        if let Some(r) = o.deletion_rule {
            s = s.with_deletion_rule(r);
        }
        if let Some(src) = o.sources {
            s = s.with_sources(src);
        }
        s.validate()?;
        Ok(s)
    }

    fn check_strokes(&self, s: &StrokeSet, field: &'static str) -> Result<(), PipelineError> {
        let size = self.image_size();
        if s.dimensions() != (size, size) {
            return Err(PipelineError::invalid(
                field,
                format!(
                    "is {}x{}, the models read {size}x{size}",
                    s.dimensions().0,
                    s.dimensions().1
                ),
            ));
        }
        Ok(())
    }

    /// Generate: a mesh from a sketch (every stroke is new), `candidates` sampled and
    /// reranked; the result is in the unit-cube frame.
    pub fn generate(
        &self,
        sketch: &StrokeSet,
        camera: Camera,
        options: &Options,
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        self.check_strokes(sketch, "sketch")?;
        if sketch.all().is_empty() {
            return Err(PipelineError::invalid(
                "sketch",
                "the sketch has no strokes",
            ));
        }
        let job = Job::scratch(sketch, camera, options.seed);
        let change = Change {
            delete: None,
            add: Some(job.strokes),
        };
        self.apply(&Mesh::default(), camera, &change, options, cancel, on_face)
    }

    /// Edit: the diff of `old` and `new` (both in `camera`'s view of `mesh`) gives the erased
    /// and the added strokes; erased strokes delete, then added strokes add to what remains.
    /// No difference returns `mesh` unchanged.
    #[allow(clippy::too_many_arguments)]
    pub fn edit(
        &self,
        mesh: &Mesh,
        camera: Camera,
        old: &Bitmap,
        new: &Bitmap,
        options: &Options,
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        let size = self.image_size();
        for (b, field) in [(old, "old_sketch"), (new, "new_sketch")] {
            if (b.width(), b.height()) != (size, size) {
                return Err(PipelineError::invalid(
                    field,
                    format!(
                        "is {}x{}, the models read {size}x{size}",
                        b.width(),
                        b.height()
                    ),
                ));
            }
        }
        let t = Instant::now();
        let d = diff_with(old, new, &self.diff);
        let diff_ms = t.elapsed().as_secs_f64() * 1000.0;
        let change = Change {
            delete: (!d.erased.is_empty() && !mesh.is_empty()).then(|| d.deletion_strokes()),
            add: (!d.added.is_empty()).then(|| d.addition_strokes()),
        };
        let mut out = self.apply(mesh, camera, &change, options, cancel, on_face)?;
        out.timings.stages.insert(
            0,
            Stage {
                name: "diff".to_owned(),
                ms: diff_ms,
            },
        );
        out.stats.erased_px = d.erased.count();
        out.stats.added_px = d.added.count();
        Ok(out)
    }

    /// Add with an explicit split: black strokes are kept (`I_k`), red strokes new (`I_r`).
    pub fn add(
        &self,
        mesh: &Mesh,
        camera: Camera,
        strokes: &StrokeSet,
        options: &Options,
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        self.check_split(strokes, "new")?;
        let change = Change {
            delete: None,
            add: Some(strokes.clone()),
        };
        self.apply(mesh, camera, &change, options, cancel, on_face)
    }

    /// Delete with an explicit split: black strokes remain (`I_k`), red strokes are erased
    /// (`I_r`).
    pub fn delete(
        &self,
        mesh: &Mesh,
        camera: Camera,
        strokes: &StrokeSet,
        options: &Options,
        cancel: &CancelToken,
    ) -> Result<EditOutcome, PipelineError> {
        self.check_split(strokes, "erased")?;
        if mesh.is_empty() {
            return Err(PipelineError::invalid(
                "mesh",
                "the mesh has no faces to delete",
            ));
        }
        let change = Change {
            delete: Some(strokes.clone()),
            add: None,
        };
        self.apply(mesh, camera, &change, options, cancel, &mut |_| {})
    }

    /// An explicit split must be at the models' size and have red (`what`) strokes.
    fn check_split(&self, strokes: &StrokeSet, what: &str) -> Result<(), PipelineError> {
        self.check_strokes(strokes, "sketch")?;
        if strokes.edit.is_empty() {
            return Err(PipelineError::invalid(
                "sketch",
                format!("no red ({what}) strokes: nothing to do"),
            ));
        }
        Ok(())
    }

    /// Import: a mesh file's mesh and its sketch in `camera`'s view.
    pub fn import(
        &self,
        mesh: Mesh,
        camera: Camera,
        frame: OutputFrame,
    ) -> Result<Imported, PipelineError> {
        check_mesh(&mesh, "mesh")?;
        let sketch = mesh_sketch(&mesh, &camera, self.image_size())?;
        let grid_faces = QuantizedMesh::from_mesh(&mesh).faces().len();
        let mesh = match frame {
            OutputFrame::Client => mesh,
            OutputFrame::Normalized => mesh.normalized(),
        };
        Ok(Imported {
            mesh,
            sketch,
            grid_faces,
        })
    }

    /// The sketch of `mesh` in `camera`'s view, as an edit reads it.
    pub fn render_sketch(&self, mesh: &Mesh, camera: Camera) -> Result<Bitmap, PipelineError> {
        check_mesh(mesh, "mesh")?;
        mesh_sketch(mesh, &camera, self.image_size())
    }

    /// Applies `steps` in order from `start` (empty: from nothing); each step's result is the
    /// next step's mesh, and its regenerated sketch the next edit's old sketch. `on_step`
    /// sees each result as it is made; a failing step stops the sequence with its index.
    pub fn sequence(
        &self,
        start: &Mesh,
        steps: &[SequenceStep],
        cancel: &CancelToken,
        on_step: &mut dyn FnMut(usize, &EditOutcome),
    ) -> Result<Vec<EditOutcome>, (usize, PipelineError)> {
        let mut state = SequenceState::new(start.clone());
        let mut out: Vec<EditOutcome> = Vec::with_capacity(steps.len());
        for (i, s) in steps.iter().enumerate() {
            let r = self.step(&mut state, s, cancel).map_err(|e| (i, e))?;
            on_step(i, &r);
            out.push(r);
        }
        Ok(out)
    }

    /// Applies one step of a sequence to `state` (the current mesh and the last regenerated
    /// sketch) and returns its result; on error `state` is unchanged.
    pub fn step(
        &self,
        state: &mut SequenceState,
        s: &SequenceStep,
        cancel: &CancelToken,
    ) -> Result<EditOutcome, PipelineError> {
        let mesh = &state.mesh;
        let mut noop = |_: FaceEvent| {};
        let r = match &s.step {
            Step::Generate { sketch } => {
                self.generate(sketch, s.camera, &s.options, cancel, &mut noop)
            }
            Step::Edit { old, new } => {
                let old = match (old, &state.last_sketch) {
                    (Some(o), _) => Ok(o.clone()),
                    (None, Some((c, b))) if *c == s.camera => Ok(b.clone()),
                    (None, _) => self.render_sketch(mesh, s.camera),
                };
                old.and_then(|old| {
                    self.edit(mesh, s.camera, &old, new, &s.options, cancel, &mut noop)
                })
            }
            Step::Add { strokes } => {
                self.add(mesh, s.camera, strokes, &s.options, cancel, &mut noop)
            }
            Step::Delete { strokes } => self.delete(mesh, s.camera, strokes, &s.options, cancel),
        }?;
        state.mesh = r.mesh.clone();
        state.last_sketch = Some((r.camera, r.sketch.clone()));
        Ok(r)
    }

    /// Deletion (if `change.delete`), then addition on the remaining mesh (if
    /// `change.add`), both in the frame of `mesh`, the frame its sketches were drawn in.
    pub fn apply(
        &self,
        mesh: &Mesh,
        camera: Camera,
        change: &Change,
        options: &Options,
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        check_mesh_size(mesh, "mesh")?;
        let settings = self.settings_for(options)?;
        let mut timings = Timings::default();
        let mut stats = Stats {
            faces_in: mesh.faces().len(),
            ..Stats::default()
        };
        let frame = Frame::of(mesh);
        let nv = mesh.vertices().len();
        // The one quantized copy of the request: the deletion reads it, the addition reads
        // what the deletion keeps of it.
        let copy = timings.time("quantize", || ModelCopy::new(mesh, frame));
        check_grid(mesh, copy.grid(), "mesh")?;

        let mut removed = vec![false; mesh.faces().len()];
        let mut vertex_delete_prob = Vec::new();
        let mut kept_grid = None;
        if let Some(strokes) = change.delete.as_ref().filter(|_| !mesh.is_empty()) {
            self.check_strokes(strokes, "sketch")?;
            let deletion = timings.time("deletion", || {
                self.deleter.delete(
                    &DeleteRequest {
                        mesh: copy.grid(),
                        strokes,
                        camera,
                        rule: settings.deletion_rule,
                    },
                    cancel,
                )
            });
            let deletion = deletion.map_err(PipelineError::Deletion)?;
            let grid = copy.grid();
            let (n, nf) = (grid.vertices().len(), grid.faces().len());
            if deletion.vertex_deleted.len() != n
                || deletion.vertex_prob.len() != n
                || deletion.face_deleted.len() != nf
            {
                return Err(PipelineError::Deletion(crate::ModelError::Internal(
                    format!(
                        "{} vertex flags and {} face flags for {n} vertices and {nf} faces",
                        deletion.vertex_deleted.len(),
                        deletion.face_deleted.len()
                    ),
                )));
            }
            vertex_delete_prob = (0..nv as u32)
                .map(|v| {
                    copy.grid_vertex(v)
                        .map_or(0.0, |g| deletion.vertex_prob[g as usize])
                })
                .collect();
            removed = client_faces_removed(mesh, &copy, &deletion.face_deleted);
            let grid_keep: Vec<bool> = deletion.face_deleted.iter().map(|&d| !d).collect();
            kept_grid = Some(copy.grid().select_faces(&grid_keep));
        }
        let removed_faces: Vec<u32> = removed
            .iter()
            .enumerate()
            .filter(|(_, &r)| r)
            .map(|(i, _)| i as u32)
            .collect();
        stats.faces_removed = removed_faces.len();

        let mut added = None;
        let mut picked: Option<(LibraryCandidate, LibraryPick)> = None;
        if let Some(strokes) = &change.add {
            self.check_strokes(strokes, "sketch")?;
            let job = Job {
                strokes: strokes.clone(),
                camera,
                // The remaining mesh, in the same frame as the input (its sketch's frame).
                kept: kept_grid.unwrap_or_else(|| copy.grid().clone()),
                seed: options.seed,
                neighbours: Vec::new(),
            };
            let job = timings.time("prior", || job.with_prior(self.prior(), settings.rerank))?;
            // Library items are whole shapes: they are candidates of a generation from
            // nothing.
            let library = match (settings.sources, self.library.as_deref(), mesh.is_empty()) {
                (Sources::Model, ..) => None,
                (_, Some(l), true) => Some(l),
                (Sources::Library, None, _) => {
                    return Err(PipelineError::invalid(
                        "sampling.sources",
                        "library candidates were asked for, but no library is loaded",
                    ))
                }
                (Sources::Library, Some(_), false) => {
                    return Err(PipelineError::invalid(
                        "sampling.sources",
                        "library candidates are offered when generating from nothing, not when editing a mesh",
                    ))
                }
                (Sources::Both, ..) => None,
            };
            // The library's fit runs beside the model's decoding: behind the services the
            // decoding is another process's, and a request waits for the longer of the two.
            let size = self.image_size();
            let (library_best, decoded) = std::thread::scope(|scope| {
                let fit = library.map(|l| {
                    scope.spawn(|| {
                        let t = Instant::now();
                        (l.candidate_for(&job, size, &settings), t.elapsed())
                    })
                });
                let decoded = settings.sources.model().then(|| {
                    let t = Instant::now();
                    generate_jobs(
                        &*self.adder,
                        std::slice::from_ref(&job),
                        &settings,
                        cancel,
                        on_face,
                    )
                    .map(|r| (r, t.elapsed()))
                });
                let fitted = fit.map(|h| {
                    h.join().unwrap_or_else(|_| {
                        (
                            Err(PipelineError::invalid(
                                "library",
                                "the library's fit failed",
                            )),
                            std::time::Duration::ZERO,
                        )
                    })
                });
                (fitted, decoded)
            });
            let library_best = match library_best {
                Some((best, took)) => {
                    timings.stages.push(Stage {
                        name: "library".to_owned(),
                        ms: took.as_secs_f64() * 1000.0,
                    });
                    best?
                }
                None => None,
            };
            let mut model_best = None;
            if let Some(decoded) = decoded {
                let ((mut outcomes, decode), took) = decoded?;
                let ms = took.as_secs_f64() * 1000.0;
                let decode_ms = decode.seconds * 1000.0;
                timings.stages.push(Stage {
                    name: "addition".to_owned(),
                    ms: decode_ms.min(ms),
                });
                timings.stages.push(Stage {
                    name: "rerank".to_owned(),
                    ms: (ms - decode_ms).max(0.0),
                });
                let mut outcome = outcomes.pop().ok_or(PipelineError::NoValidCandidate {
                    candidates: settings.candidates,
                })?;
                stats.tokens = decode.tokens;
                stats.candidates = outcome.candidates.iter().filter(|c| !c.dropped).count();
                stats.valid_candidates = outcome.candidates.iter().filter(|c| c.is_valid()).count();
                stats.first_face_ms =
                    (decode.first_face_seconds > 0.0).then_some(decode.first_face_seconds * 1000.0);
                if let Some(chosen) = outcome.chosen {
                    stats.chosen = Some(chosen);
                    let c = outcome.candidates.swap_remove(chosen);
                    model_best = c.sketch.zip(c.added);
                }
            }
            if library_wins(
                model_best.as_ref().map(|(m, _)| m),
                library_best.as_ref().map(|(l, _)| l),
            ) {
                let item = library_best
                    .zip(library)
                    .and_then(|(best, l)| Some((l.items().get(best.1.index)?, best)));
                if let Some((item, (score, lc))) = item {
                    stats.sketch_cd_1e3 = Some(score.chamfer_1e3);
                    stats.chosen = None;
                    let pick = LibraryPick {
                        index: lc.index,
                        provenance: item.provenance.clone(),
                        placement: lc.fitted.placement,
                        fit: lc.fitted.score,
                        match_cd_1e3: lc.match_cd_1e3,
                    };
                    picked = Some((lc, pick));
                }
            } else if let Some((score, a)) = model_best {
                stats.sketch_cd_1e3 = Some(score.chamfer_1e3);
                added = Some(a);
            }
            if added.is_none() && picked.is_none() {
                return Err(PipelineError::NoValidCandidate {
                    candidates: settings.candidates,
                });
            }
        }

        let source = match (&added, &picked) {
            (Some(_), _) => Some(Source::Model),
            (None, Some(_)) => Some(Source::Library),
            (None, None) => None,
        };
        let Assembled {
            mesh: result,
            kept_faces,
            added_faces,
            vertex_map,
        } = match &picked {
            // A generation from nothing: the placed item at full precision is the result.
            Some((lc, _)) => timings.time("assemble", || {
                let (v, f) = lc.mesh.clone().into_parts();
                let faces = f.len();
                Mesh::new(v.into_iter().map(|p| frame.to_client(p)).collect(), f)
                    .map(|mesh| Assembled {
                        mesh,
                        kept_faces: 0,
                        added_faces: faces,
                        vertex_map: Vec::new(),
                    })
                    .map_err(|e| PipelineError::invalid("library item", e.to_string()))
            })?,
            None => timings.time("assemble", || {
                assemble(mesh, &removed, added.as_ref(), frame)
            }),
        };
        stats.faces_added = added_faces;
        stats.faces = result.faces().len();
        stats.vertices = result.vertices().len();
        let sketch = timings.time("sketch", || {
            mesh_sketch(&result, &camera, self.image_size())
        })?;
        let result = match options.frame {
            OutputFrame::Client => result,
            OutputFrame::Normalized => {
                let (v, f) = result.into_parts();
                Mesh::new(v.into_iter().map(|p| frame.to_model(p)).collect(), f)
                    .map_err(|e| PipelineError::invalid("mesh", e.to_string()))?
            }
        };
        Ok(EditOutcome {
            mesh: result,
            removed_faces,
            kept_faces,
            vertex_map,
            vertex_delete_prob,
            sketch,
            camera,
            stats,
            timings,
            source,
            library_item: picked.map(|(_, p)| p),
        })
    }
}

/// Which client faces go, from the grid faces the deletion removed: a client face goes with the
/// grid face it became (every client face on a grid face shares its bins, so the client faces
/// kept are exactly those of the grid faces kept). A client face that collapsed on the grid has
/// no grid face of its own; it goes when none of its vertices is on a kept grid face (it lay
/// inside what was removed).
fn client_faces_removed(mesh: &Mesh, copy: &ModelCopy, grid_removed: &[bool]) -> Vec<bool> {
    let grid = copy.grid();
    let key = |f: [u32; 3]| {
        let mut k = f;
        k.sort_unstable();
        k
    };
    let grid_face: std::collections::HashMap<[u32; 3], usize> = grid
        .faces()
        .iter()
        .enumerate()
        .map(|(i, &f)| (key(f), i))
        .collect();
    let mut on_kept = vec![false; grid.vertices().len()];
    for (f, &r) in grid.faces().iter().zip(grid_removed) {
        if !r {
            for &v in f {
                on_kept[v as usize] = true;
            }
        }
    }
    mesh.faces()
        .iter()
        .map(|f| {
            let g: Option<Vec<u32>> = f.iter().map(|&v| copy.grid_vertex(v)).collect();
            match g {
                Some(g) if g[0] != g[1] && g[1] != g[2] && g[0] != g[2] => {
                    match grid_face.get(&key([g[0], g[1], g[2]])) {
                        Some(&i) => grid_removed[i],
                        None => g.iter().all(|&v| !on_kept[v as usize]),
                    }
                }
                _ => {
                    let g: Vec<u32> = f.iter().filter_map(|&v| copy.grid_vertex(v)).collect();
                    !g.is_empty() && g.iter().all(|&v| !on_kept[v as usize])
                }
            }
        })
        .collect()
}
