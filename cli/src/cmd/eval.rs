//! `meshpad eval`: evaluates the shipped models on a held-out test split (generation from
//! scratch with baselines and ablations, editing by addition and deletion) or on a directory
//! of the user's meshes (generation only), and writes a report directory: report.json,
//! report.md, gallery.png and the output meshes.

use std::path::PathBuf;

use anyhow::Context as _;
use meshpad_data::shapes::Split;
use meshpad_engine::backend::cpu::KvPrecision;
use meshpad_eval::models::default_models_dir;
use meshpad_eval::report::rules_table;
use meshpad_eval::{evaluate, evaluate_deletion, EvalConfig, GenerationSettings, Source};
use meshpad_pipeline::{Rerank, RuleKind, SketchHold};

/// The split evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalSplit {
    /// The held-out test split: proportions training never sees, structures it does.
    Test,
    /// Structural variants (part compositions, part counts, profiles) training never sees.
    TestNovel,
    /// The validation split: what decoding settings and reranking rules are chosen on, so the
    /// test splits stay unseen by every choice.
    Val,
}

/// Arguments of `meshpad eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Split to evaluate.
    #[arg(long, value_enum, default_value = "test")]
    pub split: EvalSplit,
    /// Evaluate the meshes under DIR instead of a split (OBJ, PLY, STL, OFF, glTF, GLB, each
    /// sketched in the five evaluation views; generation metrics only). A subfolder's name is
    /// its meshes' category; files that do not import are listed in the report and skipped.
    #[arg(long, value_name = "DIR", conflicts_with = "split")]
    pub meshes: Option<PathBuf>,
    /// Print report.json on stdout.
    #[arg(long)]
    pub json: bool,
    /// Generation samples to evaluate (and editing samples for addition, unless
    /// --addition-limit says otherwise); with --meshes, meshes to evaluate.
    #[arg(long, default_value_t = 100)]
    pub limit: usize,
    /// Editing samples for the addition metrics (default: --limit).
    #[arg(long)]
    pub addition_limit: Option<usize>,
    /// Editing samples for the deletion metrics (at least the addition ones; deletion is
    /// cheap).
    #[arg(long, default_value_t = 300)]
    pub deletion_limit: usize,
    /// Candidates per request (default: the shipped settings').
    #[arg(long)]
    pub candidates: Option<usize>,
    /// Sampling temperature (default: the shipped settings').
    #[arg(long)]
    pub temperature: Option<f32>,
    /// Top-k filter, 0 for none (default: the shipped settings').
    #[arg(long)]
    pub top_k: Option<usize>,
    /// Nucleus filter, 1 for none (default: the shipped settings').
    #[arg(long)]
    pub top_p: Option<f32>,
    /// Spare seeds beyond the candidates: a request ends once `--candidates` of them have
    /// finished (default: the shipped settings').
    #[arg(long, value_name = "N")]
    pub spare_candidates: Option<usize>,
    /// Reranking rule: stroke-chamfer, silhouette, f-score, chamfer-silhouette or learned
    /// (default: the shipped settings'). The report compares every rule on the run's
    /// candidates anyway.
    #[arg(long, value_parser = parse_rerank)]
    pub rerank: Option<Rerank>,
    /// How decoding is held to the sketch: off, silhouette (the default margin) or
    /// silhouette:PIXELS (default: the shipped settings').
    #[arg(long)]
    pub hold: Option<SketchHold>,
    /// Measure generation and retrieval only, skipping the one-token-per-step ablation and
    /// editing (their figures are null): for sweeps of decoding settings.
    #[arg(long)]
    pub generation_only: bool,
    /// The rule of the headline deletion figures: vertex (paper eq. 1) or part (default: the
    /// shipped settings'). The report gives both side by side anyway.
    #[arg(long, value_name = "RULE")]
    pub deletion_rule: Option<RuleKind>,
    /// Also score a sweep of part-rule parameters (for tuning on --split val).
    #[arg(long)]
    pub deletion_sweep: bool,
    /// Editing samples erase whole parts of the shape instead of cropping it by volumes (the
    /// default, the corpus's edits): the artist's erase, a test set of its own.
    #[arg(long)]
    pub part_edits: bool,
    /// Measure deletion alone (every rule on the same model outputs) and write OUT/deletion.json.
    #[arg(long, conflicts_with_all = ["meshes", "generation_only"])]
    pub deletion_only: bool,
    /// Directory holding addition/ and deletion/ (default: ./models, else the repository's).
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Library file of the product's library candidates and the reranking's shapes (default:
    /// the models directory's library/library.safetensors).
    #[arg(long, env = "MESHPAD_LIBRARY")]
    pub library: Option<PathBuf>,
    /// Library items fitted per sample (default: the shipped settings').
    #[arg(long)]
    pub library_candidates: Option<usize>,
    /// Where the product's candidates come from: both, model or library (default: the
    /// shipped settings').
    #[arg(long, value_name = "SOURCES")]
    pub sources: Option<meshpad_pipeline::Sources>,
    /// Report directory.
    #[arg(long, default_value = "eval-report")]
    pub out: PathBuf,
    /// Training shapes in the retrieval baseline's index.
    #[arg(long, default_value_t = 3000)]
    pub retrieval_size: usize,
    /// Threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// KV-cache storage of the CPU backend: f16, f32 or i8.
    #[arg(long, default_value_t = KvPrecision::F16)]
    pub kv: KvPrecision,
    /// Seed of the test dataset.
    #[arg(long, default_value_t = 0)]
    pub test_seed: u64,
    /// Seed of the training dataset the retrieval index draws from (the training shards').
    #[arg(long, default_value_t = 1)]
    pub train_seed: u64,
    /// Sequences decoded together.
    #[arg(long, default_value_t = meshpad_pipeline::local::DEFAULT_MAX_BATCH)]
    pub max_batch: usize,
    /// No progress lines on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

fn parse_rerank(name: &str) -> Result<Rerank, String> {
    Rerank::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = Rerank::ALL.iter().map(|r| r.name()).collect();
        format!("unknown rule {name:?}; one of {}", names.join(", "))
    })
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let source = match (args.meshes, args.split) {
        (Some(dir), _) => Source::Meshes(dir),
        (None, EvalSplit::Test) => Source::Split(Split::Test),
        (None, EvalSplit::TestNovel) => Source::Split(Split::TestNovel),
        (None, EvalSplit::Val) => Source::Split(Split::Val),
    };
    let mut settings = GenerationSettings::shipped_default();
    if let Some(n) = args.candidates {
        settings = settings.with_candidates(n);
    }
    if let Some(t) = args.temperature {
        settings.temperature = t;
    }
    if let Some(k) = args.top_k {
        settings.top_k = k;
    }
    if let Some(p) = args.top_p {
        settings.top_p = p;
    }
    if let Some(n) = args.spare_candidates {
        settings = settings.with_spare_candidates(n);
    }
    if let Some(r) = args.rerank {
        settings = settings.with_rerank(r);
    }
    if let Some(h) = args.hold {
        settings = settings.with_hold(h);
    }
    if let Some(r) = args.deletion_rule {
        settings = settings.with_deletion_rule(r);
    }
    settings.validate()?;
    let mut cfg = EvalConfig::new(args.models.unwrap_or_else(default_models_dir));
    cfg.source = source;
    cfg.limit = args.limit;
    cfg.addition_limit = args.addition_limit;
    cfg.deletion_limit = args.deletion_limit;
    cfg.settings = settings;
    cfg.retrieval_size = args.retrieval_size;
    cfg.threads = args.threads;
    cfg.kv = args.kv;
    cfg.test_seed = args.test_seed;
    cfg.train_seed = args.train_seed;
    cfg.max_batch = args.max_batch;
    cfg.generation_only = args.generation_only;
    cfg.deletion_sweep = args.deletion_sweep;
    cfg.part_edits = args.part_edits;
    cfg.library = args.library;
    if let Some(k) = args.library_candidates {
        cfg.settings.library_candidates = k;
    }
    if let Some(s) = args.sources {
        cfg.settings.sources = s;
    }
    let quiet = args.quiet;
    if args.deletion_only {
        let study = evaluate_deletion(&cfg, &mut |line| {
            if !quiet {
                eprintln!("meshpad eval: {line}");
            }
        })?;
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        let path = args.out.join("deletion.json");
        std::fs::write(&path, serde_json::to_string_pretty(&study)?)
            .with_context(|| format!("writing {}", path.display()))?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&study)?);
        } else {
            // The two shipped rules, then the sweep's best five by mean of vertex and face F1.
            let mut rest = study.rules[2..].to_vec();
            rest.sort_by(|a, b| (b.vertex_f1 + b.face_f1).total_cmp(&(a.vertex_f1 + a.face_f1)));
            rest.truncate(5);
            let mut shown = study.rules[..2].to_vec();
            shown.extend(rest);
            print!("{}", rules_table(&shown));
            println!(
                "{} samples; report in {}",
                study.per_sample.len(),
                path.display()
            );
        }
        return Ok(());
    }
    let evaluation = evaluate(&cfg, &mut |line| {
        if !quiet {
            eprintln!("meshpad eval: {line}");
        }
    })?;
    evaluation
        .write(&args.out)
        .with_context(|| format!("writing the report to {}", args.out.display()))?;
    let r = &evaluation.report;
    if args.json {
        println!("{}", serde_json::to_string_pretty(r)?);
    } else {
        let f = |v: Option<f64>, d: usize| v.map_or("n/a".to_owned(), |v| format!("{v:.d$}"));
        println!(
            "{} {} samples: CD {} (single {}, no speculator {}, retrieval {}), valid {:.1}%, deletion vertex F1 {}{}; report in {}",
            r.samples,
            r.run.split,
            f(r.cd_1e3, 2),
            f(r.cd_1e3_single, 2),
            f(r.cd_1e3_no_spec, 2),
            f(r.retrieval_cd_1e3, 2),
            100.0 * r.valid_fraction,
            f(r.deletion_vertex_f1, 3),
            if r.import_failures.is_empty() {
                String::new()
            } else {
                format!(", {} files did not import", r.import_failures.len())
            },
            args.out.display()
        );
    }
    Ok(())
}
