//! Writing a dataset directory: samples built in parallel, grouped into shards, a manifest.
//!
//! Sample `i` of a dataset is always [`build_sample`]`(split, seed, i)`, whatever the thread
//! count or shard size, so a dataset is reproducible from its manifest alone.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

use crate::error::DataError;
use crate::sample::{build_sample, EditSample, SampleConfig};
use crate::shapes::{Category, Split};
use crate::shard::{
    shard_file_name, write_shard, Manifest, ShardEntry, FORMAT_VERSION, SEQUENCE_LAYOUT,
};

/// Default number of samples per shard.
pub const DEFAULT_SHARD_SIZE: usize = 1024;

/// What to write.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// The split the shapes come from.
    pub split: Split,
    /// Dataset seed: with the split and the index, it determines every sample.
    pub seed: u64,
    /// Number of samples.
    pub count: usize,
    /// Samples per shard file.
    pub shard_size: usize,
    /// Worker threads (0: rayon's default, one per core).
    pub threads: usize,
    /// Per-sample settings.
    pub sample: SampleConfig,
}

impl DatasetConfig {
    /// A configuration with the default shard size, threads and sample settings.
    pub fn new(split: Split, seed: u64, count: usize) -> DatasetConfig {
        DatasetConfig {
            split,
            seed,
            count,
            shard_size: DEFAULT_SHARD_SIZE,
            threads: 0,
            sample: SampleConfig::default(),
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), DataError> {
        if self.shard_size == 0 {
            return Err(DataError::InvalidConfig {
                field: "shard_size",
                reason: "must be at least 1".into(),
            });
        }
        self.sample.validate()
    }
}

/// Builds samples `range` of a dataset on a pool of `threads` workers (0: one per core),
/// calling `progress(1)` as each one completes. The result is in index order.
pub fn build_samples(
    split: Split,
    seed: u64,
    range: std::ops::Range<u64>,
    config: &SampleConfig,
    threads: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<EditSample>, DataError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| DataError::InvalidConfig {
            field: "threads",
            reason: e.to_string(),
        })?;
    pool.install(|| build_in_pool(split, seed, range, config, progress))
}

fn build_in_pool(
    split: Split,
    seed: u64,
    range: std::ops::Range<u64>,
    config: &SampleConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<EditSample>, DataError> {
    // Stop the other workers early once one sample has failed.
    let failed = AtomicBool::new(false);
    let results: Vec<Result<EditSample, DataError>> = range
        .into_par_iter()
        .map(|i| {
            if failed.load(Ordering::Relaxed) {
                return Err(DataError::Cancelled);
            }
            let s = build_sample(split, seed, i, config);
            if s.is_err() {
                failed.store(true, Ordering::Relaxed);
            }
            progress(1);
            s
        })
        .collect();
    if failed.load(Ordering::Relaxed) {
        // Report the real error, not a `Cancelled` that it caused.
        let real = results
            .into_iter()
            .filter_map(Result::err)
            .find(|e| !matches!(e, DataError::Cancelled));
        return Err(real.unwrap_or(DataError::Cancelled));
    }
    Ok(results.into_iter().filter_map(Result::ok).collect())
}

/// Writes the dataset to `out` (created if missing): shards `shard-00000.safetensors`, ...
/// and `manifest.json`, which is written last so a directory with a manifest is complete.
pub fn write_dataset(
    config: &DatasetConfig,
    out: &Path,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Manifest, DataError> {
    config.validate()?;
    std::fs::create_dir_all(out).map_err(|source| DataError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .build()
        .map_err(|e| DataError::InvalidConfig {
            field: "threads",
            reason: e.to_string(),
        })?;
    let mut shards = Vec::new();
    let mut start = 0usize;
    while start < config.count {
        let end = (start + config.shard_size).min(config.count);
        let samples = pool.install(|| {
            build_in_pool(
                config.split,
                config.seed,
                start as u64..end as u64,
                &config.sample,
                progress,
            )
        })?;
        let records: Vec<_> = samples.iter().map(EditSample::to_record).collect();
        let file = shard_file_name(shards.len());
        write_shard(
            &out.join(&file),
            &records,
            config.sample.image_size as usize,
        )?;
        shards.push(ShardEntry {
            file,
            count: records.len(),
        });
        start = end;
    }
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        sequence_layout: SEQUENCE_LAYOUT.to_string(),
        quant_bins: meshpad_mesh::QuantizedMesh::BINS,
        image_size: config.sample.image_size,
        split: config.split.name().to_string(),
        seed: config.seed,
        count: config.count,
        scratch_fraction: config.sample.scratch_fraction,
        part_fraction: config.sample.part_fraction,
        categories: Category::ALL.iter().map(|c| c.name().to_string()).collect(),
        shards,
    };
    manifest.write(out)?;
    Ok(manifest)
}
