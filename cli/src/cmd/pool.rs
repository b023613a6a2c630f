//! `meshpad pool`: candidate pools on the training split, every candidate scored against the
//! ground truth ([`meshpad_eval::pool`]): sharded, resumable, one JSONL line per item.

use std::path::PathBuf;

use meshpad_eval::models::default_models_dir;
use meshpad_eval::pool::{run_pool, PoolConfig, DEFAULT_ITEMS_PER_BATCH, DEFAULT_POOL_CANDIDATES};

use super::batch::Shard;

/// Arguments of `meshpad pool`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory: shard-I-of-N.jsonl and the progress file. A run on a directory that
    /// holds the shard's file goes on where it stopped.
    #[arg(long)]
    pub out: PathBuf,
    /// This process's shard, I/N: the items whose index modulo N is I.
    #[arg(long, default_value = "0/1")]
    pub shard: Shard,
    /// First item (training sample index).
    #[arg(long, default_value_t = 0)]
    pub start: u64,
    /// Items from --start (all shards together).
    #[arg(long, default_value_t = 1000)]
    pub count: u64,
    /// Candidates per item (the rest of the settings are the shipped ones).
    #[arg(long, default_value_t = DEFAULT_POOL_CANDIDATES)]
    pub candidates: usize,
    /// Seed of the training dataset (the training shards').
    #[arg(long, default_value_t = 1)]
    pub train_seed: u64,
    /// Directory holding addition/ (default: ./models, else the repository's).
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Sequences decoded together.
    #[arg(long, default_value_t = meshpad_pipeline::local::DEFAULT_MAX_BATCH)]
    pub max_batch: usize,
    /// Items generated together (their candidates share decode steps).
    #[arg(long, default_value_t = DEFAULT_ITEMS_PER_BATCH)]
    pub items_per_batch: usize,
    /// No progress line per item on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = PoolConfig::new(args.models.unwrap_or_else(default_models_dir), args.out);
    cfg.shard = args.shard.index();
    cfg.shards = args.shard.count();
    cfg.start = args.start;
    cfg.count = args.count;
    cfg.train_seed = args.train_seed;
    cfg.settings = cfg.settings.with_candidates(args.candidates);
    cfg.threads = args.threads;
    cfg.max_batch = args.max_batch;
    cfg.items_per_batch = args.items_per_batch;
    let quiet = args.quiet;
    let p = run_pool(&cfg, &mut |p| {
        if !quiet {
            eprintln!(
                "meshpad pool: shard {}/{}: {}/{} items, {:.0} items/h, {:.0} s",
                p.shard, p.shards, p.items_done, p.items_total, p.items_per_hour, p.seconds
            );
        }
    })?;
    println!(
        "shard {}/{}: {} of {} items in {} ({} this run, {:.0} items/h)",
        p.shard,
        p.shards,
        p.items_done,
        p.items_total,
        cfg.shard_path().display(),
        p.items_this_run,
        p.items_per_hour
    );
    Ok(())
}
