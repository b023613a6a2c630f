//! The evaluation run behind `meshpad eval`: builds the test set (a test split, or a
//! directory of user meshes), runs the shipped settings and every ablation and baseline in the
//! same process, and assembles the [`Report`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use image::RgbImage;
use meshpad_data::sample::{EditSample, SampleConfig};
use meshpad_data::shapes::{novel, Category, Split};
use meshpad_engine::backend::cpu::KvPrecision;
use meshpad_engine::{CancelToken, CpuBackend, DecodeStats, DeletionRule, RuleKind};
use meshpad_mesh::metrics::{chamfer_1e3, topology, TopologyStats};
use meshpad_mesh::{io, QuantizedMesh};
use meshpad_pipeline::library::LibraryCandidate;
use meshpad_pipeline::local::DEFAULT_MAX_BATCH;
use meshpad_pipeline::rerank::SketchMatch;
use meshpad_pipeline::source::library_wins;
use meshpad_pipeline::{
    generate_jobs, GenerationSettings, Job, Library, LocalAdder, LocalDeleter, Outcome, ShapePrior,
};
use meshpad_sketch::Camera;
use rayon::prelude::*;

use crate::by_category::{per_category, DeletionPool};
use crate::deletion::{probe, study as deletion_study, sweep_rules, Study};
use crate::error::EvalError;
use crate::metrics::{
    chamfer_in_frame_1e3, coverage_outside_silhouette, kept_faces_preserved, Confusion, Mean,
    CD_SAMPLES, CD_SEED,
};
use crate::models::{load_addition, load_deletion, load_library};
use crate::render::shaded;
use crate::report::{
    gallery, write_report, EditRecord, GalleryRow, ImportFailure, Report, RunInfo, SampleRecord,
    Timings, TopologySummary, TopologyTable,
};
use crate::rerank_study::{study, CandidateRecord};
use crate::retrieval::{RetrievalIndex, Retrieved};
use crate::testset::{clean_config, editing_samples, scratch_items, ScratchItem};
use crate::user_meshes;

/// What the evaluation's samples come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// A split of the procedural corpus: [`Split::Test`] or [`Split::TestNovel`].
    Split(Split),
    /// Every importable mesh file under a directory ([`user_meshes`]): generation metrics
    /// only, since user meshes carry no edit to measure editing against.
    Meshes(PathBuf),
}

impl Source {
    /// The report's name for it: the split's name, or `meshes`.
    pub fn name(&self) -> &'static str {
        match self {
            Source::Split(s) => s.name(),
            Source::Meshes(_) => "meshes",
        }
    }
}

/// What to evaluate and how.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Directory holding `addition/` and `deletion/`.
    pub models: PathBuf,
    /// What the samples come from.
    pub source: Source,
    /// Generation samples (user meshes: meshes, five samples each).
    pub limit: usize,
    /// Editing samples for addition (`None`: `limit`). Addition CD over a few dozen samples
    /// moves by +-20% between models, so a stable figure wants more than generation needs.
    pub addition_limit: Option<usize>,
    /// Editing samples the deletion metrics pool (at least the addition ones): deletion is one
    /// forward pass per sample, so it affords a sample count whose F1 is not noise.
    pub deletion_limit: usize,
    /// The settings `cd_1e3` measures (normally [`GenerationSettings::shipped_default`]).
    pub settings: GenerationSettings,
    /// Training shapes in the retrieval index.
    pub retrieval_size: usize,
    /// Kernel and worker threads (0: one per core).
    pub threads: usize,
    /// KV-cache storage of the CPU backend.
    pub kv: KvPrecision,
    /// Seed of the test dataset.
    pub test_seed: u64,
    /// Seed of the training dataset the retrieval index is drawn from.
    pub train_seed: u64,
    /// Sequences decoded together.
    pub max_batch: usize,
    /// Rows of the gallery.
    pub gallery_rows: usize,
    /// Measure generation with the settings and the retrieval baseline only: no
    /// one-token-per-step ablation and no editing (their figures are null). For sweeps of
    /// decoding settings, where only generation changes.
    pub generation_only: bool,
    /// Also score the part rules of [`crate::deletion::sweep_rules`] (for tuning on val).
    pub deletion_sweep: bool,
    /// Editing samples erase whole parts of the shape (`SampleConfig::part_fraction` 1)
    /// instead of the corpus's volume crops: the edit an artist makes.
    pub part_edits: bool,
    /// The library file (`None`: the models directory's, when there is one): its items are
    /// the product's library candidates and its shapes the reranking's prior.
    pub library: Option<PathBuf>,
}

impl EvalConfig {
    /// Editing samples the addition metrics use.
    pub fn addition_samples(&self) -> usize {
        self.addition_limit.unwrap_or(self.limit)
    }

    /// Editing samples the deletion metrics pool: the addition ones first, at least
    /// `deletion_limit`.
    pub fn deletion_samples(&self) -> usize {
        self.deletion_limit.max(self.addition_samples())
    }

    /// The sample configuration of the editing samples: [`clean_config`], with part edits
    /// when [`EvalConfig::part_edits`] asks for them.
    fn edit_config(&self, image_size: u32, max_seq_len: usize) -> SampleConfig {
        SampleConfig {
            part_fraction: if self.part_edits { 1.0 } else { 0.0 },
            ..clean_config(image_size, max_seq_len)
        }
    }

    /// The defaults of `meshpad eval` for `models`.
    pub fn new(models: PathBuf) -> EvalConfig {
        EvalConfig {
            models,
            source: Source::Split(Split::Test),
            limit: 100,
            addition_limit: None,
            deletion_limit: 300,
            settings: GenerationSettings::shipped_default(),
            retrieval_size: 3000,
            threads: 0,
            kv: KvPrecision::default(),
            test_seed: 0,
            train_seed: 1,
            max_batch: DEFAULT_MAX_BATCH,
            gallery_rows: 6,
            generation_only: false,
            deletion_sweep: false,
            part_edits: false,
            library: None,
        }
    }
}

/// A finished evaluation: the report, the gallery and the output meshes.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// report.json's content.
    pub report: Report,
    /// gallery.png's content.
    pub gallery: RgbImage,
    /// Output meshes by file name relative to the report directory.
    pub meshes: Vec<(String, QuantizedMesh)>,
}

impl Evaluation {
    /// Writes report.json, report.md, gallery.png and `meshes/*.obj` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), EvalError> {
        write_report(dir, &self.report, &self.gallery)?;
        let meshes = dir.join("meshes");
        std::fs::create_dir_all(&meshes).map_err(|source| EvalError::Io {
            path: meshes,
            source,
        })?;
        for (name, mesh) in &self.meshes {
            io::export_path(&mesh.to_mesh(), &dir.join(name))?;
        }
        Ok(())
    }
}

fn cd(a: Option<&QuantizedMesh>, target: &QuantizedMesh) -> Option<f64> {
    chamfer_1e3(&a?.to_mesh(), &target.to_mesh(), CD_SAMPLES, CD_SEED).ok()
}

fn topo(meshes: impl Iterator<Item = Option<QuantizedMesh>>) -> TopologySummary {
    let meshes: Vec<QuantizedMesh> = meshes.flatten().collect();
    let stats: Vec<TopologyStats> = meshes.par_iter().map(|m| topology(&m.to_mesh())).collect();
    TopologySummary::of(&stats)
}

fn best_added(o: &Outcome) -> Option<&QuantizedMesh> {
    o.best().and_then(|c| c.added.as_ref())
}

fn first_added(o: &Outcome) -> Option<&QuantizedMesh> {
    o.first().and_then(|c| c.added.as_ref())
}

/// What each metric means, for the report.
fn method_notes(cfg: &EvalConfig) -> Vec<String> {
    let mut notes = vec![match &cfg.source {
        Source::Split(split) => format!(
            "Generation from scratch: {split} samples 0..{} (test seed {}), complete shape M_c, clean edge-map sketch (no augmentation) from evaluation view View::ALL[i % 5], all strokes in the new-stroke channel; the view's azimuth and elevation are the model's camera input (every request carries its sketch's view).",
            cfg.limit, cfg.test_seed
        ),
        Source::Meshes(dir) => format!(
            "Generation from scratch on user meshes: the first {} files under {} that import (sorted paths; OBJ, PLY, STL, OFF, glTF, GLB), each normalised to the unit cube and quantized on the 128-bin grid (QuantizedMesh::from_mesh, as the dataset does, without its per-axis scale jitter) and sketched clean (edge map, no augmentation) in each of the five evaluation views, all strokes in the new-stroke channel; category = the mesh's folder under the directory, or user. Files that do not import are listed in import_failures and skipped.",
            cfg.limit,
            dir.display()
        ),
    }];
    if cfg.source == Source::Split(Split::TestNovel) {
        let variants: Vec<String> = novel::HELD_OUT
            .iter()
            .map(|v| format!("{} {} [{}]", v.category, v.description, v.tags.join(" + ")))
            .collect();
        notes.push(format!(
            "test-novel: the test split's key-parameter band, but every shape has its category's held-out structural variant, which no train, val or test shape has (meshpad_data::shapes::novel): {}. Only an honest measure for models trained on shards generated with these variants held out.",
            variants.join("; ")
        ));
    }
    notes.extend([
        format!(
            "CD x1e-3: meshpad_mesh::metrics::chamfer_1e3 (both meshes normalised to the unit cube, {CD_SAMPLES} area-uniform points each, seed {CD_SEED}, mean L2 both ways, averaged)."
        ),
        "Invalid outputs (no candidate decodes to a non-empty mesh) are excluded from every CD and sketch-CD mean and counted in valid_fraction; they get no penalty value.".to_owned(),
        format!(
            "Settings (the shipped ones unless the command overrode them; see settings): the candidates of all samples decode together in the engine's DecodeBatch, each valid candidate is rendered in the input's view (CPU renderer, Canny edge map and coverage) and scored against the input strokes (meshpad_pipeline::rerank::SketchMatch), and the rule {} keeps one.",
            cfg.settings.rerank
        ),
        "Reranking study (rerank): every rule of meshpad_pipeline::Rerank applied to the first n candidates of this run, n = 1, 2, 4, ... (candidate i has the same seed at any count, so these are the choices of n-candidate runs), with the mean 3D CD of its choices, how often it beats or loses to candidate 0, and the mean within-sample Spearman correlation of its preference order with 3D CD; the oracle takes the candidate with the lowest 3D CD.".to_owned(),
        "Single sample: candidate 0 of the same run (seeded with the request seed, which is exactly what a one-candidate request samples).".to_owned(),
        "No speculator: the shipped settings (same candidates and seeds, same reranking) decoded one token per step.".to_owned(),
        "Sketch CD x1e-3: symmetric mean distance between the input stroke pixels and the output's edge-map pixels in the same view (exact Euclidean distance transforms), divided by the image side, x1000 (7.8 = one pixel at 128 px); an empty edge map against a non-empty sketch scores sqrt(2) x1000.".to_owned(),
        format!(
            "Retrieval: complete shapes of training samples 0..{} (training seed {}), rendered from each query's view; a 16x16 pooled L2 prefilter keeps 64, the lowest exact sketch CD wins; its M_c is scored like an output.",
            cfg.retrieval_size, cfg.train_seed
        ),
        "tokens/s: generated tokens of all candidates over the wall time of decoding (prefill included), batched.".to_owned(),
    ]);
    if let Source::Split(_) = cfg.source {
        notes.extend([
            format!(
                "Editing: the first test samples with a non-empty M_k, clean strokes in their own view. Addition: the first {} of them, the shipped settings with M_k as the kept prefix, reranked against all strokes; CD of the added part against M_r in the sample's own frame (no renormalisation, so misplacement counts), test seed as for generation; kept faces preserved = kept faces found with identical grid positions after ops::merge, over valid additions.",
                cfg.addition_samples()
            ),
            format!(
                "Deletion: the deletion model once per sample on (M, strokes, the sample's view, the vertex features of meshpad_sketch::mesh_vertex_features), on the first {} editing samples (the addition ones first); the headline figures are the {} rule's, and deletion_rules gives the vertex rule (paper eq. 1 at the config's threshold) and the part rule side by side on the same probabilities. A vertex is truly deleted when its tokens carry label 1 (a vertex of an M_r face); a face is truly deleted when it is an M_r face (face_f1_eq1 scores against eq. 1 on the true vertices instead, the face truth of earlier reports). Precision/recall/F1 pooled over samples. Opened edges: edges of the remaining faces that more than one face of M used and one remaining face uses; damage: the opened edges the true deletion does not open (mean per sample). Part accuracy: parts of M (faces joined through two-face edges) whose state (gone, kept, split) matches the truth's.",
                cfg.deletion_samples(),
                cfg.settings.deletion_rule
            ),
        ]);
    }
    notes.extend([
        "Per category: the same figures over each category's samples alone (deletion pooled per category).".to_owned(),
        "Topology: meshpad_mesh::metrics::topology of valid outputs, retrieved shapes and the test meshes M_c, averaged.".to_owned(),
    ]);
    notes
}

/// Why a generation-only run has no editing metrics.
const GENERATION_ONLY: &str = "generation-only run (--generation-only): editing and the one-token-per-step ablation were not measured";

/// Why a directory of user meshes has no editing metrics.
const NO_EDIT_TRUTH: &str = "user meshes carry no edit ground truth (kept part M_k, added part M_r, per-vertex deletion labels), which addition and deletion are scored against; only generation from scratch is measured";

/// Runs the evaluation; `progress` receives one line per phase.
pub fn evaluate(
    cfg: &EvalConfig,
    progress: &mut (dyn FnMut(&str) + Send),
) -> Result<Evaluation, EvalError> {
    cfg.settings.validate()?;
    thread_pool(cfg.threads)?.install(|| run(cfg, progress))
}

/// The worker pool of a run: `threads` threads, or one per core for 0.
pub(crate) fn thread_pool(threads: usize) -> Result<rayon::ThreadPool, EvalError> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if threads > 0 {
        builder = builder.num_threads(threads);
    }
    builder.build().map_err(|e| EvalError::InvalidSetting {
        name: "threads",
        reason: e.to_string(),
    })
}

/// The test set of a run: generation items, editing samples, and for user meshes what
/// was imported.
struct TestSet {
    items: Vec<ScratchItem>,
    edits: Vec<EditSample>,
    meshes_imported: Option<usize>,
    failures: Vec<ImportFailure>,
}

fn test_set(cfg: &EvalConfig, size: u32, max_seq_len: usize) -> Result<TestSet, EvalError> {
    let sample_config = clean_config(size, max_seq_len);
    match &cfg.source {
        Source::Split(split) => Ok(TestSet {
            items: scratch_items(*split, cfg.test_seed, cfg.limit, &sample_config)?,
            // The first `addition_samples()` editing samples serve addition, all of them
            // deletion (same order).
            edits: editing_samples(
                *split,
                cfg.test_seed,
                cfg.deletion_samples(),
                &cfg.edit_config(size, max_seq_len),
            )?,
            meshes_imported: None,
            failures: Vec::new(),
        }),
        Source::Meshes(dir) => {
            let user = user_meshes::load(dir, cfg.limit, size)?;
            Ok(TestSet {
                items: user.items,
                edits: Vec::new(),
                meshes_imported: Some(user.meshes),
                failures: user.failures,
            })
        }
    }
}

/// What the editing phase measured.
#[derive(Default)]
struct Editing {
    added: Vec<Outcome>,
    tokens_per_s: Option<f64>,
    vertex: Confusion,
    face: Confusion,
    per_sample: Vec<(f64, f64)>,
    by_category: BTreeMap<String, DeletionPool>,
    study: Option<Study>,
}

/// Addition on `edits` and deletion on `del_edits`, with the shipped deleter and adder.
// The product's three parts (adder, deleter, prior) travel apart, as the pipeline takes them.
#[allow(clippy::too_many_arguments)]
fn editing(
    cfg: &EvalConfig,
    adder: &LocalAdder<CpuBackend>,
    deleter: &LocalDeleter<CpuBackend>,
    edits: &[EditSample],
    del_edits: &[EditSample],
    prior: Option<&ShapePrior>,
    timings: &mut Timings,
    progress: &mut (dyn FnMut(&str) + Send),
) -> Result<Editing, EvalError> {
    let cancel = CancelToken::new();
    let t = Instant::now();
    let edit_jobs: Vec<Job> = edits
        .iter()
        .map(|s| {
            Ok(Job {
                strokes: s.strokes.clone(),
                camera: Camera::new(s.azimuth_deg, s.elevation_deg)?,
                kept: s.kept.clone(),
                seed: s.index,
                neighbours: Vec::new(),
            }
            .with_prior(prior, cfg.settings.rerank)?)
        })
        .collect::<Result<_, EvalError>>()?;
    let (added, add_stats) = generate_jobs(adder, &edit_jobs, &cfg.settings, &cancel, &mut |_| {})?;
    timings.addition_s = t.elapsed().as_secs_f64();
    progress(&format!(
        "addition: {} samples ({:.1} s)",
        edits.len(),
        timings.addition_s
    ));

    let t = Instant::now();
    let mut out = Editing {
        added,
        tokens_per_s: Some(add_stats.tokens_per_s()),
        ..Editing::default()
    };
    let probed = del_edits
        .iter()
        .map(|s| probe(deleter, s, &cancel))
        .collect::<Result<Vec<_>, _>>()?;
    let rules = deletion_rules(cfg, deleter);
    let (study, scores) = deletion_study(&probed, &rules);
    // The headline figures: the settings' rule, the second of `rules` when it is the part
    // rule, else the first.
    let head = usize::from(cfg.settings.deletion_rule == RuleKind::Part);
    for (p, sc) in probed.iter().zip(&scores[head]) {
        out.vertex.merge(&sc.vertex);
        out.face.merge(&sc.face);
        let pool = out.by_category.entry(p.category.clone()).or_default();
        pool.vertex.merge(&sc.vertex);
        pool.face.merge(&sc.face);
        pool.samples += 1;
        out.per_sample.push((sc.vertex.f1(), sc.face.f1()));
    }
    out.study = Some(study);
    timings.deletion_s = t.elapsed().as_secs_f64();
    progress(&format!(
        "deletion: {} samples ({:.1} s)",
        del_edits.len(),
        timings.deletion_s
    ));
    Ok(out)
}

/// The rules a run scores: eq. 1 at the model's threshold, the shipped part rule, and with
/// [`EvalConfig::deletion_sweep`] the sweep's part rules.
fn deletion_rules(cfg: &EvalConfig, deleter: &LocalDeleter<CpuBackend>) -> Vec<DeletionRule> {
    let mut rules = vec![deleter.rule(RuleKind::Vertex), deleter.rule(RuleKind::Part)];
    if cfg.deletion_sweep {
        rules.extend(sweep_rules());
    }
    rules
}

/// Deletion alone on the split's editing samples (`deletion_samples()` of them): every rule of
/// the run scored on the same model outputs. For choosing a rule on val without paying for
/// generation.
pub fn evaluate_deletion(
    cfg: &EvalConfig,
    progress: &mut (dyn FnMut(&str) + Send),
) -> Result<Study, EvalError> {
    let Source::Split(split) = cfg.source else {
        return Err(EvalError::InvalidSetting {
            name: "source",
            reason: NO_EDIT_TRUTH.to_owned(),
        });
    };
    thread_pool(cfg.threads)?.install(|| {
        let backend = Arc::new(CpuBackend::new(cfg.threads).with_kv_precision(cfg.kv));
        let deletion = load_deletion(&cfg.models, Arc::clone(&backend))?;
        let dcfg = deletion.config().clone();
        let deleter = LocalDeleter::new(deletion);
        let t = Instant::now();
        let edits = editing_samples(
            split,
            cfg.test_seed,
            cfg.deletion_samples(),
            &cfg.edit_config(dcfg.image_size as u32, dcfg.max_seq_len),
        )?;
        progress(&format!(
            "test set: {} editing samples ({:.1} s)",
            edits.len(),
            t.elapsed().as_secs_f64()
        ));
        let t = Instant::now();
        let cancel = CancelToken::new();
        let probed = edits
            .iter()
            .map(|s| probe(&deleter, s, &cancel))
            .collect::<Result<Vec<_>, _>>()?;
        progress(&format!(
            "deletion: {} samples ({:.1} s)",
            probed.len(),
            t.elapsed().as_secs_f64()
        ));
        Ok(deletion_study(&probed, &deletion_rules(cfg, &deleter)).0)
    })
}

fn run(cfg: &EvalConfig, progress: &mut (dyn FnMut(&str) + Send)) -> Result<Evaluation, EvalError> {
    let start = Instant::now();
    let mut timings = Timings::default();
    let backend = Arc::new(CpuBackend::new(cfg.threads).with_kv_precision(cfg.kv));
    let addition = load_addition(&cfg.models, Arc::clone(&backend))?;
    let deletion = load_deletion(&cfg.models, Arc::clone(&backend))?;
    let acfg = addition.config().clone();
    let dcfg = deletion.config().clone();
    // The product's own deleter and adder: what is measured is what is shipped.
    let adder = LocalAdder::new(addition, cfg.max_batch);
    let deleter = LocalDeleter::new(deletion);
    let cancel = CancelToken::new();
    let size = acfg.image_size as u32;
    let library = load_library(&cfg.models, cfg.library.as_deref())?;
    let prior = library.as_deref().map(Library::prior);

    // Test set.
    let t = Instant::now();
    let set = test_set(cfg, size, acfg.max_seq_len.min(dcfg.max_seq_len))?;
    let items = &set.items;
    let del_edits = &set.edits;
    let edits = &del_edits[..cfg.addition_samples().min(del_edits.len())];
    let editing_evaluated = matches!(cfg.source, Source::Split(_)) && !cfg.generation_only;
    timings.test_set_s = t.elapsed().as_secs_f64();
    progress(&format!(
        "test set: {} generation samples, {} editing samples ({} for deletion){} ({:.1} s)",
        items.len(),
        edits.len(),
        del_edits.len(),
        if set.failures.is_empty() {
            String::new()
        } else {
            format!(", {} files did not import", set.failures.len())
        },
        timings.test_set_s
    ));

    // Generation: shipped settings, then without the speculator.
    let t = Instant::now();
    let jobs: Vec<Job> = items
        .iter()
        .map(|it| {
            Job::scratch(&it.strokes, Camera::view(it.view), it.index)
                .with_prior(prior, cfg.settings.rerank)
        })
        .collect::<Result<_, _>>()?;
    timings.prior_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (gen, gen_stats) = generate_jobs(&adder, &jobs, &cfg.settings, &cancel, &mut |_| {})?;
    timings.generation_s = t.elapsed().as_secs_f64();
    progress(&format!(
        "generation: {} sequences, {:.0} tokens/s ({:.1} s)",
        jobs.len() * cfg.settings.seeds(),
        gen_stats.tokens_per_s(),
        timings.generation_s
    ));
    let t = Instant::now();
    let (nospec, nospec_stats) = if cfg.generation_only {
        let none = Outcome {
            candidates: Vec::new(),
            chosen: None,
            steps: 0,
        };
        (vec![none; jobs.len()], DecodeStats::default())
    } else {
        let r = generate_jobs(
            &adder,
            &jobs,
            &cfg.settings.without_speculator(),
            &cancel,
            &mut |_| {},
        )?;
        timings.generation_no_spec_s = t.elapsed().as_secs_f64();
        progress(&format!(
            "without speculator: {:.0} tokens/s ({:.1} s)",
            r.1.tokens_per_s(),
            timings.generation_no_spec_s
        ));
        r
    };

    // Retrieval baseline.
    let t = Instant::now();
    let index = RetrievalIndex::build(cfg.retrieval_size, cfg.train_seed, size)?;
    let retrieved: Vec<Option<Retrieved>> = items
        .iter()
        .map(|it| index.query(&it.strokes.all(), &Camera::view(it.view)))
        .collect::<Result<_, _>>()?;
    timings.retrieval_s = t.elapsed().as_secs_f64();
    progress(&format!(
        "retrieval: {} training shapes ({:.1} s)",
        index.len(),
        timings.retrieval_s
    ));

    // The library's candidates and the product's choice between them and the model's.
    let t = Instant::now();
    let library_best: Vec<Option<(SketchMatch, LibraryCandidate)>> = match library.as_deref() {
        Some(l) if cfg.settings.sources.library() => jobs
            .par_iter()
            .map(|j| l.candidate_for(j, size, &cfg.settings))
            .collect::<Result<_, _>>()?,
        _ => vec![None; jobs.len()],
    };
    let library_s = t.elapsed().as_secs_f64();
    progress(&format!("library: {} fits ({library_s:.1} s)", jobs.len()));
    let library_won: Vec<bool> = gen
        .iter()
        .zip(&library_best)
        .map(|(o, l)| {
            cfg.settings.sources.library()
                && (!cfg.settings.sources.model()
                    || library_wins(
                        o.best().and_then(|c| c.sketch.as_ref()),
                        l.as_ref().map(|(m, _)| m),
                    ))
                && l.is_some()
        })
        .collect();
    let library_cd: Vec<Option<f64>> = items
        .par_iter()
        .zip(&library_best)
        .map(|(it, l)| {
            let (_, lc) = l.as_ref()?;
            chamfer_1e3(&lc.mesh, &it.target.to_mesh(), CD_SAMPLES, CD_SEED).ok()
        })
        .collect();

    // Editing: addition and deletion (test splits only).
    let ed = if editing_evaluated {
        editing(
            cfg,
            &adder,
            &deleter,
            edits,
            del_edits,
            prior,
            &mut timings,
            progress,
        )?
    } else {
        Editing::default()
    };

    // Metrics.
    let t = Instant::now();
    let candidate_records: Vec<Vec<CandidateRecord>> =
        items
            .par_iter()
            .zip(&gen)
            .map(|(it, o)| {
                o.candidates
                    .iter()
                    .map(|c| {
                        let faces = c.added.as_ref().map_or(0, |m| m.faces().len());
                        CandidateRecord::new(cd(c.added.as_ref(), &it.target), faces, c.sketch)
                            .decoded(c.tokens.len(), c.steps, c.dropped)
                    })
                    .collect()
            })
            .collect();
    let rerank = study(&candidate_records, cfg.settings.rerank);
    let per_item: Vec<[Option<f64>; 4]> = items
        .par_iter()
        .enumerate()
        .map(|(i, it)| {
            [
                cd(best_added(&gen[i]), &it.target),
                cd(first_added(&gen[i]), &it.target),
                cd(best_added(&nospec[i]), &it.target),
                cd(retrieved[i].as_ref().map(|r| &r.mesh), &it.target),
            ]
        })
        .collect();
    let (mut m_cd, mut m_single, mut m_nospec, mut m_ret) = (
        Mean::default(),
        Mean::default(),
        Mean::default(),
        Mean::default(),
    );
    let (mut s_cd, mut s_single, mut s_nospec, mut s_ret) = (
        Mean::default(),
        Mean::default(),
        Mean::default(),
        Mean::default(),
    );
    // Geometry outside the sketch: shipped, single sample, retrieval, target.
    let outside: Vec<[Option<f64>; 4]> = items
        .par_iter()
        .enumerate()
        .map(|(i, it)| {
            let (strokes, cam) = (it.strokes.all(), Camera::view(it.view));
            let share = |m: Option<&QuantizedMesh>| {
                m.and_then(|m| coverage_outside_silhouette(m, &strokes, &cam))
            };
            [
                share(best_added(&gen[i])),
                share(first_added(&gen[i])),
                share(retrieved[i].as_ref().map(|r| &r.mesh)),
                share(Some(&it.target)),
            ]
        })
        .collect();
    let mut m_outside = [(); 4].map(|_| Mean::default());
    for o in &outside {
        for (m, v) in m_outside.iter_mut().zip(o) {
            m.push(*v);
        }
    }
    let mut meshes = Vec::new();
    let mut per_sample = Vec::with_capacity(items.len());
    let (mut m_product, mut m_library, mut won) = (Mean::default(), Mean::default(), 0usize);
    for (i, it) in items.iter().enumerate() {
        let [c, c1, cn, cr] = per_item[i];
        let product = if library_won[i] { library_cd[i] } else { c };
        m_product.push(product);
        m_library.push(library_cd[i]);
        won += usize::from(library_won[i]);
        m_cd.push(c);
        m_single.push(c1);
        m_nospec.push(cn);
        m_ret.push(cr);
        let best = gen[i].best();
        s_cd.push(best.and_then(|b| b.sketch_cd_1e3()));
        s_single.push(gen[i].first().and_then(|b| b.sketch_cd_1e3()));
        s_nospec.push(nospec[i].best().and_then(|b| b.sketch_cd_1e3()));
        s_ret.push(retrieved[i].as_ref().map(|r| r.sketch_cd_1e3));
        let mesh_file = best_added(&gen[i]).map(|m| {
            let name = format!("meshes/gen-{:04}.obj", it.index);
            meshes.push((name.clone(), m.clone()));
            name
        });
        per_sample.push(SampleRecord {
            index: it.index,
            category: it.category.clone(),
            file: it.file.clone(),
            view: it.view.name().to_owned(),
            target_faces: it.target.faces().len(),
            valid: best.is_some(),
            faces: best_added(&gen[i]).map_or(0, |m| m.faces().len()),
            valid_candidates: gen[i].candidates.iter().filter(|c| c.is_valid()).count(),
            chosen: gen[i].chosen,
            decode_steps: gen[i].steps,
            decode_tokens: gen[i].candidates.iter().map(|c| c.tokens.len()).sum(),
            cd_1e3: c,
            cd_1e3_single: c1,
            cd_1e3_no_spec: cn,
            retrieval_cd_1e3: cr,
            product_cd_1e3: if library_won[i] { library_cd[i] } else { c },
            library_cd_1e3: library_cd[i],
            source: if library_won[i] { "library" } else { "model" }.to_owned(),
            library_item: library_best[i].as_ref().and_then(|(_, lc)| {
                library
                    .as_deref()
                    .and_then(|l| l.items().get(lc.index))
                    .map(|it| it.provenance.path.clone())
            }),
            library_fit: library_best[i].as_ref().map(|(_, lc)| lc.fitted.placement),
            library_sketch: library_best[i].as_ref().map(|(m, _)| *m),
            neighbours: jobs[i].neighbours.len(),
            sketch_cd_1e3: best.and_then(|b| b.sketch_cd_1e3()),
            outside_silhouette: outside[i][0],
            target_outside_silhouette: outside[i][3],
            mesh_file,
            candidates: candidate_records[i].clone(),
        });
    }

    let added = &ed.added;
    let edit_cd: Vec<Option<f64>> = edits
        .par_iter()
        .zip(added)
        .map(|(s, o)| {
            let a = best_added(o)?;
            chamfer_in_frame_1e3(&a.to_mesh(), &s.edited.to_mesh(), CD_SAMPLES, CD_SEED)
        })
        .collect();
    let mut m_add = Mean::default();
    let (mut kept_ok, mut kept_all) = (0usize, 0usize);
    let mut editing_records = Vec::with_capacity(edits.len());
    for ((s, o), &add_cd) in edits.iter().zip(added).zip(&edit_cd) {
        m_add.push(add_cd);
        let best = o.best();
        let merged = best.and_then(|b| b.merged.as_ref());
        let preserved = merged.map_or(0, |m| {
            let (ok, all) = kept_faces_preserved(&s.kept, m);
            kept_ok += ok;
            kept_all += all;
            ok
        });
        let mesh_file = merged.map(|m| {
            let name = format!("meshes/edit-{:04}.obj", s.index);
            meshes.push((name.clone(), m.clone()));
            name
        });
        let (vf1, ff1) = ed
            .per_sample
            .get(editing_records.len())
            .copied()
            .unwrap_or((0.0, 0.0));
        editing_records.push(EditRecord {
            index: s.index,
            category: s.category.name().to_owned(),
            kept_faces: s.kept.faces().len(),
            target_faces: s.edited.faces().len(),
            valid: best.is_some(),
            added_faces: best_added(o).map_or(0, |m| m.faces().len()),
            addition_cd_1e3: add_cd,
            kept_faces_preserved: preserved,
            deletion_vertex_f1: vf1,
            deletion_face_f1: ff1,
            mesh_file,
        });
    }

    let topology = TopologyTable {
        test_data: topo(items.iter().map(|it| Some(it.target.clone()))),
        outputs: topo(gen.iter().map(|o| best_added(o).cloned())),
        outputs_no_spec: topo(nospec.iter().map(|o| best_added(o).cloned())),
        retrieval: topo(retrieved.iter().map(|r| r.as_ref().map(|r| r.mesh.clone()))),
    };

    let rows = items
        .iter()
        .zip(&gen)
        .zip(&retrieved)
        .take(cfg.gallery_rows)
        .map(|((it, o), r)| {
            let cam = Camera::view(it.view);
            let empty = QuantizedMesh::empty();
            Ok(GalleryRow {
                tiles: vec![
                    it.strokes.to_rgb(),
                    shaded(&it.target, &cam, size)?,
                    shaded(best_added(o).unwrap_or(&empty), &cam, size)?,
                    shaded(r.as_ref().map_or(&empty, |r| &r.mesh), &cam, size)?,
                ],
            })
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    let gallery_img = gallery(&rows);

    let novel_split = cfg.source == Source::Split(Split::TestNovel);
    let categories = per_category(&per_sample, &editing_records, &ed.by_category, |name| {
        let category = name.parse::<Category>().ok()?;
        novel_split
            .then(|| novel::held_out(category))
            .flatten()
            .map(|v| v.description.to_owned())
    });
    timings.metrics_s = t.elapsed().as_secs_f64();
    timings.total_s = start.elapsed().as_secs_f64();

    let cd_1e3 = m_cd.mean();
    let retrieval_cd_1e3 = m_ret.mean();
    let cd_1e3_no_spec = m_nospec.mean();
    let queries = items.len().max(1) as f64;
    // Measured only where editing was: a confusion with nothing in it would read as perfect.
    let measured = |v: f64| editing_evaluated.then_some(v);
    let product_cd_1e3 = m_product.mean();
    let report = Report {
        samples: items.len(),
        product_cd_1e3,
        model_cd_1e3: cd_1e3,
        library_cd_1e3: m_library.mean(),
        library_won_fraction: won as f64 / items.len().max(1) as f64,
        product_cd_reduction_vs_retrieval: product_cd_1e3
            .zip(retrieval_cd_1e3)
            .filter(|(_, r)| *r > 0.0)
            .map(|(c, r)| 1.0 - c / r),
        library_s,
        cd_1e3,
        cd_1e3_single: m_single.mean(),
        retrieval_cd_1e3,
        cd_1e3_no_spec,
        valid_fraction: m_cd.valid_fraction(),
        valid_fraction_single: m_single.valid_fraction(),
        valid_fraction_no_spec: (!cfg.generation_only).then(|| m_nospec.valid_fraction()),
        sketch_cd_1e3: s_cd.mean(),
        sketch_cd_1e3_single: s_single.mean(),
        sketch_cd_1e3_no_spec: s_nospec.mean(),
        retrieval_sketch_cd_1e3: s_ret.mean(),
        outside_silhouette: m_outside[0].mean(),
        outside_silhouette_single: m_outside[1].mean(),
        retrieval_outside_silhouette: m_outside[2].mean(),
        target_outside_silhouette: m_outside[3].mean(),
        cd_reduction_vs_retrieval: cd_1e3
            .zip(retrieval_cd_1e3)
            .filter(|(_, r)| *r > 0.0)
            .map(|(c, r)| 1.0 - c / r),
        speculator_cd_cost: cd_1e3
            .zip(cd_1e3_no_spec)
            .filter(|(_, n)| *n > 0.0)
            .map(|(c, n)| c / n - 1.0),
        addition_samples: edits.len(),
        deletion_samples: del_edits.len(),
        addition_cd_1e3: m_add.mean(),
        addition_valid_fraction: measured(m_add.valid_fraction()),
        kept_faces_preserved_fraction: (kept_all > 0).then(|| kept_ok as f64 / kept_all as f64),
        deletion_vertex_precision: measured(ed.vertex.precision()),
        deletion_vertex_recall: measured(ed.vertex.recall()),
        deletion_vertex_f1: measured(ed.vertex.f1()),
        deletion_face_precision: measured(ed.face.precision()),
        deletion_face_recall: measured(ed.face.recall()),
        deletion_face_f1: measured(ed.face.f1()),
        deletion_rule: cfg.settings.deletion_rule,
        deletion_rules: ed
            .study
            .as_ref()
            .map_or_else(Vec::new, |s| s.rules[..2].to_vec()),
        deletion_per_sample: ed
            .study
            .as_ref()
            .map_or_else(Vec::new, |s| s.per_sample.clone()),
        deletion_sweep: ed
            .study
            .as_ref()
            .map_or_else(Vec::new, |s| s.rules[2..].to_vec()),
        editing_evaluated,
        editing_note: (!editing_evaluated).then(|| {
            if cfg.generation_only {
                GENERATION_ONLY.to_owned()
            } else {
                NO_EDIT_TRUTH.to_owned()
            }
        }),
        tokens_per_s: gen_stats.tokens_per_s(),
        tokens_per_s_no_spec: nospec_stats.tokens_per_s(),
        tokens_per_s_addition: ed.tokens_per_s,
        retrieval_size: index.len(),
        retrieval_ms_per_query: 1000.0 * timings.retrieval_s / queries,
        settings: cfg.settings,
        rerank,
        topology,
        per_category: categories,
        import_failures: set.failures.clone(),
        timings,
        run: RunInfo {
            split: cfg.source.name().to_owned(),
            meshes_dir: match &cfg.source {
                Source::Meshes(dir) => Some(dir.display().to_string()),
                Source::Split(_) => None,
            },
            meshes_imported: set.meshes_imported,
            models: cfg.models.display().to_string(),
            addition_model: format!(
                "d_model {}, {} decoder + {} sketch blocks, max {} tokens",
                acfg.d_model, acfg.layers, acfg.sketch_layers, acfg.max_seq_len
            ),
            deletion_model: format!(
                "d_model {}, {} blocks, threshold {}",
                dcfg.d_model, dcfg.layers, dcfg.delete_threshold
            ),
            prior_shapes: prior.as_ref().map_or(0, |p| p.len()),
            limit: cfg.limit,
            test_seed: cfg.test_seed,
            train_seed: cfg.train_seed,
            threads: backend.threads(),
            backend: meshpad_engine::Backend::name(&*backend),
            max_batch: cfg.max_batch,
            image_size: acfg.image_size,
            cd_samples: CD_SAMPLES,
            cd_seed: CD_SEED,
        },
        method: method_notes(cfg),
        per_sample,
        editing: editing_records,
    };
    Ok(Evaluation {
        report,
        gallery: gallery_img,
        meshes,
    })
}
