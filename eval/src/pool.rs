//! Candidate pools: the product's own generation on training sketches, every candidate scored
//! against the ground truth, for learning from the model's samples (a reranking score,
//! best-of-N self-training, preference pairs).
//!
//! Item `i` is training sample `i` (clean sketch, no augmentation, as [`crate::testset`]
//! builds the test set). About half the items ([`is_edit_slot`], a hash of `i`, so every shard
//! gets its share) whose sample keeps part of the mesh (`M_k` non-empty) are edit items: `M_k` kept, the sample's strokes and view, `M_r` the target, scored in the
//! sample's frame as the evaluation scores addition. Every other item is generation from
//! scratch: the complete shape sketched clean from evaluation view `View::ALL[i % 5]`, scored
//! like the evaluation's generation. Each item runs [`generate_jobs`] with the configured
//! settings through the in-process [`LocalAdder`], seeded with `i`.
//!
//! A pool is one JSONL file per shard (`shard-I-of-N.jsonl`, one [`PoolItem`] a line, shard
//! `I` taking the items with `i % N == I`), appended and flushed item by item, and a progress
//! file rewritten after each. A run resumes its shard: it reads the file, drops a torn last
//! line, and skips the items already there.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use meshpad_data::sample::{build_sample, EditSample};
use meshpad_data::shapes::Split;
use meshpad_data::DataError;
use meshpad_engine::{CancelToken, CpuBackend, FinishReason};
use meshpad_mesh::metrics::{chamfer_1e3, edge_stats};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::render::grid_edge_sketch;
use meshpad_pipeline::{generate_jobs, Candidate, GenerationSettings, Job, LocalAdder};
use meshpad_pipeline::{Rerank, SketchMatch};
use meshpad_sketch::{Bitmap, Camera, StrokeSet, View};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::EvalError;
use crate::metrics::{chamfer_in_frame_1e3, CD_SAMPLES, CD_SEED};
use crate::models::load_addition;
use crate::testset::clean_config;

/// Candidates per item unless the command says otherwise.
pub const DEFAULT_POOL_CANDIDATES: usize = 8;

/// Items generated together: their candidates share decode steps (4 x 8 candidates fill the
/// default batch of 32), and at most this many items are redone after a kill.
pub const DEFAULT_ITEMS_PER_BATCH: usize = 4;

/// What to generate and where.
#[derive(Debug, Clone, PartialEq)]
pub struct PoolConfig {
    /// Directory holding `addition/`.
    pub models: PathBuf,
    /// Output directory.
    pub out: PathBuf,
    /// This process's shard index `I` of `shards`.
    pub shard: u32,
    /// Shards `N`.
    pub shards: u32,
    /// First item.
    pub start: u64,
    /// Items in `start..start + count` (all shards together).
    pub count: u64,
    /// Seed of the training dataset (the training shards' and the retrieval index's: 1).
    pub train_seed: u64,
    /// The generation settings (the shipped ones, with the pool's candidate count).
    pub settings: GenerationSettings,
    /// Kernel and worker threads (0: one per core).
    pub threads: usize,
    /// Sequences decoded together.
    pub max_batch: usize,
    /// Items generated together ([`DEFAULT_ITEMS_PER_BATCH`]).
    pub items_per_batch: usize,
}

impl PoolConfig {
    /// The defaults of `meshpad pool` for `models` and `out`.
    pub fn new(models: PathBuf, out: PathBuf) -> PoolConfig {
        PoolConfig {
            models,
            out,
            shard: 0,
            shards: 1,
            start: 0,
            count: 1000,
            train_seed: 1,
            settings: GenerationSettings::shipped_default()
                .with_candidates(DEFAULT_POOL_CANDIDATES),
            threads: 0,
            max_batch: meshpad_pipeline::local::DEFAULT_MAX_BATCH,
            items_per_batch: DEFAULT_ITEMS_PER_BATCH,
        }
    }

    /// The shard's JSONL file.
    pub fn shard_path(&self) -> PathBuf {
        self.out
            .join(format!("shard-{}-of-{}.jsonl", self.shard, self.shards))
    }

    /// The shard's progress file: `progress.json` for a single shard, else one per shard so
    /// that shards sharing a directory do not overwrite each other.
    pub fn progress_path(&self) -> PathBuf {
        if self.shards == 1 {
            self.out.join("progress.json")
        } else {
            self.out
                .join(format!("progress-{}-of-{}.json", self.shard, self.shards))
        }
    }

    /// The shard's items, in order.
    pub fn items(&self) -> impl Iterator<Item = u64> + '_ {
        (self.start..self.start.saturating_add(self.count))
            .filter(|i| i % u64::from(self.shards) == u64::from(self.shard))
    }

    fn validate(&self) -> Result<(), EvalError> {
        let bad = |name, reason: String| Err(EvalError::InvalidSetting { name, reason });
        if self.shards == 0 || self.shard >= self.shards {
            return bad(
                "shard",
                format!(
                    "{}/{}: the index must be below the count",
                    self.shard, self.shards
                ),
            );
        }
        if self.items_per_batch == 0 {
            return bad("items_per_batch", "must be at least 1".to_owned());
        }
        self.settings.validate()?;
        Ok(())
    }
}

/// What an item asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ItemKind {
    /// Generation from scratch: the complete shape from a clean sketch.
    Scratch,
    /// Addition: `M_k` kept, `M_r` generated.
    Edit,
}

/// One candidate of an item, scored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoolCandidate {
    /// Generated tokens (`S_r`).
    pub tokens: Vec<u16>,
    /// Why decoding stopped: `eos`, `face-limit`, `max-length`, `non-finite-logits`, or
    /// `refused`.
    pub finish: &'static str,
    /// Whether the tokens decode to a non-empty mesh.
    pub valid: bool,
    /// Faces generated (0 when invalid).
    pub faces: usize,
    /// 3D Chamfer x1e-3 to the target as the evaluation measures it; `None` when invalid.
    pub cd_1e3: Option<f64>,
    /// The generated part's edges used by one face only, as a fraction of its edges.
    pub boundary_edge_ratio: Option<f64>,
    /// The generated part's edges shared by more than two faces.
    pub non_manifold_edges: Option<usize>,
    /// What the reranking rules read (of the merged mesh, kept and generated); `None` when
    /// invalid.
    pub sketch: Option<SketchMatch>,
}

/// One item of a pool: a JSONL line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoolItem {
    /// Always `train`.
    pub split: &'static str,
    /// Seed of the training dataset.
    pub train_seed: u64,
    /// Item (= training sample) index; also the request seed.
    pub index: u64,
    /// `None` when the data crate builds no sample at this index within the model's
    /// sequence length; the item then has no candidates.
    pub kind: Option<ItemKind>,
    /// The sketch's view: an evaluation view's name, or `AZ,EL` in degrees.
    pub view: String,
    /// Its azimuth in degrees.
    pub azimuth_deg: f32,
    /// Its elevation in degrees.
    pub elevation_deg: f32,
    /// The shape's category.
    pub category: String,
    /// Faces of the target (`M_c` from scratch, `M_r` for an edit).
    pub target_faces: usize,
    /// Faces kept (`M_k`; 0 from scratch).
    pub kept_faces: usize,
    /// The candidate the settings' rule chose.
    pub chosen: Option<usize>,
    /// The rule that chose it.
    pub rerank: Rerank,
    /// In seed order (candidate `c` seeded as `settings.sampling(index, c)`).
    pub candidates: Vec<PoolCandidate>,
}

/// Where a run stands, as progress.json holds it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoolProgress {
    /// Shard `I`.
    pub shard: u32,
    /// Of `N`.
    pub shards: u32,
    /// Items of the shard in the file (earlier runs included).
    pub items_done: usize,
    /// Items of the shard in all.
    pub items_total: usize,
    /// Items this run generated.
    pub items_this_run: usize,
    /// Candidates this run generated.
    pub candidates_this_run: usize,
    /// Seconds this run has taken.
    pub seconds: f64,
    /// This run's rate.
    pub items_per_hour: f64,
    /// Hours left at that rate.
    pub eta_hours: Option<f64>,
    /// Kernel threads.
    pub threads: usize,
}

/// Reads a shard file: the indices it holds. A last line without its newline, or that does
/// not parse, was torn by a kill: the file is cut back to the line before it. A bad line
/// elsewhere is an error (the file is not a pool).
pub fn resume(path: &Path) -> Result<BTreeSet<u64>, EvalError> {
    let io = |source| EvalError::Io {
        path: path.to_owned(),
        source,
    };
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeSet::new()),
        Err(e) => return Err(io(e)),
    };
    let mut done = BTreeSet::new();
    let mut good_len = 0usize;
    let mut pos = 0usize;
    while pos < text.len() {
        let end = text[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e);
        let line = &text[pos..end.unwrap_or(text.len())];
        let index = serde_json::from_slice::<serde_json::Value>(line)
            .ok()
            .and_then(|v| v.get("index").and_then(serde_json::Value::as_u64));
        match (index, end) {
            (Some(i), Some(e)) => {
                done.insert(i);
                good_len = e + 1;
                pos = e + 1;
            }
            // The last line, torn.
            (_, None) => break,
            (None, Some(e)) if e + 1 == text.len() => break,
            (None, Some(_)) => {
                return Err(EvalError::InvalidSetting {
                    name: "out",
                    reason: format!(
                        "{} has a line that is not a pool item before its last line",
                        path.display()
                    ),
                })
            }
        }
    }
    if good_len < text.len() {
        let f = OpenOptions::new().write(true).open(path).map_err(io)?;
        f.set_len(good_len as u64).map_err(io)?;
    }
    Ok(done)
}

fn finish_name(f: Option<FinishReason>) -> &'static str {
    match f {
        None => "refused",
        Some(FinishReason::Eos) => "eos",
        Some(FinishReason::FaceLimit) => "face-limit",
        Some(FinishReason::MaxLength) => "max-length",
        Some(FinishReason::NonFiniteLogits) => "non-finite-logits",
        Some(_) => "other",
    }
}

/// Whether item `index` is an edit when its sample has a kept part: a SplitMix64 bit of the
/// index, so shards taking `i % N` each get about half.
pub fn is_edit_slot(index: u64) -> bool {
    let mut z = index.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) & 1 == 1
}

/// An item ready to generate: its job, its target and how CD is measured.
pub(crate) struct Prepared {
    pub(crate) item: PoolItem,
    pub(crate) job: Option<Job>,
    pub(crate) target: QuantizedMesh,
}

pub(crate) fn prepare(
    index: u64,
    sample: Result<EditSample, DataError>,
    cfg: &PoolConfig,
    size: u32,
) -> Result<Prepared, EvalError> {
    let mut item = PoolItem {
        split: Split::Train.name(),
        train_seed: cfg.train_seed,
        index,
        kind: None,
        view: String::new(),
        azimuth_deg: 0.0,
        elevation_deg: 0.0,
        category: String::new(),
        target_faces: 0,
        kept_faces: 0,
        chosen: None,
        rerank: cfg.settings.rerank,
        candidates: Vec::new(),
    };
    let s = match sample {
        Ok(s) => s,
        Err(DataError::Exhausted { .. }) => {
            return Ok(Prepared {
                item,
                job: None,
                target: QuantizedMesh::empty(),
            })
        }
        Err(e) => return Err(e.into()),
    };
    item.category = s.category.name().to_owned();
    let (job, target) = if is_edit_slot(index) && !s.is_scratch() {
        let camera = Camera::new(s.azimuth_deg, s.elevation_deg)?;
        item.kind = Some(ItemKind::Edit);
        item.view = format!("{},{}", s.azimuth_deg, s.elevation_deg);
        item.kept_faces = s.kept.faces().len();
        let job = Job {
            strokes: s.strokes.clone(),
            camera,
            kept: s.kept.clone(),
            seed: index,
            // No prior: its shapes are these very training shapes, so the item's own target
            // would be its nearest neighbour.
            neighbours: Vec::new(),
        };
        (job, s.edited)
    } else {
        let view = View::ALL[(index % View::ALL.len() as u64) as usize];
        let camera = Camera::view(view);
        item.kind = Some(ItemKind::Scratch);
        item.view = view.name().to_owned();
        let strokes = StrokeSet {
            keep: Bitmap::new(size, size),
            edit: grid_edge_sketch(&s.complete, &camera, size)?,
        };
        (Job::scratch(&strokes, camera, index), s.complete)
    };
    item.azimuth_deg = job.camera.azimuth_deg();
    item.elevation_deg = job.camera.elevation_deg();
    item.target_faces = target.faces().len();
    Ok(Prepared {
        item,
        job: Some(job),
        target,
    })
}

fn score(c: Candidate, kind: ItemKind, target: &QuantizedMesh) -> PoolCandidate {
    let cd_1e3 = c.added.as_ref().and_then(|a| match kind {
        ItemKind::Scratch => chamfer_1e3(&a.to_mesh(), &target.to_mesh(), CD_SAMPLES, CD_SEED).ok(),
        ItemKind::Edit => {
            chamfer_in_frame_1e3(&a.to_mesh(), &target.to_mesh(), CD_SAMPLES, CD_SEED)
        }
    });
    let edges = c.added.as_ref().map(edge_stats);
    PoolCandidate {
        finish: finish_name(c.finish),
        valid: c.is_valid(),
        faces: c.added.as_ref().map_or(0, |a| a.faces().len()),
        cd_1e3,
        boundary_edge_ratio: edges.map(|e| e.boundary_ratio()),
        non_manifold_edges: edges.map(|e| e.non_manifold_edges),
        sketch: c.sketch,
        tokens: c.tokens,
    }
}

fn write_progress(path: &Path, p: &PoolProgress) -> Result<(), EvalError> {
    let tmp = path.with_extension("json.tmp");
    let io = |source| EvalError::Io {
        path: path.to_owned(),
        source,
    };
    std::fs::write(&tmp, serde_json::to_vec_pretty(p)?).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Generates the shard's items that its file does not hold yet, appending each as it is
/// done; `progress` sees the progress after every item. Returns the final progress.
pub fn run_pool(
    cfg: &PoolConfig,
    progress: &mut (dyn FnMut(&PoolProgress) + Send),
) -> Result<PoolProgress, EvalError> {
    cfg.validate()?;
    crate::suite::thread_pool(cfg.threads)?.install(|| generate(cfg, progress))
}

fn generate(
    cfg: &PoolConfig,
    progress: &mut (dyn FnMut(&PoolProgress) + Send),
) -> Result<PoolProgress, EvalError> {
    let start = Instant::now();
    std::fs::create_dir_all(&cfg.out).map_err(|source| EvalError::Io {
        path: cfg.out.clone(),
        source,
    })?;
    let path = cfg.shard_path();
    let done = resume(&path)?;
    let all: Vec<u64> = cfg.items().collect();
    let todo: Vec<u64> = all.iter().copied().filter(|i| !done.contains(i)).collect();
    let backend = Arc::new(CpuBackend::new(cfg.threads));
    let addition = load_addition(&cfg.models, Arc::clone(&backend))?;
    let acfg = addition.config().clone();
    let size = acfg.image_size as u32;
    let sample_config = clean_config(size, acfg.max_seq_len);
    let adder = LocalAdder::new(addition, cfg.max_batch);
    let cancel = CancelToken::new();
    let mut file: File = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|source| EvalError::Io {
            path: path.clone(),
            source,
        })?;
    let mut state = PoolProgress {
        shard: cfg.shard,
        shards: cfg.shards,
        items_done: all.iter().filter(|i| done.contains(i)).count(),
        items_total: all.len(),
        items_this_run: 0,
        candidates_this_run: 0,
        seconds: 0.0,
        items_per_hour: 0.0,
        eta_hours: None,
        threads: backend.threads(),
    };
    for chunk in todo.chunks(cfg.items_per_batch) {
        let prepared: Vec<Prepared> = chunk
            .par_iter()
            .map(|&i| {
                let sample = build_sample(Split::Train, cfg.train_seed, i, &sample_config);
                prepare(i, sample, cfg, size)
            })
            .collect::<Result<_, _>>()?;
        let jobs: Vec<Job> = prepared.iter().filter_map(|p| p.job.clone()).collect();
        let (outcomes, _) = generate_jobs(&adder, &jobs, &cfg.settings, &cancel, &mut |_| {})?;
        let mut outcomes = outcomes.into_iter();
        for p in prepared {
            let mut item = p.item;
            if let (Some(kind), Some(_)) = (item.kind, p.job) {
                let o = outcomes.next().ok_or_else(|| EvalError::InvalidSetting {
                    name: "items_per_batch",
                    reason: "the adder returned fewer outcomes than jobs".to_owned(),
                })?;
                item.chosen = o.chosen;
                let target = &p.target;
                item.candidates = o
                    .candidates
                    .into_par_iter()
                    .map(|c| score(c, kind, target))
                    .collect();
            }
            let mut line = serde_json::to_vec(&item)?;
            line.push(b'\n');
            file.write_all(&line)
                .and_then(|()| file.flush())
                .map_err(|source| EvalError::Io {
                    path: path.clone(),
                    source,
                })?;
            state.items_done += 1;
            state.items_this_run += 1;
            state.candidates_this_run += item.candidates.len();
            state.seconds = start.elapsed().as_secs_f64();
            state.items_per_hour = 3600.0 * state.items_this_run as f64 / state.seconds.max(1e-9);
            state.eta_hours = (state.items_per_hour > 0.0)
                .then(|| (state.items_total - state.items_done) as f64 / state.items_per_hour);
            write_progress(&cfg.progress_path(), &state)?;
            progress(&state);
        }
    }
    state.seconds = start.elapsed().as_secs_f64();
    write_progress(&cfg.progress_path(), &state)?;
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::write_random_models;

    fn lines(path: &Path) -> Vec<serde_json::Value> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    #[test]
    fn a_pool_writes_every_field_and_a_resumed_run_skips_done_items_and_torn_lines() {
        let dir = std::env::temp_dir().join(format!("meshpad-pool-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let models = dir.join("models");
        write_random_models(&models, 5, true).unwrap();
        let mut cfg = PoolConfig::new(models, dir.join("pool"));
        cfg.settings = cfg.settings.with_candidates(2).with_max_faces(6);
        cfg.shards = 2;
        cfg.shard = 1;
        cfg.count = 6;
        cfg.items_per_batch = 2;
        cfg.threads = 1;
        let first = run_pool(&cfg, &mut |_| {}).unwrap();
        assert_eq!((first.items_done, first.items_total), (3, 3));
        assert!(cfg.progress_path().ends_with("progress-1-of-2.json"));
        let progress: serde_json::Value =
            serde_json::from_slice(&std::fs::read(cfg.progress_path()).unwrap()).unwrap();
        assert_eq!(progress["items_done"], 3);
        assert!(progress["items_per_hour"].as_f64().unwrap() > 0.0);

        let path = cfg.shard_path();
        let items = lines(&path);
        let indices: Vec<u64> = items.iter().map(|v| v["index"].as_u64().unwrap()).collect();
        assert_eq!(indices, vec![1, 3, 5]);
        let with_candidates: Vec<&serde_json::Value> =
            items.iter().filter(|v| !v["kind"].is_null()).collect();
        assert!(!with_candidates.is_empty());
        for v in &with_candidates {
            assert_eq!(v["split"], "train");
            for key in ["view", "category", "target_faces", "kept_faces", "rerank"] {
                assert!(!v[key].is_null(), "{key}");
            }
            let cands = v["candidates"].as_array().unwrap();
            assert_eq!(cands.len(), 2);
            for c in cands {
                assert!(c["tokens"].is_array() && c["finish"].is_string());
                let valid = c["valid"].as_bool().unwrap();
                assert_eq!(valid, c["cd_1e3"].is_number());
                if valid {
                    let s = &c["sketch"];
                    for key in [
                        "chamfer_1e3",
                        "precision",
                        "recall",
                        "silhouette_iou",
                        "faces",
                        "boundary_edge_ratio",
                        "non_manifold_edges",
                    ] {
                        assert!(s[key].is_number(), "{key}");
                    }
                    assert!(c["boundary_edge_ratio"].is_number());
                    assert!(c["non_manifold_edges"].is_number());
                    assert!(c["faces"].as_u64().unwrap() > 0);
                }
            }
        }

        // A kill mid-write leaves half a line; more items are asked for.
        let text = std::fs::read_to_string(&path).unwrap();
        let keep = text
            .lines()
            .take(2)
            .map(|l| format!("{l}\n"))
            .collect::<String>();
        let torn = &text.lines().nth(2).unwrap()[..10];
        std::fs::write(&path, format!("{keep}{torn}")).unwrap();
        cfg.count = 10;
        let mut seen = Vec::new();
        let second = run_pool(&cfg, &mut |p| seen.push(p.items_this_run)).unwrap();
        assert_eq!(second.items_this_run, 3, "item 5 again, then 7 and 9");
        assert_eq!(seen, vec![1, 2, 3]);
        let indices: Vec<u64> = lines(&path)
            .iter()
            .map(|v| v["index"].as_u64().unwrap())
            .collect();
        assert_eq!(indices, vec![1, 3, 5, 7, 9]);
        // Done: a third run generates nothing.
        let third = run_pool(&cfg, &mut |_| {}).unwrap();
        assert_eq!((third.items_this_run, third.items_done), (0, 5));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_line_before_the_last_is_an_error_and_a_missing_file_is_empty() {
        let dir = std::env::temp_dir().join(format!("meshpad-pool-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("shard-0-of-1.jsonl");
        assert!(resume(&path).unwrap().is_empty());
        std::fs::write(&path, "{\"index\":0}\nnot json\n{\"index\":2}\n").unwrap();
        assert!(resume(&path).is_err());
        std::fs::write(&path, "{\"index\":0}\n{\"index\":4}\n{\"ind").unwrap();
        assert_eq!(
            resume(&path).unwrap().into_iter().collect::<Vec<_>>(),
            vec![0, 4]
        );
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "{\"index\":0}\n{\"index\":4}\n"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
