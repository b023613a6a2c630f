//! `manifest.json` of a dataset directory (data/SHARDS.md, "manifest.json").

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::DataError;

/// Version of the shard format written by this crate. Version 2 added `del_features` (six
/// window counts per token), version 3 widened them to the nine vertex features.
pub const FORMAT_VERSION: u32 = 3;
/// Versions [`Manifest::read`] accepts: version 1 is version 3 without `del_features`, version
/// 2 reads as version 1 here (its six-feature rows are skipped, see `read_shard`).
pub const READABLE_FORMAT_VERSIONS: [u32; 3] = [1, 2, 3];
/// Sequence layout name of the token fields (engine/MODEL_SPEC.md).
pub const SEQUENCE_LAYOUT: &str = "amt-v1";
/// File name of the manifest inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// One shard file of a dataset.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// File name relative to the dataset directory.
    pub file: String,
    /// Number of samples in the shard.
    pub count: usize,
}

/// The manifest: what a dataset directory holds and how to read it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Shard format version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Token sequence layout ([`SEQUENCE_LAYOUT`]).
    pub sequence_layout: String,
    /// Quantization bins of the coordinate tokens.
    pub quant_bins: u32,
    /// Side of the square sketch bitmaps.
    pub image_size: u32,
    /// Split name: `train`, `val` or `test`.
    pub split: String,
    /// Dataset seed.
    pub seed: u64,
    /// Total number of samples over all shards.
    pub count: usize,
    /// Fraction of samples generated as generation from scratch (`M_k` empty). Additive field
    /// (not in format version 1's first draft); readers that do not know it ignore it.
    #[serde(default)]
    pub scratch_fraction: f64,
    /// Probability that an editing sample erases whole parts (`SampleConfig::part_fraction`).
    /// Additive field: absent in older manifests, which had none.
    #[serde(default)]
    pub part_fraction: f64,
    /// Category names; a shard's `category` tensor indexes this list.
    pub categories: Vec<String>,
    /// The shards, in sample order.
    pub shards: Vec<ShardEntry>,
}

impl Manifest {
    /// Writes the manifest as pretty JSON to `dir/manifest.json`.
    pub fn write(&self, dir: &Path) -> Result<(), DataError> {
        let path = dir.join(MANIFEST_FILE);
        let json = serde_json::to_string_pretty(self)?;
        std::fs::write(&path, json + "\n").map_err(|source| DataError::Io { path, source })
    }

    /// Reads and checks `dir/manifest.json`.
    pub fn read(dir: &Path) -> Result<Manifest, DataError> {
        let path = dir.join(MANIFEST_FILE);
        let text =
            std::fs::read_to_string(&path).map_err(|source| DataError::Io { path, source })?;
        let manifest: Manifest = serde_json::from_str(&text)?;
        if !READABLE_FORMAT_VERSIONS.contains(&manifest.format_version) {
            return Err(DataError::ShardFormat(format!(
                "manifest format_version {} (this reader knows {READABLE_FORMAT_VERSIONS:?})",
                manifest.format_version
            )));
        }
        if manifest.sequence_layout != SEQUENCE_LAYOUT {
            return Err(DataError::ShardFormat(format!(
                "manifest sequence_layout {:?} (this reader knows {SEQUENCE_LAYOUT:?})",
                manifest.sequence_layout
            )));
        }
        let total: usize = manifest.shards.iter().map(|s| s.count).sum();
        if total != manifest.count {
            return Err(DataError::ShardFormat(format!(
                "manifest count {} but its shards hold {total}",
                manifest.count
            )));
        }
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Manifest {
        Manifest {
            format_version: FORMAT_VERSION,
            sequence_layout: SEQUENCE_LAYOUT.to_string(),
            quant_bins: 128,
            image_size: 128,
            split: "train".into(),
            seed: 7,
            count: 3,
            scratch_fraction: 0.3,
            part_fraction: 0.0,
            categories: vec!["chair".into(), "table".into()],
            shards: vec![
                ShardEntry {
                    file: "shard-00000.safetensors".into(),
                    count: 2,
                },
                ShardEntry {
                    file: "shard-00001.safetensors".into(),
                    count: 1,
                },
            ],
        }
    }

    #[test]
    fn manifest_round_trips_through_json_on_disk() {
        let dir = std::env::temp_dir().join(format!("meshpad-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let m = example();
        m.write(&dir).expect("write");
        assert_eq!(Manifest::read(&dir).expect("read"), m);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn format_1_manifests_read_and_unknown_versions_do_not() {
        let dir = std::env::temp_dir().join(format!("meshpad-manifest-v1-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut m = example();
        m.format_version = 1;
        m.write(&dir).expect("write");
        assert_eq!(Manifest::read(&dir).expect("read v1"), m);
        m.format_version = 4;
        m.write(&dir).expect("write");
        assert!(matches!(
            Manifest::read(&dir),
            Err(DataError::ShardFormat(_))
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn inconsistent_counts_are_rejected() {
        let dir = std::env::temp_dir().join(format!("meshpad-manifest-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let mut m = example();
        m.count = 4;
        m.write(&dir).expect("write");
        assert!(matches!(
            Manifest::read(&dir),
            Err(DataError::ShardFormat(_))
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
