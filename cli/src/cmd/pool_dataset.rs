//! `meshpad pool-dataset`: a candidate pool turned into training shards, each item's target
//! its best candidate ([`meshpad_eval::pool_dataset`]), for best-of-N self-training with
//! `training/train.py --init-from`.

use std::path::PathBuf;

use anyhow::Context;
use meshpad_engine::Config;
use meshpad_eval::models::default_models_dir;
use meshpad_eval::models::ADDITION_DIR;
use meshpad_eval::pool_dataset::{export_pool, ExportConfig, ExportTargets};

/// Arguments of `meshpad pool-dataset`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Pool shard files (`shard-I-of-N.jsonl` of `meshpad pool`).
    #[arg(required = true)]
    pub pools: Vec<PathBuf>,
    /// Output dataset directory (manifest.json, shards, pool-export.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Leave out items whose best candidate is farther than this from the truth (CD x1e-3).
    #[arg(long)]
    pub max_cd: Option<f64>,
    /// Also write each item's ground truth as a second record of the same input.
    #[arg(long, conflicts_with = "pairs")]
    pub with_truth: bool,
    /// Preference pairs: each item's best candidate, then its farthest (records 2k, 2k + 1).
    #[arg(long, conflicts_with = "all")]
    pub pairs: bool,
    /// Every usable candidate as a record, listed in candidates.jsonl with its item, CD and
    /// stroke Chamfer (for scoring candidates with a model, not for training).
    #[arg(long, conflicts_with = "with_truth")]
    pub all: bool,
    /// Directory holding addition/, whose image size and sequence limit the data follow.
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let models = args.models.unwrap_or_else(default_models_dir);
    let config_path = models.join(ADDITION_DIR).join("config.json");
    let config = Config::from_file(&config_path)
        .with_context(|| format!("reading {}", config_path.display()))?;
    let cfg = ExportConfig {
        pools: args.pools,
        out: args.out,
        image_size: u32::try_from(config.image_size).context("image_size")?,
        max_seq_len: config.max_seq_len,
        max_cd_1e3: args.max_cd,
        targets: match (args.with_truth, args.pairs, args.all) {
            (true, _, _) => ExportTargets::BestAndTruth,
            (_, true, _) => ExportTargets::Pair,
            (_, _, true) => ExportTargets::All,
            _ => ExportTargets::Best,
        },
        threads: args.threads,
    };
    let s = export_pool(&cfg)?;
    println!(
        "{} records from {} of {} items in {} (mean best CD {:.1}, mean candidate CD {:.1}; \
         {} without a usable candidate, {} over --max-cd, {} too long)",
        s.records,
        s.items_exported,
        s.items,
        cfg.out.display(),
        s.mean_best_cd_1e3,
        s.mean_candidate_cd_1e3,
        s.items_without_candidate,
        s.items_over_max_cd,
        s.items_too_long
    );
    Ok(())
}
