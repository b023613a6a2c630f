//! Training data from a candidate pool: every pool item rebuilt as the sample it was generated
//! from (the same sketch, view and kept mesh, [`crate::pool`]'s rules), its target replaced by
//! the item's best candidate, written as a `meshpad dataset` directory (data/SHARDS.md) that
//! `training/train.py` reads like any other. This is the data of best-of-N self-training: the
//! model learns the outputs of its own that scored best against the ground truth.
//!
//! "Best" is the lowest 3D Chamfer distance to the ground truth among the candidates that
//! decoded to a mesh and ended on eos (a candidate cut by the length or face limit never
//! teaches the model to stop). The chosen candidate is re-tokenized from its decoded mesh, so
//! its target has the canonical order every ground-truth target has, and none of the
//! degenerate or repeated faces decoding drops.
//!
//! The deletion fields are a consistent deletion sample of the same sketch: for an edit item,
//! the sample's own (`M`, its labels and vertex features); for a from-scratch item, the
//! complete shape in the item's view, every vertex labelled deleted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use meshpad_data::sample::{build_sample, deletion_labels};
use meshpad_data::shapes::{Category, Split};
use meshpad_data::shard::{
    shard_file_name, write_shard, Manifest, ShardEntry, ShardRecord, FORMAT_VERSION,
    SEQUENCE_LAYOUT,
};
use meshpad_mesh::tokenizer::{detokenize, tokenize};
use meshpad_mesh::QuantizedMesh;
use meshpad_sketch::mesh_vertex_features;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::EvalError;
use crate::pool::{prepare, ItemKind, PoolConfig};
use crate::testset::clean_config;

/// Records per shard file.
pub const SHARD_SIZE: usize = 1024;

/// Which targets an item contributes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExportTargets {
    /// The best candidate only.
    Best,
    /// The best candidate and the ground truth, two records of the same input.
    BestAndTruth,
    /// A preference pair, two records of the same input: the best candidate, then the
    /// farthest usable one (items whose candidates are all equally near give none).
    Pair,
    /// Every usable candidate, in pool order, each listed in `candidates.jsonl` with its
    /// item, CD and stroke Chamfer: the data for scoring candidates with a model (reranking
    /// studies), not a training set.
    All,
}

/// What to export and where.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportConfig {
    /// Pool shard files (`shard-I-of-N.jsonl`); an item in several files has all their
    /// candidates.
    pub pools: Vec<PathBuf>,
    /// Output dataset directory.
    pub out: PathBuf,
    /// Image side and sequence limit of the model the data is for.
    pub image_size: u32,
    /// Longest addition sequence (kept + bos + target + eos) a record may have.
    pub max_seq_len: usize,
    /// Items whose best candidate is farther than this from the ground truth are left out.
    pub max_cd_1e3: Option<f64>,
    /// Which targets each item contributes.
    pub targets: ExportTargets,
    /// Worker threads (0: one per core).
    pub threads: usize,
}

/// One candidate of a pool line, as much as the export reads.
#[derive(Debug, Clone, Deserialize)]
struct LineCandidate {
    tokens: Vec<u16>,
    finish: String,
    valid: bool,
    cd_1e3: Option<f64>,
    #[serde(default)]
    sketch: Option<LineSketch>,
}

/// A candidate's request-time sketch measures, as much as the export reads.
#[derive(Debug, Clone, Deserialize)]
struct LineSketch {
    chamfer_1e3: f64,
}

/// One record of an [`ExportTargets::All`] export (a line of `candidates.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CandidateRecord {
    /// Record number in the shards.
    pub record: usize,
    /// The pool item.
    pub train_seed: u64,
    /// The pool item's training sample index.
    pub index: u64,
    /// The candidate's position among the item's candidates (pools merged in file order).
    pub candidate: usize,
    /// Its 3D CD x1e-3 to the ground truth.
    pub cd_1e3: f64,
    /// Its stroke Chamfer x1e-3, what the shipped rerank minimises.
    pub sketch_chamfer_1e3: Option<f64>,
}

/// One pool line, as much as the export reads.
#[derive(Debug, Clone, Deserialize)]
struct Line {
    train_seed: u64,
    index: u64,
    kind: Option<ItemKind>,
    candidates: Vec<LineCandidate>,
}

/// What an export wrote, and the quality of what it chose (`pool-export.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportSummary {
    /// Pool items read.
    pub items: usize,
    /// Items that contributed records.
    pub items_exported: usize,
    /// Items without a usable candidate (none valid and ended on eos), or, for pairs,
    /// without two at different distances.
    pub items_without_candidate: usize,
    /// Items whose best candidate was over `max_cd_1e3`.
    pub items_over_max_cd: usize,
    /// Items whose record would exceed the sequence limit.
    pub items_too_long: usize,
    /// Records written.
    pub records: usize,
    /// From-scratch records among them.
    pub scratch_records: usize,
    /// Mean CD of the chosen candidates (exported items).
    pub mean_best_cd_1e3: f64,
    /// Mean CD of all usable candidates of the exported items.
    pub mean_candidate_cd_1e3: f64,
    /// The settings.
    pub targets: ExportTargets,
    /// The CD cut, if any.
    pub max_cd_1e3: Option<f64>,
    /// The pool files read.
    pub pools: Vec<PathBuf>,
}

/// Why an item gave no record.
enum Skip {
    NoCandidate,
    OverMaxCd,
    TooLong,
}

/// The records of one item, and the CDs the summary averages.
struct Exported {
    records: Vec<ShardRecord>,
    /// With [`ExportTargets::All`], each record's candidate (`record` still unnumbered).
    listed: Vec<CandidateRecord>,
    best_cd: f64,
    candidate_cds: Vec<f64>,
}

fn read_lines(path: &Path) -> Result<Vec<Line>, EvalError> {
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut lines = Vec::new();
    let n = text.lines().count();
    for (k, l) in text.lines().enumerate() {
        match serde_json::from_str::<Line>(l) {
            Ok(line) => lines.push(line),
            // The last line of a pool that is still running may be half written.
            Err(_) if k + 1 == n && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(EvalError::InvalidSetting {
                    name: "pool",
                    reason: format!("{} line {}: {e}", path.display(), k + 1),
                })
            }
        }
    }
    Ok(lines)
}

/// The usable candidates nearest and farthest from the ground truth, with every usable
/// candidate's CD.
fn ranked(line: &Line) -> Option<(&LineCandidate, &LineCandidate, Vec<f64>)> {
    let usable: Vec<(&LineCandidate, f64)> = line
        .candidates
        .iter()
        .filter_map(|c| usable_cd(c).map(|d| (c, d)))
        .collect();
    let best = usable.iter().min_by(|a, b| a.1.total_cmp(&b.1))?.0;
    let worst = usable.iter().max_by(|a, b| a.1.total_cmp(&b.1))?.0;
    Some((best, worst, usable.iter().map(|u| u.1).collect()))
}

/// A candidate's CD when it is usable as a target: valid, ended on eos, scored.
fn usable_cd(c: &LineCandidate) -> Option<f64> {
    (c.valid && c.finish == "eos")
        .then_some(c.cd_1e3)
        .flatten()
        .filter(|d| d.is_finite())
}

/// A candidate's tokens in canonical order: re-tokenized from its decoded mesh.
fn canonical(c: &LineCandidate, index: u64) -> Result<Vec<u16>, EvalError> {
    let mesh = detokenize(&c.tokens).map_err(|e| EvalError::InvalidSetting {
        name: "pool",
        reason: format!("item {index}: a candidate does not decode: {e}"),
    })?;
    Ok(tokenize(&mesh).tokens)
}

fn export_line(line: &Line, cfg: &ExportConfig) -> Result<Result<Exported, Skip>, EvalError> {
    let Some((best, worst, candidate_cds)) = ranked(line) else {
        return Ok(Err(Skip::NoCandidate));
    };
    let best_cd = best.cd_1e3.unwrap_or(f64::INFINITY);
    if cfg.targets == ExportTargets::Pair && worst.cd_1e3 <= best.cd_1e3 {
        return Ok(Err(Skip::NoCandidate));
    }
    if cfg.max_cd_1e3.is_some_and(|m| best_cd > m) {
        return Ok(Err(Skip::OverMaxCd));
    }
    let sample_config = clean_config(cfg.image_size, cfg.max_seq_len);
    let sample = build_sample(Split::Train, line.train_seed, line.index, &sample_config)?;
    let mut pool_cfg = PoolConfig::new(PathBuf::new(), PathBuf::new());
    pool_cfg.train_seed = line.train_seed;
    let prepared = prepare(line.index, Ok(sample.clone()), &pool_cfg, cfg.image_size)?;
    let (Some(job), Some(kind)) = (prepared.job, prepared.item.kind) else {
        return Ok(Err(Skip::NoCandidate));
    };
    if Some(kind) != line.kind {
        return Err(EvalError::InvalidSetting {
            name: "pool",
            reason: format!(
                "item {} was pooled as {:?} but rebuilds as {kind:?}: another train seed or corpus",
                line.index, line.kind
            ),
        });
    }
    let kept_tokens = tokenize(&job.kept).tokens;
    let mut listed = Vec::new();
    let targets = match cfg.targets {
        ExportTargets::Best => vec![canonical(best, line.index)?],
        ExportTargets::BestAndTruth => vec![
            canonical(best, line.index)?,
            tokenize(&prepared.target).tokens,
        ],
        ExportTargets::Pair => vec![canonical(best, line.index)?, canonical(worst, line.index)?],
        ExportTargets::All => {
            let mut all = Vec::new();
            for (k, c) in line.candidates.iter().enumerate() {
                let Some(cd) = usable_cd(c) else { continue };
                let tokens = canonical(c, line.index)?;
                if kept_tokens.len() + tokens.len() + 2 > cfg.max_seq_len {
                    continue;
                }
                listed.push(CandidateRecord {
                    record: 0,
                    train_seed: line.train_seed,
                    index: line.index,
                    candidate: k,
                    cd_1e3: cd,
                    sketch_chamfer_1e3: c.sketch.as_ref().map(|s| s.chamfer_1e3),
                });
                all.push(tokens);
            }
            all
        }
    };
    if targets.is_empty() {
        return Ok(Err(Skip::TooLong));
    }
    let longest = targets.iter().map(Vec::len).max().unwrap_or(0);
    if kept_tokens.len() + longest + 2 > cfg.max_seq_len {
        return Ok(Err(Skip::TooLong));
    }
    let mut sketch = job.strokes.keep.pack_bits();
    sketch.extend(job.strokes.edit.pack_bits());
    let (del_tokens, del_labels, del_features) = match kind {
        ItemKind::Edit => (
            sample.del_tokens.clone(),
            sample.del_labels.clone(),
            sample.del_features.clone(),
        ),
        ItemKind::Scratch => {
            let complete = &sample.complete;
            let t = tokenize(complete);
            let labels = deletion_labels(complete, &t, complete);
            let features = mesh_vertex_features(&job.strokes, &job.camera, complete, &t.tokens)?;
            (t.tokens, labels, features)
        }
    };
    if del_tokens.len() + 2 > cfg.max_seq_len {
        return Ok(Err(Skip::TooLong));
    }
    let record = |target_tokens: Vec<u16>| ShardRecord {
        kept_tokens: kept_tokens.clone(),
        target_tokens,
        del_tokens: del_tokens.clone(),
        del_labels: del_labels.clone(),
        del_features: Some(del_features.clone()),
        sketch: sketch.clone(),
        category: u8::try_from(sample.category.index()).unwrap_or(u8::MAX),
        shape_seed: sample.shape_seed,
        view: [job.camera.azimuth_deg(), job.camera.elevation_deg()],
        scratch: kept_tokens.is_empty(),
    };
    Ok(Ok(Exported {
        records: targets.into_iter().map(record).collect(),
        listed,
        best_cd,
        candidate_cds,
    }))
}

/// Writes the dataset and `pool-export.json` into `cfg.out`; the manifest is written last, so
/// a directory with one is complete.
pub fn export_pool(cfg: &ExportConfig) -> Result<ExportSummary, EvalError> {
    if cfg.pools.is_empty() {
        return Err(EvalError::InvalidSetting {
            name: "pool",
            reason: "no pool file given".to_owned(),
        });
    }
    // Pools of one model over the same items (say one held to the sketch, one not) are one
    // pool with more candidates per item: their inputs are the same samples.
    let mut lines: BTreeMap<(u64, u64), Line> = BTreeMap::new();
    for p in &cfg.pools {
        for l in read_lines(p)? {
            match lines.entry((l.train_seed, l.index)) {
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert(l);
                }
                std::collections::btree_map::Entry::Occupied(mut e) => {
                    e.get_mut().candidates.extend(l.candidates);
                }
            }
        }
    }
    let lines: Vec<Line> = lines.into_values().collect();
    let outcomes: Vec<Result<Result<Exported, Skip>, EvalError>> =
        crate::suite::thread_pool(cfg.threads)?
            .install(|| lines.par_iter().map(|l| export_line(l, cfg)).collect());
    let mut summary = ExportSummary {
        items: lines.len(),
        items_exported: 0,
        items_without_candidate: 0,
        items_over_max_cd: 0,
        items_too_long: 0,
        records: 0,
        scratch_records: 0,
        mean_best_cd_1e3: 0.0,
        mean_candidate_cd_1e3: 0.0,
        targets: cfg.targets,
        max_cd_1e3: cfg.max_cd_1e3,
        pools: cfg.pools.clone(),
    };
    let mut records = Vec::new();
    let mut listed = Vec::new();
    let (mut best_sum, mut cand_sum, mut cand_n) = (0.0, 0.0, 0usize);
    for o in outcomes {
        match o? {
            Ok(e) => {
                summary.items_exported += 1;
                best_sum += e.best_cd;
                cand_sum += e.candidate_cds.iter().sum::<f64>();
                cand_n += e.candidate_cds.len();
                for mut c in e.listed {
                    c.record = listed.len();
                    listed.push(c);
                }
                records.extend(e.records);
            }
            Err(Skip::NoCandidate) => summary.items_without_candidate += 1,
            Err(Skip::OverMaxCd) => summary.items_over_max_cd += 1,
            Err(Skip::TooLong) => summary.items_too_long += 1,
        }
    }
    if records.is_empty() {
        return Err(EvalError::InvalidSetting {
            name: "pool",
            reason: "no item of the pool has a usable candidate".to_owned(),
        });
    }
    summary.records = records.len();
    summary.scratch_records = records.iter().filter(|r| r.scratch).count();
    summary.mean_best_cd_1e3 = best_sum / summary.items_exported as f64;
    summary.mean_candidate_cd_1e3 = cand_sum / cand_n.max(1) as f64;

    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| EvalError::Io { path, source }
    };
    std::fs::create_dir_all(&cfg.out).map_err(io(&cfg.out))?;
    let mut shards = Vec::new();
    for chunk in records.chunks(SHARD_SIZE) {
        let file = shard_file_name(shards.len());
        write_shard(&cfg.out.join(&file), chunk, cfg.image_size as usize)?;
        shards.push(ShardEntry {
            file,
            count: chunk.len(),
        });
    }
    if cfg.targets == ExportTargets::All {
        let path = cfg.out.join("candidates.jsonl");
        let mut text = String::new();
        for c in &listed {
            text.push_str(&serde_json::to_string(c)?);
            text.push('\n');
        }
        std::fs::write(&path, text).map_err(io(&path))?;
    }
    let summary_path = cfg.out.join("pool-export.json");
    std::fs::write(&summary_path, serde_json::to_vec_pretty(&summary)?)
        .map_err(io(&summary_path))?;
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        sequence_layout: SEQUENCE_LAYOUT.to_string(),
        quant_bins: QuantizedMesh::BINS,
        image_size: cfg.image_size,
        split: Split::Train.name().to_string(),
        seed: lines[0].train_seed,
        count: records.len(),
        scratch_fraction: summary.scratch_records as f64 / records.len() as f64,
        part_fraction: 0.0,
        categories: Category::ALL.iter().map(|c| c.name().to_string()).collect(),
        shards,
    };
    manifest.write(&cfg.out)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_data::sample::build_sample;
    use meshpad_data::shard::read_shard;
    use serde_json::json;

    const SIZE: u32 = 128;
    const MAX_LEN: usize = 2048;

    fn config(dir: &Path, pools: Vec<PathBuf>, targets: ExportTargets) -> ExportConfig {
        ExportConfig {
            pools,
            out: dir.join("data"),
            image_size: SIZE,
            max_seq_len: MAX_LEN,
            max_cd_1e3: None,
            targets,
            threads: 1,
        }
    }

    /// Item `i` as the pool would have it: its kind and its ground-truth target.
    fn item(i: u64) -> (ItemKind, QuantizedMesh) {
        let s = build_sample(Split::Train, 1, i, &clean_config(SIZE, MAX_LEN)).unwrap();
        let p = prepare(
            i,
            Ok(s),
            &PoolConfig::new(PathBuf::new(), PathBuf::new()),
            SIZE,
        )
        .unwrap();
        (p.item.kind.unwrap(), p.target)
    }

    fn candidate(tokens: &[u16], finish: &str, cd: f64) -> serde_json::Value {
        json!({"tokens": tokens, "finish": finish, "valid": true, "cd_1e3": cd, "faces": 1,
               "sketch": {"chamfer_1e3": cd / 2.0}})
    }

    fn write_pool(path: &Path, items: &[serde_json::Value]) {
        let text: String = items.iter().map(|v| format!("{v}\n")).collect();
        std::fs::write(path, text).unwrap();
    }

    #[test]
    fn the_best_eos_candidate_becomes_the_target_of_the_pooled_input() {
        let dir = std::env::temp_dir().join(format!("meshpad-pool-ds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        // One edit item and one from-scratch item among the first training samples.
        let (mut edit, mut scratch) = (None, None);
        for i in 0..40 {
            match item(i) {
                (ItemKind::Edit, t) if edit.is_none() => edit = Some((i, t)),
                (ItemKind::Scratch, t) if scratch.is_none() => scratch = Some((i, t)),
                _ => {}
            }
        }
        let (edit, scratch) = (edit.unwrap(), scratch.unwrap());
        let truth = |t: &QuantizedMesh| tokenize(t).tokens;
        // A far candidate, one nearer that did not end on eos (never chosen), and the truth
        // itself as the nearest usable one; for the scratch item the truth sits in a second
        // file, as a second pool of the same items gives it.
        let lone = truth(
            &QuantizedMesh::from_grid(vec![[0, 0, 0], [9, 0, 0], [0, 9, 0]], vec![[0, 1, 2]])
                .unwrap(),
        );
        let a = dir.join("a.jsonl");
        let b = dir.join("b.jsonl");
        write_pool(
            &a,
            &[
                json!({"train_seed": 1, "index": edit.0, "kind": "edit", "candidates": [
                    candidate(&lone, "eos", 50.0),
                    candidate(&lone, "max-length", 1.0),
                    candidate(&truth(&edit.1), "eos", 2.0),
                ]}),
                json!({"train_seed": 1, "index": scratch.0, "kind": "scratch", "candidates": [
                    candidate(&lone, "eos", 40.0),
                ]}),
            ],
        );
        write_pool(
            &b,
            &[
                json!({"train_seed": 1, "index": scratch.0, "kind": "scratch", "candidates": [
                    candidate(&truth(&scratch.1), "eos", 3.0),
                ]}),
            ],
        );
        let cfg = config(&dir, vec![a.clone(), b.clone()], ExportTargets::Best);
        let s = export_pool(&cfg).unwrap();
        assert_eq!((s.items, s.items_exported, s.records), (2, 2, 2));
        assert!((s.mean_best_cd_1e3 - 2.5).abs() < 1e-9);
        let manifest: serde_json::Value =
            serde_json::from_slice(&std::fs::read(cfg.out.join("manifest.json")).unwrap()).unwrap();
        assert_eq!(manifest["count"], 2);
        let records = read_shard(&cfg.out.join("shard-00000.safetensors")).unwrap();
        let (first, second) = if edit.0 < scratch.0 { (0, 1) } else { (1, 0) };
        // The edit record is the clean training sample itself when its best candidate is the
        // truth: same sketch, view, kept mesh and deletion fields.
        let clean = build_sample(Split::Train, 1, edit.0, &clean_config(SIZE, MAX_LEN)).unwrap();
        assert_eq!(records[first], clean.to_record());
        let r = &records[second];
        assert_eq!(r.target_tokens, truth(&scratch.1));
        assert!(r.scratch && r.kept_tokens.is_empty() && r.sketch.iter().any(|&b| b != 0));
        assert!(r.del_labels.iter().all(|&l| l != 0));
        assert_eq!(r.del_features.as_ref().unwrap().len(), r.del_tokens.len());

        // The truth as a second record of each input; a CD cut drops the far item.
        let mut cfg = config(&dir, vec![a.clone()], ExportTargets::BestAndTruth);
        cfg.max_cd_1e3 = Some(10.0);
        let s = export_pool(&cfg).unwrap();
        assert_eq!(
            (s.items_exported, s.items_over_max_cd, s.records),
            (1, 1, 2)
        );
        let records = read_shard(&cfg.out.join("shard-00000.safetensors")).unwrap();
        assert_eq!(records[0], records[1]);

        // A pair: the nearest usable candidate, then the farthest; an item whose only usable
        // candidate is the truth gives no pair.
        let mut cfg = config(&dir, vec![a.clone()], ExportTargets::Pair);
        cfg.out = dir.join("pairs");
        let s = export_pool(&cfg).unwrap();
        assert_eq!(
            (s.items_exported, s.items_without_candidate, s.records),
            (1, 1, 2)
        );
        let records = read_shard(&cfg.out.join("shard-00000.safetensors")).unwrap();
        assert_eq!(records[0].target_tokens, truth(&edit.1));
        assert_eq!(records[1].target_tokens, lone);
        assert_eq!(records[0].sketch, records[1].sketch);

        // Every usable candidate, in pool order, each listed with its item and CD; the one
        // that did not end on eos is left out.
        let mut cfg = config(&dir, vec![a.clone(), b.clone()], ExportTargets::All);
        cfg.out = dir.join("all");
        let s = export_pool(&cfg).unwrap();
        assert_eq!((s.items_exported, s.records), (2, 4));
        let records = read_shard(&cfg.out.join("shard-00000.safetensors")).unwrap();
        let listed: Vec<serde_json::Value> =
            std::fs::read_to_string(cfg.out.join("candidates.jsonl"))
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
        assert_eq!(listed.len(), 4);
        for (k, l) in listed.iter().enumerate() {
            assert_eq!(l["record"], k);
        }
        let edit_rows: Vec<_> = listed.iter().filter(|l| l["index"] == edit.0).collect();
        assert_eq!(
            edit_rows
                .iter()
                .map(|l| (
                    l["candidate"].as_u64().unwrap(),
                    l["cd_1e3"].as_f64().unwrap()
                ))
                .collect::<Vec<_>>(),
            vec![(0, 50.0), (2, 2.0)]
        );
        let r2 = edit_rows[1]["record"].as_u64().unwrap() as usize;
        assert_eq!(records[r2].target_tokens, truth(&edit.1));

        // Nothing usable is an error, not an empty dataset.
        let c = dir.join("c.jsonl");
        write_pool(
            &c,
            &[
                json!({"train_seed": 1, "index": edit.0, "kind": "edit", "candidates": [
                    candidate(&lone, "face-limit", 1.0),
                ]}),
            ],
        );
        let mut cfg = config(&dir, vec![c], ExportTargets::Best);
        cfg.out = dir.join("none");
        assert!(export_pool(&cfg).is_err());
        assert!(!cfg.out.join("manifest.json").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
