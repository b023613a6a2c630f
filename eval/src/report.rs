//! The evaluation report: its JSON shape ([`Report`]), the markdown summary and the PNG
//! gallery, and writing all three (plus the output meshes) to a directory.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};
use meshpad_mesh::metrics::TopologyStats;
use serde::Serialize;

use crate::by_category::CategoryFigures;
use crate::deletion::{RuleFigures, SampleFigures};
use crate::error::EvalError;
use crate::rerank_study::{CandidateRecord, RerankStudy};
use meshpad_pipeline::{GenerationSettings, RuleKind};

/// Mean topology statistics of a set of meshes (the paper's appendix table).
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TopologySummary {
    /// Meshes summarised.
    pub meshes: usize,
    /// Mean face count.
    pub faces: f64,
    /// Mean distinct vertex count.
    pub vertices: f64,
    /// Mean connected components.
    pub components: f64,
    /// Mean percentage of non-manifold edges.
    pub non_manifold_edges_pct: f64,
    /// Mean self-intersecting face pairs.
    pub self_intersections: f64,
    /// Share of meshes with at least one self-intersection.
    pub self_intersecting_fraction: f64,
}

impl TopologySummary {
    /// Means over `stats`.
    pub fn of(stats: &[TopologyStats]) -> TopologySummary {
        let n = stats.len();
        if n == 0 {
            return TopologySummary::default();
        }
        let mean = |f: &dyn Fn(&TopologyStats) -> f64| stats.iter().map(f).sum::<f64>() / n as f64;
        TopologySummary {
            meshes: n,
            faces: mean(&|s| s.faces as f64),
            vertices: mean(&|s| s.vertices as f64),
            components: mean(&|s| s.components as f64),
            non_manifold_edges_pct: mean(&|s| s.non_manifold_edges_pct),
            self_intersections: mean(&|s| s.self_intersections as f64),
            self_intersecting_fraction: mean(&|s| f64::from(u8::from(s.self_intersections > 0))),
        }
    }
}

/// Topology of the outputs beside the test data's own.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TopologyTable {
    /// The ground-truth test meshes `M_c`.
    pub test_data: TopologySummary,
    /// Outputs of the shipped settings (valid ones).
    pub outputs: TopologySummary,
    /// Outputs without the speculator.
    pub outputs_no_spec: TopologySummary,
    /// Meshes retrieved by the baseline.
    pub retrieval: TopologySummary,
}

/// A file of `--meshes` that did not import.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImportFailure {
    /// The file, relative to the mesh directory.
    pub file: String,
    /// The importer's error.
    pub error: String,
}

/// One generation-from-scratch sample.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleRecord {
    /// Test sample index (user meshes: mesh number x 5 + view number).
    pub index: u64,
    /// Category.
    pub category: String,
    /// The target's file, relative to the mesh directory (user meshes only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Evaluation view name.
    pub view: String,
    /// Ground-truth faces.
    pub target_faces: usize,
    /// Whether the shipped settings gave a valid mesh.
    pub valid: bool,
    /// Faces of the chosen output (0 when invalid).
    pub faces: usize,
    /// Valid candidates out of those sampled.
    pub valid_candidates: usize,
    /// Index of the chosen candidate.
    pub chosen: Option<usize>,
    /// Decode steps from the sample's first candidate joining the batch to its end (what its
    /// decoding would take alone, in steps; [`meshpad_pipeline::Outcome::steps`]).
    pub decode_steps: usize,
    /// Tokens its candidates decoded, dropped ones included.
    pub decode_tokens: usize,
    /// CD of the chosen output.
    pub cd_1e3: Option<f64>,
    /// CD of candidate 0.
    pub cd_1e3_single: Option<f64>,
    /// CD without the speculator.
    pub cd_1e3_no_spec: Option<f64>,
    /// CD of the retrieved training shape.
    pub retrieval_cd_1e3: Option<f64>,
    /// CD of what the product returns: the model's choice or the library's fitted item,
    /// whichever [`meshpad_pipeline::source::library_wins`] picks.
    pub product_cd_1e3: Option<f64>,
    /// CD of the library's best fitted item alone.
    pub library_cd_1e3: Option<f64>,
    /// Which source the product took: `model` or `library`.
    pub source: String,
    /// The library item fitted (its path), when there was one.
    pub library_item: Option<String>,
    /// Where the fit put it.
    pub library_fit: Option<meshpad_pipeline::library::Placement>,
    /// How the fitted item's render matches the strokes (what the product compares with the
    /// model's choice).
    pub library_sketch: Option<meshpad_pipeline::rerank::SketchMatch>,
    /// Shapes of the prior the sample's candidates were compared with (0: the prior was not
    /// used, or no shape's sketch came near enough).
    pub neighbours: usize,
    /// Sketch alignment of the chosen output.
    pub sketch_cd_1e3: Option<f64>,
    /// Share of the chosen output's rendered coverage outside the input's silhouette
    /// ([`crate::metrics::coverage_outside_silhouette`]).
    pub outside_silhouette: Option<f64>,
    /// The same share for the target itself: what the measure reads on a perfect output.
    pub target_outside_silhouette: Option<f64>,
    /// The chosen output's file, relative to the report directory.
    pub mesh_file: Option<String>,
    /// Every candidate of the run, in seed order (the reranking study's data).
    pub candidates: Vec<CandidateRecord>,
}

/// One editing sample (addition and deletion).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EditRecord {
    /// Test sample index.
    pub index: u64,
    /// Category.
    pub category: String,
    /// Faces of `M_k`, `M_r`.
    pub kept_faces: usize,
    /// Faces of `M_r`.
    pub target_faces: usize,
    /// Whether the addition gave a valid mesh.
    pub valid: bool,
    /// Faces added.
    pub added_faces: usize,
    /// CD (x1e-3, in the sample's frame) of the added part against `M_r`.
    pub addition_cd_1e3: Option<f64>,
    /// Kept faces found in the merged mesh, out of `kept_faces`.
    pub kept_faces_preserved: usize,
    /// Deletion vertex F1 on this sample.
    pub deletion_vertex_f1: f64,
    /// Deletion face F1 on this sample.
    pub deletion_face_f1: f64,
    /// The merged output's file, relative to the report directory.
    pub mesh_file: Option<String>,
}

/// Wall times of the phases, seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Timings {
    /// Building the test set.
    pub test_set_s: f64,
    /// Finding each generation job's neighbours in the shape prior.
    pub prior_s: f64,
    /// Generation with the shipped settings (decode + rerank).
    pub generation_s: f64,
    /// Generation without the speculator.
    pub generation_no_spec_s: f64,
    /// Building the retrieval index and querying it.
    pub retrieval_s: f64,
    /// Editing: addition.
    pub addition_s: f64,
    /// Editing: deletion.
    pub deletion_s: f64,
    /// Metrics, topology, report files.
    pub metrics_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// How the run was set up.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunInfo {
    /// What was evaluated: `test`, `test-novel`, or `meshes` (a directory of user meshes).
    pub split: String,
    /// The mesh directory (`meshes` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meshes_dir: Option<String>,
    /// Meshes imported from it, each sketched in the five views (`meshes` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meshes_imported: Option<usize>,
    /// Models directory.
    pub models: String,
    /// Addition model: width, decoder blocks, max sequence length.
    pub addition_model: String,
    /// Deletion model: width, blocks, threshold.
    pub deletion_model: String,
    /// Shapes in the models' shape prior (0: none shipped with them).
    pub prior_shapes: usize,
    /// `--limit` (user meshes: meshes, each giving five samples).
    pub limit: usize,
    /// Test dataset seed.
    pub test_seed: u64,
    /// Training dataset seed of the retrieval index.
    pub train_seed: u64,
    /// Kernel threads.
    pub threads: usize,
    /// The engine backend that ran the models (ISA, threads, KV cache).
    pub backend: String,
    /// Sequences decoded together.
    pub max_batch: usize,
    /// Sketch side in pixels.
    pub image_size: usize,
    /// Points per surface for 3D Chamfer.
    pub cd_samples: usize,
    /// Seed of the 3D Chamfer sampling.
    pub cd_seed: u64,
}

/// The whole report (report.json). The headline keys come first; `null` means the metric had
/// no valid sample to average.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Generation-from-scratch samples evaluated.
    pub samples: usize,
    /// CD x1e-3 of the product: per sample the model's choice or the library's fitted item,
    /// as the shipped recipe picks (valid outputs).
    pub product_cd_1e3: Option<f64>,
    /// CD x1e-3 of the model alone (the same as `cd_1e3`).
    pub model_cd_1e3: Option<f64>,
    /// CD x1e-3 of the library's best fitted item alone.
    pub library_cd_1e3: Option<f64>,
    /// Share of samples where the product returned the library's item.
    pub library_won_fraction: f64,
    /// `1 - product_cd_1e3 / retrieval_cd_1e3`.
    pub product_cd_reduction_vs_retrieval: Option<f64>,
    /// Seconds the library's fits took over all samples.
    pub library_s: f64,
    /// CD x1e-3 of the shipped settings (valid outputs; see `valid_fraction`).
    pub cd_1e3: Option<f64>,
    /// CD x1e-3 of one sample, no reranking (candidate 0 of the same run).
    pub cd_1e3_single: Option<f64>,
    /// CD x1e-3 of the retrieval baseline.
    pub retrieval_cd_1e3: Option<f64>,
    /// CD x1e-3 of the shipped settings decoded one token per step.
    pub cd_1e3_no_spec: Option<f64>,
    /// Share of samples whose shipped-settings output is a valid, non-empty mesh.
    pub valid_fraction: f64,
    /// Same for candidate 0.
    pub valid_fraction_single: f64,
    /// Same without the speculator (null when not measured: `--generation-only`).
    pub valid_fraction_no_spec: Option<f64>,
    /// Sketch alignment (2D Chamfer x1e-3) of the shipped outputs.
    pub sketch_cd_1e3: Option<f64>,
    /// Sketch alignment of candidate 0.
    pub sketch_cd_1e3_single: Option<f64>,
    /// Sketch alignment without the speculator.
    pub sketch_cd_1e3_no_spec: Option<f64>,
    /// Sketch alignment of the retrieved shapes.
    pub retrieval_sketch_cd_1e3: Option<f64>,
    /// Mean share of the shipped outputs' rendered coverage outside the input silhouette.
    pub outside_silhouette: Option<f64>,
    /// The same for candidate 0.
    pub outside_silhouette_single: Option<f64>,
    /// The same for the retrieved shapes.
    pub retrieval_outside_silhouette: Option<f64>,
    /// The same for the targets (the measure's floor: rasterisation and gap closing).
    pub target_outside_silhouette: Option<f64>,
    /// `1 - cd_1e3 / retrieval_cd_1e3` (the done criterion wants >= 0.22).
    pub cd_reduction_vs_retrieval: Option<f64>,
    /// `cd_1e3 / cd_1e3_no_spec - 1` (the done criterion wants <= 0.10).
    pub speculator_cd_cost: Option<f64>,
    /// Editing samples evaluated by addition (the first of the `deletion_samples`).
    pub addition_samples: usize,
    /// Editing samples the deletion metrics pool.
    pub deletion_samples: usize,
    /// CD x1e-3 of the added part against `M_r`, in the sample's frame.
    pub addition_cd_1e3: Option<f64>,
    /// Share of editing samples with a valid addition.
    pub addition_valid_fraction: Option<f64>,
    /// Kept faces found exactly in the merged mesh, over all kept faces.
    pub kept_faces_preserved_fraction: Option<f64>,
    /// Deleted-vertex precision, pooled over samples.
    pub deletion_vertex_precision: Option<f64>,
    /// Deleted-vertex recall.
    pub deletion_vertex_recall: Option<f64>,
    /// Deleted-vertex F1.
    pub deletion_vertex_f1: Option<f64>,
    /// Deleted-face precision.
    pub deletion_face_precision: Option<f64>,
    /// Deleted-face recall.
    pub deletion_face_recall: Option<f64>,
    /// Deleted-face F1.
    pub deletion_face_f1: Option<f64>,
    /// The rule the headline deletion figures are of.
    pub deletion_rule: RuleKind,
    /// Both rules side by side (vertex, then part) on the same model outputs; empty where
    /// editing was not evaluated.
    pub deletion_rules: Vec<RuleFigures>,
    /// Per deletion sample, each of `deletion_rules` in order.
    pub deletion_per_sample: Vec<SampleFigures>,
    /// The part rules of a tuning sweep (`--deletion-sweep`), else empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub deletion_sweep: Vec<RuleFigures>,
    /// Whether the editing metrics (addition and deletion) were measured. They need an edit's
    /// ground truth (`M_k`, `M_r`, per-vertex deletion labels), which a test split has and a
    /// directory of user meshes does not; when false they are null and `editing_note` says
    /// why.
    pub editing_evaluated: bool,
    /// Why the editing metrics are null, when they are.
    pub editing_note: Option<String>,
    /// Generated tokens per second with the shipped settings (all candidates, batched).
    pub tokens_per_s: f64,
    /// Same, one token per step.
    pub tokens_per_s_no_spec: f64,
    /// Same, for the editing additions.
    pub tokens_per_s_addition: Option<f64>,
    /// Training shapes in the retrieval index.
    pub retrieval_size: usize,
    /// Milliseconds per retrieval query (renders of the index amortised over the queries).
    pub retrieval_ms_per_query: f64,
    /// The settings `cd_1e3` measures.
    pub settings: GenerationSettings,
    /// Every reranking rule on this run's candidates, and the oracle.
    pub rerank: RerankStudy,
    /// Topology of outputs and test data.
    pub topology: TopologyTable,
    /// The figures per category, by category name.
    pub per_category: BTreeMap<String, CategoryFigures>,
    /// Files of `--meshes` that did not import (empty for a test split).
    pub import_failures: Vec<ImportFailure>,
    /// Phase timings.
    pub timings: Timings,
    /// Run setup.
    pub run: RunInfo,
    /// How each metric is computed.
    pub method: Vec<String>,
    /// Per generation sample.
    pub per_sample: Vec<SampleRecord>,
    /// Per editing sample.
    pub editing: Vec<EditRecord>,
}

/// One gallery row: sketch, ground truth, output, retrieval (same size).
#[derive(Debug, Clone, PartialEq)]
pub struct GalleryRow {
    /// The tiles, left to right.
    pub tiles: Vec<RgbImage>,
}

/// Lays rows of equal-size tiles out on white with 4 px gutters.
pub fn gallery(rows: &[GalleryRow]) -> RgbImage {
    const GAP: u32 = 4;
    let tile = rows
        .first()
        .and_then(|r| r.tiles.first())
        .map_or(1, |t| t.width().max(t.height()));
    let cols = rows.iter().map(|r| r.tiles.len()).max().unwrap_or(0) as u32;
    let w = cols * (tile + GAP) + GAP;
    let h = rows.len() as u32 * (tile + GAP) + GAP;
    let mut img = RgbImage::from_pixel(w.max(1), h.max(1), Rgb([255, 255, 255]));
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.tiles.iter().enumerate() {
            let (x0, y0) = (GAP + c as u32 * (tile + GAP), GAP + r as u32 * (tile + GAP));
            image::imageops::overlay(&mut img, t, i64::from(x0), i64::from(y0));
            // A thin grey frame so white-on-white tiles stay legible.
            for i in 0..t.width().min(tile) {
                for (x, y) in [
                    (x0 + i, y0),
                    (x0 + i, y0 + tile - 1),
                    (x0, y0 + i),
                    (x0 + tile - 1, y0 + i),
                ] {
                    if x < img.width() && y < img.height() {
                        img.put_pixel(x, y, Rgb([200, 200, 200]));
                    }
                }
            }
        }
    }
    img
}

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".to_owned(), |v| format!("{:.1}%", 100.0 * v))
}

/// The reranking study: mean 3D CD of each rule's choices at each candidate count.
fn rerank_table(s: &mut String, r: &Report) {
    let st = &r.rerank;
    let counts: Vec<usize> = st.oracle.iter().map(|o| o.candidates).collect();
    if counts.is_empty() {
        return;
    }
    let _ = writeln!(s, "## Reranking rules on this run's candidates\n");
    let _ = writeln!(
        s,
        "Mean 3D CD x1e-3 of each rule's choice among the first n candidates; worse/better: samples where the choice at n = {} loses to or beats candidate 0 in 3D; Spearman: mean within-sample rank correlation of the rule's preference with 3D CD.\n",
        st.candidates
    );
    let head: Vec<String> = counts.iter().map(|n| format!("n = {n}")).collect();
    let _ = writeln!(
        s,
        "| rule | {} | worse / better | Spearman |",
        head.join(" | ")
    );
    let _ = writeln!(s, "| --- |{} ---: | ---: |", " ---: |".repeat(counts.len()));
    for rule in &st.rules {
        let cells: Vec<String> = rule.by_count.iter().map(|c| opt(c.cd_1e3, 2)).collect();
        let last = rule.by_count.last();
        let _ = writeln!(
            s,
            "| {}{} | {} | {} / {} | {} |",
            rule.rule,
            if rule.shipped { " (shipped)" } else { "" },
            cells.join(" | "),
            last.map_or(0, |c| c.worse_than_first),
            last.map_or(0, |c| c.better_than_first),
            opt(rule.spearman_with_3d, 2)
        );
    }
    let cells: Vec<String> = st.oracle.iter().map(|c| opt(c.cd_1e3, 2)).collect();
    let _ = writeln!(s, "| oracle (lowest 3D CD) | {} | | |\n", cells.join(" | "));
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("n/a".to_owned(), |v| format!("{v:.digits$}"))
}

/// The markdown summary (report.md).
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let s_ = &r.settings;
    match (&r.run.meshes_dir, r.run.meshes_imported) {
        (Some(dir), Some(n)) => {
            let _ = writeln!(s, "# MeshPad evaluation: user meshes in `{dir}`\n");
            let _ = writeln!(
                s,
                "{n} meshes imported ({} failed), each sketched in the five evaluation views: {} generation samples; models `{}` (addition: {}; deletion: {}).\n",
                r.import_failures.len(), r.samples, r.run.models, r.run.addition_model, r.run.deletion_model
            );
        }
        _ => {
            let _ = writeln!(s, "# MeshPad evaluation: {} split\n", r.run.split);
            let _ = writeln!(
                s,
                "{} generation samples, {} editing samples for addition and {} for deletion; models `{}` (addition: {}; deletion: {}).\n",
                r.samples, r.addition_samples, r.deletion_samples, r.run.models, r.run.addition_model, r.run.deletion_model
            );
        }
    }
    let _ = writeln!(
        s,
        "Shipped settings: {} candidate(s), temperature {}, top-k {}, top-p {}, speculator {}, at most {} faces.\n",
        s_.candidates, s_.temperature, s_.top_k, s_.top_p, if s_.use_speculator { "on" } else { "off" }, s_.max_faces
    );
    let _ = writeln!(s, "## Generation from scratch (five evaluation views)\n");
    let _ = writeln!(
        s,
        "| method | CD x1e-3 | valid | sketch CD x1e-3 | tokens/s |"
    );
    let _ = writeln!(s, "| --- | ---: | ---: | ---: | ---: |");
    let _ = writeln!(
        s,
        "| MeshPad product: the model's and the library's candidates ({:.0}% library) | {} | {:.1}% | | |",
        100.0 * r.library_won_fraction,
        opt(r.product_cd_1e3, 2),
        100.0 * r.valid_fraction,
    );
    let _ = writeln!(
        s,
        "| library items fitted to the sketch, alone | {} | | | {:.1} s in all |",
        opt(r.library_cd_1e3, 2),
        r.library_s,
    );
    let _ = writeln!(
        s,
        "| MeshPad model alone, shipped settings | {} | {:.1}% | {} | {:.0} |",
        opt(r.cd_1e3, 2),
        100.0 * r.valid_fraction,
        opt(r.sketch_cd_1e3, 2),
        r.tokens_per_s
    );
    let _ = writeln!(
        s,
        "| single sample, no reranking | {} | {:.1}% | {} | (same run) |",
        opt(r.cd_1e3_single, 2),
        100.0 * r.valid_fraction_single,
        opt(r.sketch_cd_1e3_single, 2)
    );
    let _ = writeln!(
        s,
        "| without speculator (one token per step) | {} | {} | {} | {:.0} |",
        opt(r.cd_1e3_no_spec, 2),
        r.valid_fraction_no_spec
            .map_or("n/a".to_owned(), |v| format!("{:.1}%", 100.0 * v)),
        opt(r.sketch_cd_1e3_no_spec, 2),
        r.tokens_per_s_no_spec
    );
    let _ = writeln!(
        s,
        "| retrieval from {} training shapes | {} | 100.0% | {} | {:.1} ms/query |\n",
        r.retrieval_size,
        opt(r.retrieval_cd_1e3, 2),
        opt(r.retrieval_sketch_cd_1e3, 2),
        r.retrieval_ms_per_query
    );
    let _ = writeln!(
        s,
        "Geometry outside the sketch (share of rendered coverage outside the input's filled strokes, 1 px tolerance): shipped {}, single sample {}, retrieval {}, targets {}.\n",
        pct(r.outside_silhouette),
        pct(r.outside_silhouette_single),
        pct(r.retrieval_outside_silhouette),
        pct(r.target_outside_silhouette)
    );
    let _ = writeln!(
        s,
        "CD reduction against retrieval: {} (target >= 22%). Speculator CD cost: {} (target <= 10%).\n",
        pct(r.cd_reduction_vs_retrieval),
        pct(r.speculator_cd_cost)
    );
    rerank_table(&mut s, r);
    per_category_table(&mut s, r);
    let _ = writeln!(s, "## Editing\n");
    if !r.editing_evaluated {
        let _ = writeln!(
            s,
            "Not evaluated: {}\n",
            r.editing_note.as_deref().unwrap_or("no editing samples")
        );
    } else {
        editing_table(&mut s, r);
    }
    if !r.import_failures.is_empty() {
        let _ = writeln!(s, "## Files that did not import\n");
        for f in &r.import_failures {
            let _ = writeln!(s, "- `{}`: {}", f.file, f.error);
        }
        let _ = writeln!(s);
    }
    topology_and_method(&mut s, r);
    s
}

fn per_category_table(s: &mut String, r: &Report) {
    let variants = r
        .per_category
        .values()
        .any(|c| c.held_out_variant.is_some());
    let _ = writeln!(s, "## Per category\n");
    let _ = write!(s, "| category | samples | CD x1e-3 | retrieval CD x1e-3 | no speculator CD x1e-3 | valid | sketch CD x1e-3 | addition CD x1e-3 | deletion vertex F1 |");
    let _ = writeln!(s, "{}", if variants { " held-out variant |" } else { "" });
    let _ = write!(
        s,
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    let _ = writeln!(s, "{}", if variants { " --- |" } else { "" });
    for (name, c) in &r.per_category {
        let _ = write!(
            s,
            "| {name} | {} | {} | {} | {} | {:.1}% | {} | {} | {} |",
            c.samples,
            opt(c.cd_1e3, 2),
            opt(c.retrieval_cd_1e3, 2),
            opt(c.cd_1e3_no_spec, 2),
            100.0 * c.valid_fraction,
            opt(c.sketch_cd_1e3, 2),
            opt(c.addition_cd_1e3, 2),
            opt(c.deletion_vertex_f1, 3)
        );
        if variants {
            let _ = write!(s, " {} |", c.held_out_variant.as_deref().unwrap_or(""));
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s);
}

fn editing_table(s: &mut String, r: &Report) {
    let _ = writeln!(s, "| metric | value |");
    let _ = writeln!(s, "| --- | ---: |");
    let _ = writeln!(
        s,
        "| addition: CD x1e-3 of the added part vs M_r | {} |",
        opt(r.addition_cd_1e3, 2)
    );
    let _ = writeln!(
        s,
        "| addition: valid | {} |",
        pct(r.addition_valid_fraction)
    );
    let _ = writeln!(
        s,
        "| addition: kept faces preserved | {} |",
        pct(r.kept_faces_preserved_fraction)
    );
    let _ = writeln!(
        s,
        "| addition: tokens/s | {} |",
        opt(r.tokens_per_s_addition, 0)
    );
    let _ = writeln!(
        s,
        "| deletion: vertex precision / recall / F1 | {} / {} / {} |",
        opt(r.deletion_vertex_precision, 3),
        opt(r.deletion_vertex_recall, 3),
        opt(r.deletion_vertex_f1, 3)
    );
    let _ = writeln!(
        s,
        "| deletion: face precision / recall / F1 | {} / {} / {} |\n",
        opt(r.deletion_face_precision, 3),
        opt(r.deletion_face_recall, 3),
        opt(r.deletion_face_f1, 3)
    );
    if !r.deletion_rules.is_empty() {
        let _ = write!(s, "{}", rules_table(&r.deletion_rules));
    }
}

/// The deletion rules side by side, as markdown.
pub fn rules_table(rules: &[RuleFigures]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| deletion rule | vertex P / R / F1 | face P / R / F1 | face F1 (eq. 1 truth) | opened edges | damage edges | part accuracy |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for f in rules {
        let _ = writeln!(
            s,
            "| {} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} | {:.3} | {:.2} | {:.2} | {:.3} |",
            rule_label(f),
            f.vertex_precision,
            f.vertex_recall,
            f.vertex_f1,
            f.face_precision,
            f.face_recall,
            f.face_f1,
            f.face_f1_eq1,
            f.opened_edges_mean,
            f.damage_edges_mean,
            f.part_accuracy
        );
    }
    s.push('\n');
    s
}

/// A rule with its parameters, on one line.
pub fn rule_label(f: &RuleFigures) -> String {
    match f.rule {
        meshpad_engine::DeletionRule::Vertex { threshold } => format!("vertex (t {threshold})"),
        meshpad_engine::DeletionRule::Part(p) => format!(
            "part (t {}, hidden {}, whole {}, votes {})",
            p.threshold, p.hidden_weight, p.whole, p.face_votes
        ),
    }
}

fn topology_and_method(s: &mut String, r: &Report) {
    let _ = writeln!(s, "## Topology (means)\n");
    let _ = writeln!(s, "| meshes | n | faces | vertices | components | non-manifold edges % | self-intersections | self-intersecting share |");
    let _ = writeln!(
        s,
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for (name, t) in [
        ("test data", &r.topology.test_data),
        ("outputs (shipped)", &r.topology.outputs),
        ("outputs (no speculator)", &r.topology.outputs_no_spec),
        ("retrieval", &r.topology.retrieval),
    ] {
        let _ = writeln!(
            s,
            "| {name} | {} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.1}% |",
            t.meshes,
            t.faces,
            t.vertices,
            t.components,
            t.non_manifold_edges_pct,
            t.self_intersections,
            100.0 * t.self_intersecting_fraction
        );
    }
    let _ = writeln!(s, "\n## Method\n");
    for m in &r.method {
        let _ = writeln!(s, "- {m}");
    }
    let t = &r.timings;
    let _ = writeln!(
        s,
        "\n## Timings\n\nTotal {:.1} s on {} thread(s): test set {:.1} s, generation {:.1} s, without speculator {:.1} s, retrieval {:.1} s, addition {:.1} s, deletion {:.1} s, metrics and files {:.1} s.\n",
        t.total_s, r.run.threads, t.test_set_s, t.generation_s, t.generation_no_spec_s, t.retrieval_s, t.addition_s, t.deletion_s, t.metrics_s
    );
    let _ = writeln!(s, "Gallery (`gallery.png`), per row: input sketch, ground truth, output, retrieval; meshes shaded by normal in the sketch's view.");
}

fn write(path: PathBuf, bytes: &[u8]) -> Result<(), EvalError> {
    std::fs::write(&path, bytes).map_err(|source| EvalError::Io { path, source })
}

/// Writes report.json, report.md and gallery.png into `dir` (created if needed).
pub fn write_report(dir: &Path, report: &Report, gallery_img: &RgbImage) -> Result<(), EvalError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalError::Io {
        path: dir.to_owned(),
        source,
    })?;
    write(
        dir.join("report.json"),
        serde_json::to_string_pretty(report)?.as_bytes(),
    )?;
    write(dir.join("report.md"), markdown(report).as_bytes())?;
    let path = dir.join("gallery.png");
    gallery_img.save_with_format(&path, image::ImageFormat::Png)?;
    Ok(())
}
