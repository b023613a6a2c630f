//! `meshpad generate`: a mesh from a sketch PNG with the shipped addition model, in process,
//! with the shipped generation settings (candidates reranked against the sketch). The sketch's
//! `--view` goes to the model with every request (the camera-conditioned schema 2 networks).

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context as _};
use meshpad_engine::CpuBackend;
use meshpad_eval::models::{default_models_dir, load_addition};
use meshpad_eval::{generate_jobs, EvalError, GenerationSettings, Job};
use meshpad_mesh::io;
use meshpad_sketch::{Camera, ImageLimits, StrokeSet, View};

/// Arguments of `meshpad generate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The sketch: a PNG line drawing (dark strokes on white, any size).
    pub sketch: PathBuf,
    /// Output mesh (.glb, .obj, .ply or .stl).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The view the sketch was drawn in: a name (top-left, top-front-left, top-front,
    /// top-front-right, top-right) or AZIMUTH,ELEVATION in degrees. The model is conditioned
    /// on it, and the candidates are rendered in it for reranking.
    #[arg(long, allow_hyphen_values = true)]
    pub view: String,
    /// Seed of the first candidate.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Candidates (default: the shipped settings').
    #[arg(long)]
    pub candidates: Option<usize>,
    /// Directory holding addition/ (default: ./models, else the repository's).
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Parses `--view`: a view name or `AZ,EL`.
pub fn parse_view(text: &str) -> anyhow::Result<Camera> {
    if let Ok(v) = View::from_str(text) {
        return Ok(Camera::view(v));
    }
    let Some((az, el)) = text.split_once(',') else {
        bail!("--view {text:?} is neither a view name nor AZIMUTH,ELEVATION");
    };
    let az: f32 = az
        .trim()
        .parse()
        .with_context(|| format!("--view azimuth {az:?}"))?;
    let el: f32 = el
        .trim()
        .parse()
        .with_context(|| format!("--view elevation {el:?}"))?;
    Ok(Camera::new(az, el)?)
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let camera = parse_view(&args.view)?;
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if !["glb", "obj", "ply", "stl"].contains(&ext.as_str()) {
        bail!(
            "output {} must end in .glb, .obj, .ply or .stl",
            args.output.display()
        );
    }
    let mut settings = GenerationSettings::shipped_default();
    if let Some(n) = args.candidates {
        settings = settings.with_candidates(n);
    }
    let models = args.models.unwrap_or_else(default_models_dir);
    let model = load_addition(&models, Arc::new(CpuBackend::new(args.threads)))?;
    let bytes = std::fs::read(&args.sketch)
        .with_context(|| format!("reading {}", args.sketch.display()))?;
    let size = model.config().image_size as u32;
    let strokes = StrokeSet::from_png(&bytes, size, &ImageLimits::default())
        .with_context(|| format!("reading the sketch {}", args.sketch.display()))?;
    if strokes.all().is_empty() {
        bail!("the sketch {} has no strokes", args.sketch.display());
    }
    let job = Job::scratch(&strokes, camera, args.seed);
    let (outcomes, stats) = generate_jobs(
        &model,
        std::slice::from_ref(&job),
        &settings,
        settings.candidates,
    )?;
    let outcome = outcomes.first().context("no outcome")?;
    let Some(best) = outcome.best() else {
        return Err(EvalError::NoValidCandidate {
            candidates: settings.candidates,
        }
        .into());
    };
    let Some(mesh) = best.added.as_ref() else {
        bail!("the chosen candidate has no mesh");
    };
    io::export_path(&mesh.to_mesh(), &args.output)?;
    println!(
        "{}: {} faces, {} vertices; candidate {} of {} (sketch CD {:.1}); {} tokens at {:.0} tokens/s; {:.2} s",
        args.output.display(),
        mesh.faces().len(),
        mesh.vertices().len(),
        outcome.chosen.unwrap_or(0),
        settings.candidates,
        best.sketch_cd_1e3.unwrap_or(f64::NAN),
        stats.tokens,
        stats.tokens_per_s(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
