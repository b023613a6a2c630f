//! `meshpad bench --requests`: real requests through the shipped recipe, stage by stage,
//! beside the bench's batch-8 decode rate measured in the same rounds.
//!
//! The requests are fixed: the README's generation (`examples/sketches/chair.png`, view
//! top-front-left), and on Debian assimp-testmodels' `STL/sphereWithHole.stl` (285 faces,
//! 1,064 kept tokens on the grid, view top-front) a draw (the old sketch is the pipeline's
//! own render of the mesh, the new one adds a rectangle's outline at 70-92% of the width and
//! 15-55% of the height, as `docs/measure/real-file-edits.sh` draws it) and an explicit add
//! of that rectangle (kept strokes the render, new strokes the rectangle). Seed 0, the
//! shipped settings (8 candidates).
//!
//! Each round decodes the batch-8 measure of `meshpad bench` once, and once more at each
//! request's own mean cache position (its kept tokens plus half a candidate's tokens, measured
//! in the warm-up: `batch8_at_own_context`, with the request's decode rate over it), then runs
//! every request
//! through two in-process pipelines over the same models: one whose candidates prefill their
//! shared prefix once (the shipped adder) and one where each candidate prefills its own
//! copy, and through a third that shares prefixes but toggles spare seeds (none where the
//! shipped settings have some, as many as the candidates where they have none; the order
//! rotates between rounds), and through a fourth that asks for the library's candidates beside
//! the model's (`--sources both`, `with_library` in each request's report). An adder wrapper
//! keeps the engine's totals of
//! each call: prefill, decode steps by the number of sequences live in them, tokens; on the
//! CPU backend, the thread time spent in attention. With `--compare-isa`, a fifth pipeline,
//! the shipped one on that backend, runs in the same rotation (`compare` in each request's
//! report: wall time, decode rate and their speedups). Figures are medians over rounds, ratios
//! the medians of each round's own ratio.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use anyhow::{bail, Context};
use meshpad_engine::{
    AdditionModel, Backend, CancelToken, DecodeBatch, DecodeStats, DeletionModel,
};
use meshpad_mesh::tokenizer::tokenize;
use meshpad_mesh::{Mesh, QuantizedMesh};
use meshpad_pipeline::input::{parse_view, SketchKind};
use meshpad_pipeline::local::{load_library, DEFAULT_MAX_BATCH};
use meshpad_pipeline::models::FaceEvent;
use meshpad_pipeline::{
    AddRequest, Added, Adder, EditOutcome, GenerationSettings, LocalAdder, LocalDeleter,
    ModelError, Options, Pipeline, Sources,
};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use serde_json::{json, Value};

use super::bench::{at_context, decode_rate, decode_requests, median, sketch};

/// Where Debian's assimp-testmodels puts its models (`MESHPAD_ASSIMP_MODELS` overrides).
fn assimp_models() -> PathBuf {
    std::env::var_os("MESHPAD_ASSIMP_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/share/assimp/models"))
}

/// An adder that keeps the engine's totals of its last call.
struct Recording<B: Backend> {
    inner: LocalAdder<B>,
    last: Mutex<DecodeStats>,
}

impl<B: Backend + Send + Sync> Adder for Recording<B>
where
    AdditionModel<B>: Send + Sync,
{
    fn image_size(&self) -> u32 {
        self.inner.image_size()
    }

    fn add_batch(
        &self,
        requests: &[AddRequest],
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<Vec<Added>, ModelError> {
        let out = self.inner.add_batch(requests, cancel, on_face)?;
        if let Some(a) = out.first() {
            *self.last.lock().unwrap_or_else(PoisonError::into_inner) = a.stats;
        }
        Ok(out)
    }
}

/// One fixed request.
enum Op {
    Generate(StrokeSet),
    Edit {
        mesh: Mesh,
        old: Bitmap,
        new: Bitmap,
    },
    Add {
        mesh: Mesh,
        strokes: StrokeSet,
    },
}

struct Request {
    name: &'static str,
    what: String,
    camera: Camera,
    op: Op,
}

impl Request {
    /// Tokens of the mesh the request keeps before its candidates (the draw erases
    /// nothing, so it keeps the whole mesh).
    fn kept_tokens(&self) -> usize {
        match &self.op {
            Op::Generate(_) => 0,
            Op::Edit { mesh, .. } | Op::Add { mesh, .. } => {
                tokenize(&QuantizedMesh::from_mesh(mesh)).tokens.len()
            }
        }
    }

    fn run(&self, p: &Pipeline) -> anyhow::Result<EditOutcome> {
        let (o, c) = (Options::default(), CancelToken::new());
        let out = match &self.op {
            Op::Generate(s) => p.generate(s, self.camera, &o, &c, &mut |_| {}),
            Op::Edit { mesh, old, new } => p.edit(mesh, self.camera, old, new, &o, &c, &mut |_| {}),
            Op::Add { mesh, strokes } => p.add(mesh, self.camera, strokes, &o, &c, &mut |_| {}),
        };
        out.with_context(|| format!("request {}", self.name))
    }
}

/// The outline of the rectangle the real-file edits draw, at `size`.
fn rectangle(size: u32) -> Bitmap {
    let s = f64::from(size);
    let mut b = Bitmap::new(size, size);
    b.outline_rect(
        (s * 0.70) as i64,
        (s * 0.15) as i64,
        (s * 0.92) as i64,
        (s * 0.55) as i64,
    );
    b
}

fn requests(p: &Pipeline, repo: &Path) -> anyhow::Result<Vec<Request>> {
    let size = p.image_size();
    let chair = repo.join("examples/sketches/chair.png");
    let bytes = std::fs::read(&chair).with_context(|| format!("reading {}", chair.display()))?;
    let sketch = meshpad_pipeline::input::read_sketch(&bytes, SketchKind::Drawing, size, "sketch")?;
    let mut out = vec![Request {
        name: "chair_generate",
        what: "generate examples/sketches/chair.png, view top-front-left".into(),
        camera: parse_view("top-front-left")?,
        op: Op::Generate(sketch),
    }];
    let file = assimp_models().join("STL/sphereWithHole.stl");
    if !file.is_file() {
        bail!(
            "{} not found (apt-get install assimp-testmodels, or set MESHPAD_ASSIMP_MODELS)",
            file.display()
        );
    }
    let mesh = super::common::read_mesh(&file)?;
    let camera = parse_view("top-front")?;
    let old = p.render_sketch(&mesh, camera)?;
    let rect = rectangle(size);
    let new = old.or(&rect)?;
    out.push(Request {
        name: "sphere_draw",
        what: "edit STL/sphereWithHole.stl (285 faces), view top-front: a rectangle drawn on its render".into(),
        camera,
        op: Op::Edit {
            mesh: mesh.clone(),
            old: old.clone(),
            new,
        },
    });
    out.push(Request {
        name: "sphere_add",
        what: "add to STL/sphereWithHole.stl, view top-front: kept strokes its render, new strokes the rectangle".into(),
        camera,
        op: Op::Add {
            mesh,
            strokes: StrokeSet {
                keep: old,
                edit: rect,
            },
        },
    });
    Ok(out)
}

/// One run of one request.
struct Sample {
    wall_s: f64,
    addition_s: f64,
    rerank_s: f64,
    /// The library stage (0 without one).
    library_s: f64,
    stats: DecodeStats,
    attention_s: Option<f64>,
    result: EditOutcome,
}

impl Sample {
    fn decode_s(&self) -> f64 {
        self.stats.seconds - self.stats.prefill_seconds
    }
}

/// Thread-seconds the backend spent in attention so far (the CPU backend's counter).
pub type AttentionClock = Box<dyn Fn() -> f64>;

/// Runs every request `rounds` times with and without prefix sharing, beside `batch8`
/// (`tokens` per sequence) in each round.
#[allow(clippy::too_many_arguments)]
pub fn measure<B: Backend + Send + Sync>(
    model: &Arc<AdditionModel<B>>,
    backend: &Arc<B>,
    deletion_dir: &Path,
    batch8: &mut DecodeBatch<B>,
    tokens: usize,
    rounds: usize,
    threads: usize,
    attention: Option<&AttentionClock>,
    compare: Option<(&Arc<AdditionModel<B>>, &Arc<B>)>,
) -> anyhow::Result<Value>
where
    AdditionModel<B>: Send + Sync,
{
    // The library shipped beside the models, which the shipped recipe reads.
    let library = load_library(deletion_dir.parent().unwrap_or(Path::new(".")), None)?;
    let pipeline_on = |model: &Arc<AdditionModel<B>>,
                       backend: &Arc<B>,
                       share: bool|
     -> anyhow::Result<(Pipeline, Arc<Recording<B>>)> {
        let adder = Arc::new(Recording {
            inner: LocalAdder::new(Arc::clone(model), DEFAULT_MAX_BATCH).with_prefix_sharing(share),
            last: Mutex::new(DecodeStats::default()),
        });
        let deletion = DeletionModel::load(deletion_dir, Arc::clone(backend))
            .with_context(|| format!("loading {}", deletion_dir.display()))?;
        let deleter = LocalDeleter::new(deletion);
        let p = Pipeline::new(Arc::new(deleter), Arc::clone(&adder) as Arc<dyn Adder>)?
            .with_library(library.clone());
        Ok((p, adder))
    };
    let pipeline = |share: bool| pipeline_on(model, backend, share);
    let shared = pipeline(true)?;
    // The shipped pipeline on the `--compare-isa` backend, a fifth variant of every round.
    let compared = match compare {
        Some((m, b)) => Some((pipeline_on(m, b, true)?, b.name())),
        None => None,
    };
    let own = pipeline(false)?;
    let shipped = GenerationSettings::shipped_default();
    let toggled_spares = if shipped.spare_candidates > 0 {
        0
    } else {
        shipped.candidates
    };
    let toggled = {
        let (p, rec) = pipeline(true)?;
        (
            p.with_settings(shipped.with_spare_candidates(toggled_spares)),
            rec,
        )
    };
    // The shipped adder with the library's candidates beside the model's (`--sources both`).
    let both = {
        let (p, rec) = pipeline(true)?;
        (p.with_settings(shipped.with_sources(Sources::Both)), rec)
    };
    let reqs = requests(&shared.0, Path::new("."))?;
    let sample =
        |(p, rec): &(Pipeline, Arc<Recording<B>>), r: &Request| -> anyhow::Result<Sample> {
            let a0 = attention.map(|a| a());
            let t = Instant::now();
            let result = r.run(p)?;
            let wall_s = t.elapsed().as_secs_f64();
            let stage = |n: &str| {
                result
                    .timings
                    .stages
                    .iter()
                    .filter(|s| s.name == n)
                    .map(|s| s.ms / 1e3)
                    .sum::<f64>()
            };
            Ok(Sample {
                wall_s,
                addition_s: stage("addition"),
                rerank_s: stage("rerank"),
                library_s: stage("library"),
                stats: *rec.last.lock().unwrap_or_else(PoisonError::into_inner),
                attention_s: a0.zip(attention).map(|(a0, a)| a() - a0),
                result,
            })
        };
    // Warm-up: page in the weights, the caches, the renderer. Each request's mean cache
    // position while it decodes: its kept tokens, then half of a candidate's tokens.
    let mut positions = Vec::with_capacity(reqs.len());
    for r in &reqs {
        if let Some((c, _)) = &compared {
            sample(c, r)?;
        }
        let w = sample(&shared, r)?;
        let per_candidate = w.stats.tokens / w.result.stats.candidates.max(1);
        positions.push(r.kept_tokens() + per_candidate / 2);
    }
    let ctx_sketch = sketch(model.config().image_size, 0);
    let mut b8 = Vec::with_capacity(rounds);
    let mut b8_own: Vec<Vec<f64>> = reqs.iter().map(|_| Vec::new()).collect();
    let mut runs: Vec<[Vec<Sample>; 5]> = reqs.iter().map(|_| Default::default()).collect();
    let mut variants = vec![&shared, &own, &toggled, &both];
    if let Some((c, _)) = &compared {
        variants.push(c);
    }
    for round in 0..rounds {
        b8.push(decode_rate(batch8, 8, true, tokens)?);
        for (&m, rates) in positions.iter().zip(&mut b8_own) {
            if m + tokens / 2 + 2 <= model.config().max_seq_len {
                let requests = at_context(&ctx_sketch, m, tokens);
                rates.push(decode_requests(batch8, requests, tokens)?);
            }
        }
        for (r, samples) in reqs.iter().zip(&mut runs) {
            for k in 0..variants.len() {
                let v = (round + k) % variants.len();
                samples[v].push(sample(variants[v], r)?);
            }
        }
    }
    let mut out = serde_json::Map::new();
    out.insert("request_rounds".into(), json!(rounds));
    out.insert(
        "request_batch8_tokens_per_s".into(),
        json!(round2(median(b8.clone()))),
    );
    for (i, (r, [s, o, t, l, c])) in reqs.iter().zip(&runs).enumerate() {
        let mut v = report(r, s, o, &b8, threads);
        if let Some((_, name)) = &compared {
            v["compare"] = compare_report(name, s, c);
        }
        v["batch8_at_own_context"] = own_context_report(positions[i], s, &b8_own[i]);
        v["toggled_spares"] = toggled_report(toggled_spares, s, t, &b8);
        v["with_library"] = library_report(s, l);
        out.insert(r.name.into(), v);
    }
    Ok(Value::Object(out))
}

/// The request on the `--compare-isa` backend (`c`) beside the shipped one (`s`), round by
/// round: wall time, and the decode rate (tokens over decode time, since the two backends'
/// candidates may differ in length) with their ratios (medians of each round's).
fn compare_report(backend: &str, s: &[Sample], c: &[Sample]) -> Value {
    let rate = |x: &Sample| x.stats.tokens as f64 / x.decode_s().max(1e-9);
    let med = |xs: &[Sample], f: &dyn Fn(&Sample) -> f64| median(xs.iter().map(f).collect());
    json!({
        "backend": backend,
        "tokens": c[0].stats.tokens,
        "wall_ms": round2(med(c, &|x| x.wall_s) * 1e3),
        "decode_tokens_per_s": round2(med(c, &rate)),
        "wall_speedup": round2(median(s.iter().zip(c).map(|(a, b)| b.wall_s / a.wall_s).collect())),
        "addition_speedup": round2(median(
            s.iter().zip(c).map(|(a, b)| b.addition_s / a.addition_s).collect()
        )),
        "decode_rate_speedup": round2(median(
            s.iter().zip(c).map(|(a, b)| rate(a) / rate(b)).collect()
        )),
    })
}

/// The request with `--sources both` (`l`) beside the shipped one (`s`), round by round: its
/// wall time, the median of its per-round ratio to the shipped request's, and which source
/// each round's result came from.
fn library_report(s: &[Sample], l: &[Sample]) -> Value {
    let sources: Vec<&str> = l
        .iter()
        .map(|x| x.result.source.map_or("none", |s| s.name()))
        .collect();
    json!({
        "wall_ms": round2(median(l.iter().map(|x| x.wall_s).collect()) * 1e3),
        "library_ms": round2(median(l.iter().map(|x| x.library_s).collect()) * 1e3),
        "wall_ratio_to_shipped": round2(median(
            s.iter().zip(l).map(|(a, b)| b.wall_s / a.wall_s.max(1e-9)).collect(),
        )),
        "sources": sources,
    })
}

/// The request's decode rate against batch 8 at its own mean cache position, in the same
/// rounds (`None` figures where that position does not fit the model's sequence).
fn own_context_report(position: usize, s: &[Sample], rates: &[f64]) -> Value {
    if rates.is_empty() {
        return json!({ "mean_position": position, "tokens_per_s_batch8": null });
    }
    let decode_rate = |x: &Sample| x.stats.tokens as f64 / x.decode_s().max(1e-9);
    json!({
        "mean_position": position,
        "tokens_per_s_batch8": round2(median(rates.to_vec())),
        "request_decode_over_it": round2(median(
            s.iter().zip(rates).map(|(x, &b)| decode_rate(x) / b).collect()
        )),
    })
}

fn report(r: &Request, s: &[Sample], o: &[Sample], b8: &[f64], threads: usize) -> Value {
    let med = |xs: &[Sample], f: &dyn Fn(&Sample) -> f64| median(xs.iter().map(f).collect());
    let ms = |xs: &[Sample], f: &dyn Fn(&Sample) -> f64| round2(med(xs, f) * 1e3);
    let ratio = |f: &dyn Fn(&Sample, f64) -> f64| {
        round2(median(s.iter().zip(b8).map(|(x, &b)| f(x, b)).collect()))
    };
    let first = &s[0];
    // The same tokens with and without sharing, in every round.
    let same = s
        .iter()
        .chain(o)
        .all(|x| x.result.mesh == first.result.mesh && x.stats.tokens == first.stats.tokens);
    // Occupancy of the round with the median wall time.
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&a, &b| s[a].wall_s.total_cmp(&s[b].wall_s));
    let mid = &s[order[order.len() / 2]];
    let candidates = mid.result.stats.candidates.max(1);
    let occupancy: Vec<Value> = mid
        .stats
        .occupancy
        .iter()
        .enumerate()
        .filter(|(_, b)| b.steps > 0)
        .map(|(i, b)| {
            json!({
                "live": i + 1,
                "steps": b.steps,
                "ms": round2(b.seconds * 1e3),
                "tokens": b.tokens,
                "tokens_per_s": round2(b.tokens as f64 / b.seconds.max(1e-9)),
            })
        })
        .collect();
    let below: f64 = mid.stats.occupancy[..candidates.min(mid.stats.occupancy.len()) - 1]
        .iter()
        .map(|b| b.seconds)
        .sum();
    let tokens = first.stats.tokens as f64;
    let mut v = json!({
        "what": r.what,
        "candidates": first.result.stats.candidates,
        "kept_faces": first.result.kept_faces,
        "faces_added": first.result.stats.faces_added,
        "tokens": first.stats.tokens,
        "same_result_without_sharing": same,
        "wall_ms": ms(s, &|x| x.wall_s),
        "wall_ms_range": [
            round2(s.iter().map(|x| x.wall_s).fold(f64::INFINITY, f64::min) * 1e3),
            round2(s.iter().map(|x| x.wall_s).fold(0.0, f64::max) * 1e3),
        ],
        "addition_ms": ms(s, &|x| x.addition_s),
        "rerank_ms": ms(s, &|x| x.rerank_s),
        "other_stages_ms": ms(s, &|x| x.wall_s - x.addition_s - x.rerank_s),
        "prefill_ms": ms(s, &|x| x.stats.prefill_seconds),
        "prefills": first.stats.prefills,
        "decode_ms": ms(s, &|x| x.decode_s()),
        "decode_steps": first.stats.steps,
        "decode_tokens_per_s": round2(med(s, &|x| tokens / x.decode_s())),
        "addition_tokens_per_s": round2(med(s, &|x| tokens / x.addition_s)),
        "decode_vs_batch8": ratio(&|x, b| tokens / x.decode_s() / b),
        "addition_vs_batch8": ratio(&|x, b| tokens / x.addition_s / b),
        "decode_share_below_full_width": round2(below / mid.decode_s()),
        "occupancy_median_round": occupancy,
        "unshared_wall_ms": ms(o, &|x| x.wall_s),
        "unshared_prefill_ms": ms(o, &|x| x.stats.prefill_seconds),
        "unshared_prefills": o[0].stats.prefills,
        "sharing_wall_speedup": round2(median(
            s.iter().zip(o).map(|(a, b)| b.wall_s / a.wall_s).collect()
        )),
    });
    if first.attention_s.is_some() {
        // Attention's share of the cores over the addition stage (prefill and decode).
        v["attention_share_of_addition"] = json!(round2(med(s, &|x| {
            x.attention_s.unwrap_or(0.0) / (x.addition_s * threads as f64)
        })));
    }
    v
}

/// The requests through the pipeline with spare seeds toggled (`t`) beside the shipped one
/// (`s`), from the same rounds.
fn toggled_report(spares: usize, s: &[Sample], t: &[Sample], b8: &[f64]) -> Value {
    let med = |xs: &[Sample], f: &dyn Fn(&Sample) -> f64| median(xs.iter().map(f).collect());
    let first = &t[0];
    let tokens = first.stats.tokens as f64;
    json!({
        "spare_candidates": spares,
        "candidates_scored": first.result.stats.candidates,
        "faces_added": first.result.stats.faces_added,
        "tokens": first.stats.tokens,
        "decode_steps": first.stats.steps,
        "same_result_every_round": t.iter().all(|x| x.result.mesh == first.result.mesh),
        "wall_ms": round2(med(t, &|x| x.wall_s) * 1e3),
        "decode_ms": round2(med(t, &|x| x.decode_s()) * 1e3),
        "decode_vs_batch8": round2(median(
            t.iter().zip(b8).map(|(x, &b)| tokens / x.decode_s() / b).collect()
        )),
        "wall_over_shipped": round2(median(
            t.iter().zip(s).map(|(a, b)| a.wall_s / b.wall_s).collect()
        )),
    })
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}
