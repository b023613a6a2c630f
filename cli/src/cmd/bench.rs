//! `meshpad bench`: engine decode speed, prefill and deletion time, optionally against the
//! PyTorch reference (`training/bench_reference.py`) on the same weights in the same run.
//!
//! Tokens/s are measured over the first `--tokens` (300, the paper's measure) generated tokens
//! of an addition from a sketch and an empty kept mesh, greedy, timing the decode steps only
//! (prefill is `prefill_ms`). One such measurement lasts tens of milliseconds, shorter than the
//! scheduling noise of a shared machine, so `--repeat` rounds each time the three modes one
//! after another (speculator, one token per step, batch 8); the figures are the medians over
//! rounds and the ratios the medians of each round's own ratio, side by side in time. One
//! batch of capacity 1 and one of capacity 8 serve every round (after a warm-up round of
//! each), as a service keeps its batch, so the rounds time decoding, not first-touch page
//! faults of fresh caches; `prefill_ms` is a prefill into a warm slot of such a batch (with
//! prefix sharing off, so that the slot's own copy of the same prefix is not reused).
//! `eos` is masked until that many tokens exist (the request's
//! `min_new_tokens`), which is how the reference forces past `eos` too (it takes the best
//! non-`eos` token). Batch 8 runs eight such requests (different sketches) in one batch and
//! reports the aggregate.
//!
//! The cost of holding decoding to the sketch (`meshpad_pipeline::constraint`) is measured
//! on a sketch with a closed outline, the box chair's edge map in the bench view: per round,
//! batch 8 of that sketch sampled at the shipped temperature and top-k (seeds 0..8) without a
//! constraint, with the vertex hold and with the face hold (both at the default margin), back
//! to back; `hold_*_ratio` are the medians of each round's ratio to the unheld rate, and
//! `hold_*_build_ms` the median time to build one request's constraint (once per request,
//! shared by its candidates, outside the timed decode).
//!
//! The networks are camera-conditioned (engine/MODEL_SPEC.md section 2.4), so every request
//! carries a view: a fixed one, [`BENCH_VIEW`] (azimuth -45, elevation 30, the top-front-left
//! evaluation view), reported as `view` in the output; the reference gets the same. The
//! deletion model's vertex features are computed once from the deletion sketch with
//! `meshpad_sketch::vertex_features` in that view, outside the timed calls.
//!
//! `--requests` adds real requests through the shipped recipe, stage by stage, beside batch
//! 8 (`bench_requests.rs`).
//!
//! Weights: `--model DIR` (an addition model directory), else `models/addition` if present,
//! else a randomly initialised default-config model (seed 0, BF16) written to a temporary
//! directory, so that the reference loads the very same file. The deletion model likewise from
//! `--deletion-model`, `models/deletion`, or random.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::backend::select::{BackendKind, Selected};
use meshpad_engine::config::Config;
use meshpad_engine::random::write_random_model;
use meshpad_engine::weights::WeightDtype;
use meshpad_engine::{
    AdditionModel, AdditionRequest, Backend, Constraint, CpuBackend, DecodeBatch, DeletionModel,
    ModelType, SamplingParams, ViewAngles,
};
use meshpad_pipeline::constraint::{sketch_constraint, SketchHold, DEFAULT_MARGIN_PX};
use meshpad_pipeline::GenerationSettings;
use meshpad_sketch::{
    edge_map, shapes, vertex_features, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet,
};
use serde_json::{json, Value};

use super::bench_requests::AttentionClock;

/// The view of every benchmark request (the top-front-left evaluation view).
pub const BENCH_VIEW: ViewAngles = ViewAngles {
    azimuth_deg: -45.0,
    elevation_deg: 30.0,
};

/// Arguments of `meshpad bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Addition model directory (default: models/addition, else random-init).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Deletion model directory (default: models/deletion, else random-init).
    #[arg(long)]
    deletion_model: Option<PathBuf>,
    /// Also run the PyTorch reference (python3 training/bench_reference.py) on the same weights.
    #[arg(long)]
    with_reference: bool,
    /// Threads for the engine and the reference (default: available cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Generated tokens to time per sequence.
    #[arg(long, default_value_t = 300)]
    tokens: usize,
    /// Rounds of the three decode measurements; medians are reported.
    #[arg(long, default_value_t = 9)]
    repeat: usize,
    /// KV-cache storage of the CPU backend: f16 (its default) or f32 (what the parity tests
    /// check). The Vulkan backend's cache is f32.
    #[arg(long, default_value_t = KvPrecision::F16)]
    kv: KvPrecision,
    /// Also run the real requests of `meshpad bench --requests` (see `bench_requests.rs`:
    /// the README chair's generation and a draw and an add on assimp-testmodels'
    /// sphereWithHole, stage by stage); needs the shipped models.
    #[arg(long)]
    requests: bool,
    /// Rounds of the request measurements; medians are reported.
    #[arg(long, default_value_t = 5)]
    request_repeat: usize,
    /// Backend: cpu, vulkan or auto (a Vulkan GPU if there is one, else the CPU).
    #[arg(long, env = "MESHPAD_BACKEND", default_value_t = BackendKind::Cpu)]
    backend: BackendKind,
    /// Also time every round on a second CPU backend with this ISA (amx, avx512-bf16,
    /// avx512, avx2, scalar), back to back with the first: `*_compare` figures and
    /// `*_vs_compare` ratios (medians of each round's own ratio).
    #[arg(long)]
    compare_isa: Option<String>,
    /// KV-cache storage of the `--compare-isa` backend (default: `--kv`).
    #[arg(long, requires = "compare_isa")]
    compare_kv: Option<KvPrecision>,
    /// Batch 8 also over kept meshes, so that the timed tokens' mean cache position is each
    /// of these: by default the README chair's generation (~700: 11,383 tokens over 8
    /// candidates from an empty mesh) and the sphereWithHole draw (~1,350: 1,064 kept
    /// tokens, 4,486 generated over 8). Empty (`--contexts ''`) skips them.
    #[arg(long, value_delimiter = ',', default_values_t = [700usize, 1350])]
    contexts: Vec<usize>,
}

/// A model directory and whether it was made up for this run.
struct ModelDir {
    path: PathBuf,
    random: bool,
}

fn resolve(
    given: Option<&Path>,
    shipped: &str,
    kind: ModelType,
    tmp: &Path,
) -> anyhow::Result<ModelDir> {
    if let Some(p) = given {
        return Ok(ModelDir {
            path: p.to_owned(),
            random: false,
        });
    }
    let shipped = Path::new(shipped);
    if shipped.join("config.json").is_file() {
        return Ok(ModelDir {
            path: shipped.to_owned(),
            random: false,
        });
    }
    let path = tmp.join(format!("{kind:?}").to_lowercase());
    write_random_model(&path, &Config::default_raw(kind), 0, WeightDtype::Bf16)
        .with_context(|| format!("writing a random-init model to {}", path.display()))?;
    Ok(ModelDir { path, random: true })
}

/// A seeded stroke-like sketch: a few random horizontal and vertical segments, each in the
/// keep or the edit channel.
fn strokes(size: usize, seed: u64) -> StrokeSet {
    let mut s = StrokeSet {
        keep: Bitmap::new(size as u32, size as u32),
        edit: Bitmap::new(size as u32, size as u32),
    };
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1);
    let mut next = |n: usize| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as usize) % n.max(1)
    };
    for _ in 0..24 {
        let ch = next(2);
        let (a, b, len) = (next(size), next(size), next(size / 2) + 4);
        let vertical = next(2) == 1;
        for i in 0..len {
            let (y, x) = if vertical {
                ((a + i) % size, b)
            } else {
                (a, (b + i) % size)
            };
            let channel = if ch == 0 { &mut s.keep } else { &mut s.edit };
            channel.set(x as i64, y as i64, true);
        }
    }
    s
}

/// [`strokes`] as the model's `[2, S, S]` input.
pub(super) fn sketch(size: usize, seed: u64) -> Vec<f32> {
    strokes(size, seed).to_model_input()
}

fn request(cfg: &Config, seed: u64, use_speculator: bool, tokens: usize) -> AdditionRequest {
    AdditionRequest {
        sketch: sketch(cfg.image_size, seed),
        view: Some(BENCH_VIEW),
        kept: Vec::new(),
        sampling: SamplingParams {
            seed,
            ..SamplingParams::default()
        },
        use_speculator,
        max_faces: usize::MAX,
        min_new_tokens: tokens,
        constraint: None,
    }
}

/// Decodes `n` requests in `batch` (empty, with room for them) until each has `tokens`
/// tokens; returns aggregate tokens/s over the decode steps. The batch is reused from round
/// to round, as a service keeps one batch for its whole life: its cache slots and scratch
/// are in memory already from the second round on.
pub(super) fn decode_rate<B: Backend>(
    batch: &mut DecodeBatch<B>,
    n: usize,
    spec: bool,
    tokens: usize,
) -> anyhow::Result<f64> {
    let cfg = batch.model().config().clone();
    decode_requests(
        batch,
        (0..n).map(|i| request(&cfg, i as u64, spec, tokens)),
        tokens,
    )
}

/// [`decode_rate`] of the given requests.
pub(super) fn decode_requests<B: Backend>(
    batch: &mut DecodeBatch<B>,
    requests: impl Iterator<Item = AdditionRequest>,
    tokens: usize,
) -> anyhow::Result<f64> {
    let mut counts = Vec::new();
    for r in requests {
        let id = batch.add(&r)?;
        counts.push((id, 0usize));
    }
    let n = counts.len();
    let start = Instant::now();
    let mut total = 0usize;
    while !batch.is_empty() {
        let events: Vec<_> = batch.step()?.to_vec();
        let mut done = Vec::new();
        for ev in &events {
            if let Some(c) = counts.iter_mut().find(|c| c.0 == ev.id) {
                c.1 += ev.tokens().len();
                total += ev.tokens().len();
                if ev.finished.is_some() {
                    c.1 = usize::MAX;
                } else if c.1 >= tokens {
                    done.push(ev.id);
                }
            }
        }
        for id in done {
            batch.remove(id)?;
        }
    }
    let secs = start.elapsed().as_secs_f64();
    if total < n * tokens {
        bail!("decoding stopped after {total} of {} tokens", n * tokens);
    }
    Ok(total as f64 / secs)
}

/// The holds the bench compares, each with its constraint on the chair sketch.
struct Holds {
    sketch: Vec<f32>,
    vertices: Constraint,
    faces: Constraint,
    vertices_build_ms: f64,
    faces_build_ms: f64,
}

impl Holds {
    fn new(cfg: &Config) -> anyhow::Result<Holds> {
        let size = cfg.image_size as u32;
        let camera = Camera::new(BENCH_VIEW.azimuth_deg, BENCH_VIEW.elevation_deg)?;
        let (v, f) = shapes::chair();
        let chair = meshpad_mesh::Mesh::new(v, f)?.normalized();
        let buffers = CpuRenderer.render(chair.vertices(), chair.faces(), &camera, size)?;
        let strokes = StrokeSet {
            keep: Bitmap::new(size, size),
            edit: edge_map(&buffers),
        };
        let build = |hold| -> anyhow::Result<(Constraint, f64)> {
            let c = sketch_constraint(&strokes, &camera, hold)
                .context("the chair's outline gives no constraint")?;
            let ms = median_ms(5, || {
                sketch_constraint(&strokes, &camera, hold);
                Ok(())
            })?;
            Ok((c, ms))
        };
        let margin_px = DEFAULT_MARGIN_PX;
        let (vertices, vertices_build_ms) = build(SketchHold::Silhouette { margin_px })?;
        let (faces, faces_build_ms) = build(SketchHold::Faces { margin_px })?;
        Ok(Holds {
            sketch: strokes.to_model_input(),
            vertices,
            faces,
            vertices_build_ms,
            faces_build_ms,
        })
    }

    /// Eight requests on the chair sketch at the shipped sampling, held by `constraint`.
    fn requests(
        &self,
        constraint: Option<&Constraint>,
        tokens: usize,
    ) -> impl Iterator<Item = AdditionRequest> + '_ {
        let settings = GenerationSettings::shipped_default();
        let constraint = constraint.cloned();
        (0..8).map(move |i| AdditionRequest {
            sketch: self.sketch.clone(),
            view: Some(BENCH_VIEW),
            kept: Vec::new(),
            sampling: settings.sampling(0, i),
            use_speculator: true,
            max_faces: usize::MAX,
            min_new_tokens: tokens,
            constraint: constraint.clone(),
        })
    }
}

/// Median of `runs` timings of `f`, in milliseconds.
fn median_ms(runs: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    let mut t = Vec::with_capacity(runs);
    for _ in 0..runs {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(t))
}

/// The median of `xs` (not empty).
pub(super) fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

/// Decode rates of one bench: per round, the modes timed back to back.
#[derive(Debug, Default)]
struct Rounds {
    spec: Vec<f64>,
    no_spec: Vec<f64>,
    batch8: Vec<f64>,
    /// Batch 8 on the chair sketch: unheld, vertex hold, face hold.
    hold: [Vec<f64>; 3],
    /// Batch 8 at each of `--contexts`.
    contexts: Vec<Vec<f64>>,
    /// The same rounds on the `--compare-isa` backend (speculator, batch 8, contexts).
    compare: Option<Box<Rounds>>,
}

impl Rounds {
    fn measure<B: Backend>(
        model: &Arc<AdditionModel<B>>,
        compare: Option<&Arc<AdditionModel<B>>>,
        rounds: usize,
        tokens: usize,
        holds: &Holds,
        contexts: &[usize],
    ) -> anyhow::Result<Self> {
        let mut r = Rounds {
            contexts: vec![Vec::new(); contexts.len()],
            ..Rounds::default()
        };
        let mut one = DecodeBatch::new(Arc::clone(model), 1)?;
        let mut eight = DecodeBatch::new(Arc::clone(model), 8)?;
        let mut other = match compare {
            Some(m) => {
                r.compare = Some(Box::new(Rounds {
                    contexts: vec![Vec::new(); contexts.len()],
                    ..Rounds::default()
                }));
                Some((
                    DecodeBatch::new(Arc::clone(m), 1)?,
                    DecodeBatch::new(Arc::clone(m), 8)?,
                ))
            }
            None => None,
        };
        // Warm-up: page in the weights and both batches' cache slots, spin up the pool.
        decode_rate(&mut one, 1, true, tokens)?;
        decode_rate(&mut eight, 8, true, tokens)?;
        if let Some((o1, o8)) = &mut other {
            decode_rate(o1, 1, true, tokens)?;
            decode_rate(o8, 8, true, tokens)?;
        }
        for _ in 0..rounds {
            r.spec.push(decode_rate(&mut one, 1, true, tokens)?);
            r.no_spec.push(decode_rate(&mut one, 1, false, tokens)?);
            r.batch8.push(decode_rate(&mut eight, 8, true, tokens)?);
            for (k, c) in [None, Some(&holds.vertices), Some(&holds.faces)]
                .into_iter()
                .enumerate()
            {
                r.hold[k].push(decode_requests(
                    &mut eight,
                    holds.requests(c, tokens),
                    tokens,
                )?);
            }
            for (i, &c) in contexts.iter().enumerate() {
                let requests = at_context(&holds.sketch, c, tokens);
                r.contexts[i].push(decode_requests(&mut eight, requests, tokens)?);
            }
            if let (Some((o1, o8)), Some(cmp)) = (&mut other, &mut r.compare) {
                cmp.spec.push(decode_rate(o1, 1, true, tokens)?);
                cmp.batch8.push(decode_rate(o8, 8, true, tokens)?);
                for (i, &c) in contexts.iter().enumerate() {
                    let requests = at_context(&holds.sketch, c, tokens);
                    cmp.contexts[i].push(decode_requests(o8, requests, tokens)?);
                }
            }
        }
        Ok(r)
    }

    /// Median of each round's `num[i] / den[i]`.
    fn ratio(num: &[f64], den: &[f64]) -> f64 {
        median(num.iter().zip(den).map(|(a, b)| a / b).collect())
    }

    fn range(xs: &[f64]) -> [f64; 2] {
        let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        [round(lo), round(hi)]
    }
}

/// A kept mesh of valid tokens such that `tokens` generated after it have their mean cache
/// position at `mean_position` (empty when that is below `tokens / 2`).
fn kept_for(mean_position: usize, tokens: usize) -> Vec<u16> {
    strip_body(mean_position.saturating_sub(tokens / 2) / 3)
}

/// Eight candidates of one request at a context: the chair sketch, a kept mesh from
/// [`kept_for`], the shipped sampling with seeds 0..8, as a request's candidates share
/// their prefill.
pub(super) fn at_context(
    sketch: &[f32],
    mean_position: usize,
    tokens: usize,
) -> impl Iterator<Item = AdditionRequest> + '_ {
    let settings = GenerationSettings::shipped_default();
    let kept = kept_for(mean_position, tokens);
    (0..8).map(move |i| AdditionRequest {
        sketch: sketch.to_vec(),
        view: Some(BENCH_VIEW),
        kept: kept.clone(),
        sampling: settings.sampling(0, i),
        use_speculator: true,
        max_faces: usize::MAX,
        min_new_tokens: tokens,
        constraint: None,
    })
}

/// Multiply-adds of the decoder's GEMMs per generated token (q/k/v, output projection and
/// both feed-forward matrices of every block, and the head), the work `gemm_gflops_batch8`
/// counts; attention and the speculator's heads come on top.
fn gemm_macs_per_token(cfg: &Config) -> usize {
    let (d, f) = (cfg.d_model, cfg.d_ff);
    cfg.layers * (4 * d * d + 2 * d * f) + d * cfg.vocab
}

/// A valid token body of `vertices` distinct vertices in one run.
fn strip_body(vertices: usize) -> Vec<u16> {
    (0..vertices)
        .flat_map(|i| {
            [
                (i % 128) as u16 + 3,
                ((i * 7 + i / 128) % 128) as u16 + 3,
                (i / 128) as u16 + 3,
            ]
        })
        .collect()
}

fn reference(model: &Path, threads: usize, tokens: usize) -> anyhow::Result<Value> {
    let out = Command::new("python3")
        .arg("training/bench_reference.py")
        .arg(model)
        .args([
            "--threads",
            &threads.to_string(),
            "--tokens",
            &tokens.to_string(),
            // `=`: the value starts with `-`.
            &format!(
                "--view={},{}",
                BENCH_VIEW.azimuth_deg, BENCH_VIEW.elevation_deg
            ),
        ])
        .output()
        .context("running python3 training/bench_reference.py (run from the repository root)")?;
    if !out.status.success() {
        bail!(
            "training/bench_reference.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .context("no JSON line from the reference")?;
    serde_json::from_str(line).context("parsing the reference's JSON")
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.tokens == 0 {
        bail!("--tokens must be positive");
    }
    if args.repeat == 0 || args.request_repeat == 0 {
        bail!("--repeat and --request-repeat must be positive");
    }
    let cpu = || CpuBackend::new(args.threads.unwrap_or(0)).with_kv_precision(args.kv);
    let backend = super::common::open_backend(args.backend, cpu)?;
    // The reference gets the threads the CPU backend has (all cores where it is not used).
    let threads = match &backend {
        Selected::Cpu(b) => b.threads(),
        Selected::Vulkan(_) => args
            .threads
            .filter(|&t| t > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
    };
    let tmp = std::env::temp_dir().join(format!("meshpad-bench-{}", std::process::id()));
    let result = match backend {
        Selected::Cpu(b) => {
            let counter = Arc::clone(&b);
            let clock: AttentionClock = Box::new(move || counter.attention_thread_seconds());
            let compare = match &args.compare_isa {
                Some(name) => {
                    let isa = Isa::by_name(name)?;
                    Some(Arc::new(
                        CpuBackend::with_isa(isa, b.threads())
                            .with_kv_precision(args.compare_kv.unwrap_or(args.kv)),
                    ))
                }
                None => None,
            };
            let roof = |be: &CpuBackend| be.peak_gflops(5).map(round);
            let roofs = (roof(&b), compare.as_deref().and_then(roof));
            let (isa, compare_name) = (b.isa().name(), compare.as_ref().map(|c| c.name()));
            measure(&args, b, compare, threads, &tmp, Some(&clock)).map(|mut out| {
                out["isa"] = json!(isa);
                out["roof_gflops"] = json!(roofs.0);
                if let Some(name) = compare_name {
                    out["compare_backend"] = json!(name);
                    out["compare_roof_gflops"] = json!(roofs.1);
                }
                out
            })
        }
        Selected::Vulkan(b) => {
            if args.compare_isa.is_some() {
                bail!("--compare-isa compares CPU backends; run with --backend cpu");
            }
            measure(&args, b, None, threads, &tmp, None)
        }
    };
    // The temporary model is only for this run.
    let _ = std::fs::remove_dir_all(&tmp);
    let out = result?;
    if args.json {
        println!("{out}");
    } else if let Value::Object(map) = &out {
        for (k, v) in map {
            println!("{k:>28}  {v}");
        }
    }
    Ok(())
}

/// Every figure of the report, on `backend` (`threads`: what the reference gets;
/// `attention`: the backend's attention clock, where it has one).
fn measure<B: Backend>(
    args: &Args,
    backend: Arc<B>,
    compare: Option<Arc<B>>,
    threads: usize,
    tmp: &Path,
    attention: Option<&AttentionClock>,
) -> anyhow::Result<Value>
where
    AdditionModel<B>: Send + Sync,
{
    let add_dir = resolve(
        args.model.as_deref(),
        "models/addition",
        ModelType::Addition,
        tmp,
    )?;
    let del_dir = resolve(
        args.deletion_model.as_deref(),
        "models/deletion",
        ModelType::Deletion,
        tmp,
    )?;
    let model = Arc::new(
        AdditionModel::load(&add_dir.path, Arc::clone(&backend))
            .with_context(|| format!("loading {}", add_dir.path.display()))?,
    );
    let cfg = model.config().clone();
    if args.tokens + 2 > cfg.max_seq_len {
        bail!(
            "--tokens {} does not fit max_seq_len {}",
            args.tokens,
            cfg.max_seq_len
        );
    }
    // Prefill into a batch's warm cache slot (a service's steady state); the first add
    // pages the slot and the weights in and is not timed.
    let mut pb = DecodeBatch::new(Arc::clone(&model), 1)?;
    // Each add prefills: the free slot still holds the same prefix, which would be reused.
    pb.set_prefix_sharing(false);
    let mut prefill = || -> anyhow::Result<()> {
        let id = pb.add(&request(&cfg, 0, true, 0))?;
        pb.remove(id)?;
        // A device backend may still be running the prefill it recorded.
        backend.finish()?;
        Ok(())
    };
    prefill()?;
    let prefill_ms = median_ms(5, prefill)?;
    let holds = Holds::new(&cfg)?;
    let compare_model = match compare {
        Some(be) => Some((
            Arc::new(
                AdditionModel::load(&add_dir.path, Arc::clone(&be))
                    .with_context(|| format!("loading {}", add_dir.path.display()))?,
            ),
            be,
        )),
        None => None,
    };
    for &c in &args.contexts {
        if kept_for(c, args.tokens).len() + args.tokens + 2 > cfg.max_seq_len {
            bail!(
                "--contexts {c}: a mean position of {c} over {} timed tokens does not fit \
                 max_seq_len {}",
                args.tokens,
                cfg.max_seq_len
            );
        }
    }
    let rounds = Rounds::measure(
        &model,
        compare_model.as_ref().map(|(m, _)| m),
        args.repeat,
        args.tokens,
        &holds,
        &args.contexts,
    )?;
    let spec = median(rounds.spec.clone());
    let no_spec = median(rounds.no_spec.clone());
    let batch8 = median(rounds.batch8.clone());

    let deletion = DeletionModel::load(&del_dir.path, Arc::clone(&backend))
        .with_context(|| format!("loading {}", del_dir.path.display()))?;
    let dcfg = deletion.config().clone();
    let body = strip_body((args.tokens / 3).clamp(3, (dcfg.max_seq_len - 2) / 3));
    let dstrokes = strokes(dcfg.image_size, 1);
    let dsketch = dstrokes.to_model_input();
    let camera = Camera::new(BENCH_VIEW.azimuth_deg, BENCH_VIEW.elevation_deg)?;
    // The body is a synthetic strip, not a mesh with a render: features against an empty
    // render (nothing hidden), the same cost as any other render's.
    let render = CpuRenderer.render(&[], &[], &camera, dcfg.image_size as u32)?;
    let counts = vertex_features(&dstrokes, &camera, &body, &render)?;
    let view = Some(BENCH_VIEW);
    deletion.predict(&dsketch, view, &body, Some(&counts))?;
    let deletion_ms = median_ms(5, || {
        deletion.predict(&dsketch, view, &body, Some(&counts))?;
        Ok(())
    })?;

    let mut out = json!({
        "backend": backend.name(),
        "threads": threads,
        "model": if add_dir.random { "random-init default config (seed 0, BF16)".to_owned() } else { add_dir.path.display().to_string() },
        "view": format!(
            "fixed: azimuth {}, elevation {} (top-front-left)",
            BENCH_VIEW.azimuth_deg, BENCH_VIEW.elevation_deg
        ),
        "tokens": args.tokens,
        "tokens_per_s": round(spec),
        "tokens_per_s_no_spec": round(no_spec),
        "tokens_per_s_batch8": round(batch8),
        "speculator_speedup": round(Rounds::ratio(&rounds.spec, &rounds.no_spec)),
        "batch8_speedup": round(Rounds::ratio(&rounds.batch8, &rounds.spec)),
        "rounds": args.repeat,
        "tokens_per_s_range": Rounds::range(&rounds.spec),
        "tokens_per_s_no_spec_range": Rounds::range(&rounds.no_spec),
        "tokens_per_s_batch8_range": Rounds::range(&rounds.batch8),
        "prefill_ms": round(prefill_ms),
        "deletion_ms": round(deletion_ms),
        "deletion_tokens": body.len() + 2,
        "tokens_per_s_hold_off": round(median(rounds.hold[0].clone())),
        "tokens_per_s_hold_vertices": round(median(rounds.hold[1].clone())),
        "tokens_per_s_hold_faces": round(median(rounds.hold[2].clone())),
        "hold_vertices_ratio": round(Rounds::ratio(&rounds.hold[1], &rounds.hold[0])),
        "hold_faces_ratio": round(Rounds::ratio(&rounds.hold[2], &rounds.hold[0])),
        "hold_vertices_build_ms": round(holds.vertices_build_ms),
        "hold_faces_build_ms": round(holds.faces_build_ms),
        "gemm_macs_per_token": gemm_macs_per_token(&cfg),
        "gemm_gflops_batch8": round(batch8 * 2.0 * gemm_macs_per_token(&cfg) as f64 * 1e-9),
    });
    let contexts: Vec<Value> = args
        .contexts
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let mut v = json!({
                "mean_position": c,
                "kept_tokens": kept_for(c, args.tokens).len(),
                "tokens_per_s_batch8": round(median(rounds.contexts[i].clone())),
                "tokens_per_s_batch8_range": Rounds::range(&rounds.contexts[i]),
                "vs_batch8": round(Rounds::ratio(&rounds.contexts[i], &rounds.batch8)),
            });
            if let Some(cmp) = &rounds.compare {
                v["tokens_per_s_batch8_compare"] = json!(round(median(cmp.contexts[i].clone())));
                v["vs_compare"] =
                    json!(round(Rounds::ratio(&rounds.contexts[i], &cmp.contexts[i])));
            }
            v
        })
        .collect();
    out["batch8_at_contexts"] = json!(contexts);
    if let Some(cmp) = &rounds.compare {
        out["tokens_per_s_compare"] = json!(round(median(cmp.spec.clone())));
        out["tokens_per_s_batch8_compare"] = json!(round(median(cmp.batch8.clone())));
        out["tokens_per_s_vs_compare"] = json!(round(Rounds::ratio(&rounds.spec, &cmp.spec)));
        out["batch8_vs_compare"] = json!(round(Rounds::ratio(&rounds.batch8, &cmp.batch8)));
    }
    if args.requests {
        if add_dir.random || del_dir.random {
            bail!("--requests needs the shipped models (models/addition and models/deletion)");
        }
        let mut eight = DecodeBatch::new(Arc::clone(&model), 8)?;
        decode_rate(&mut eight, 8, true, args.tokens)?;
        let r = super::bench_requests::measure(
            &model,
            &backend,
            &del_dir.path,
            &mut eight,
            args.tokens,
            args.request_repeat,
            threads,
            attention,
            compare_model.as_ref().map(|(m, b)| (m, b)),
        )?;
        if let (Value::Object(o), Value::Object(r)) = (&mut out, r) {
            o.extend(r);
        }
    }
    if args.with_reference {
        let r = reference(&add_dir.path, threads, args.tokens)?;
        let rt = r
            .get("reference_tokens_per_s")
            .and_then(Value::as_f64)
            .context("reference JSON lacks reference_tokens_per_s")?;
        out["reference_tokens_per_s"] = json!(rt);
        out["ratio_no_spec_vs_reference"] = json!(round(no_spec / rt));
        out["ratio_spec_vs_reference"] = json!(round(spec / rt));
        out["ratio_batch8_vs_reference"] = json!(round(batch8 / rt));
        out["reference"] = r;
    }
    Ok(out)
}

fn round(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}
