//! `meshpad prior`: writes the shape prior (`models/prior`) from the training corpus, the
//! complete shapes of its first `--count` samples, exactly as training builds them
//! ([`meshpad_eval::retrieval::training_shapes`]), for the neighbours reranking
//! ([`meshpad_pipeline::prior`]).

use std::path::PathBuf;

use anyhow::Context;
use meshpad_eval::models::{default_models_dir, PRIOR_DIR};
use meshpad_eval::retrieval::training_shapes;
use meshpad_pipeline::prior::{ShapePrior, PRIOR_FILE};

/// Arguments of `meshpad prior`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Training samples whose shapes the prior holds (the evaluation's retrieval index holds
    /// the same ones).
    #[arg(long, default_value_t = 3000)]
    pub count: usize,
    /// Seed of the training dataset (the training shards').
    #[arg(long, default_value_t = 1)]
    pub train_seed: u64,
    /// Output directory (default: the models directory's prior/).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let out = args
        .out
        .unwrap_or_else(|| default_models_dir().join(PRIOR_DIR));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    // The image size only shapes the samples' sketches, which the prior does not keep.
    let shapes = training_shapes(args.count, args.train_seed, 128)?;
    let path = out.join(PRIOR_FILE);
    ShapePrior::save(&shapes, &path)?;
    let faces: usize = shapes.iter().map(|s| s.faces().len()).sum();
    println!(
        "{}: {} shapes ({} faces) from training samples 0..{} (seed {})",
        path.display(),
        shapes.len(),
        faces,
        args.count,
        args.train_seed
    );
    Ok(())
}
