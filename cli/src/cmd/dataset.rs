//! `meshpad dataset`: write procedural editing-sample training shards (data/SHARDS.md), or the
//! dataset card (`--card`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use meshpad_data::card::{write_card, CardConfig};
use meshpad_data::dataset::{write_dataset, DatasetConfig, DEFAULT_SHARD_SIZE};
use meshpad_data::progress::sample_bar;
use meshpad_data::sample::SampleConfig;
use meshpad_data::shapes::Split;

/// Arguments of `meshpad dataset`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Split the shapes come from: train, val, test or test-novel (disjoint shape sets;
    /// test-novel holds the structural variants the others never produce).
    #[arg(long, default_value = "train", value_parser = parse_split)]
    pub split: Split,
    /// Number of samples to write (with --card: samples per split summarised in the card).
    #[arg(long)]
    pub count: usize,
    /// Dataset seed; with the split and the sample index it determines every sample.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (created if missing). With --card: where CARD.md and card.png go.
    #[arg(long)]
    pub out: PathBuf,
    /// Fraction of samples that are generation from scratch (M_k empty).
    #[arg(long, default_value_t = 0.3)]
    pub scratch_fraction: f64,
    /// Fraction of editing samples that erase whole parts of the shape instead of cropping it
    /// by volumes (0: crop edits only, the corpus the shipped models were trained on).
    #[arg(long, default_value_t = 0.0)]
    pub part_fraction: f64,
    /// Samples per shard file.
    #[arg(long, default_value_t = DEFAULT_SHARD_SIZE)]
    pub shard_size: usize,
    /// Worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Write clean sketches, without the training augmentations.
    #[arg(long)]
    pub no_augment: bool,
    /// Write the dataset card (CARD.md + card.png) for every split instead of shards.
    #[arg(long)]
    pub card: bool,
}

fn parse_split(s: &str) -> Result<Split, String> {
    s.parse::<Split>().map_err(|e| e.to_string())
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let sample = SampleConfig {
        scratch_fraction: args.scratch_fraction,
        part_fraction: args.part_fraction,
        augment: !args.no_augment,
        ..SampleConfig::default()
    };
    if args.card {
        let config = CardConfig {
            count_per_split: args.count,
            seed: args.seed,
            threads: args.threads,
            sample,
        };
        let bar = sample_bar(3 * args.count as u64, "card");
        let summary = write_card(&config, &args.out, &|n| bar.inc(n))
            .with_context(|| format!("writing the dataset card to {}", args.out.display()))?;
        bar.finish_and_clear();
        println!("{summary}");
        return Ok(());
    }
    let config = DatasetConfig {
        split: args.split,
        seed: args.seed,
        count: args.count,
        shard_size: args.shard_size,
        threads: args.threads,
        sample,
    };
    let bar = sample_bar(args.count as u64, args.split.name());
    let started = Instant::now();
    let manifest = write_dataset(&config, &args.out, &|n| bar.inc(n))
        .with_context(|| format!("writing {} samples to {}", args.count, args.out.display()))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "wrote {} {} samples in {} shards to {} in {:.1} s ({:.0} samples/s)",
        manifest.count,
        manifest.split,
        manifest.shards.len(),
        args.out.display(),
        secs,
        manifest.count as f64 / secs.max(1e-9)
    );
    Ok(())
}
