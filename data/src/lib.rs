//! `meshpad-data`: the procedural corpus and the editing-sample generator of MeshPad.
//!
//! Owns the procedural low-poly shape generator ([`shapes`]), the paper's random crop volumes
//! ([`volume`]), the construction of one editing sample in memory ([`sample::build_sample`]
//! and [`sample::EditSample`]: `M_c`, `M`, `M_k`, `M_r`, view, sketch, tokens, deletion
//! labels), the training shard format (data/SHARDS.md: [`shard::write_shard`],
//! [`shard::read_shard`], [`shard::Manifest`]), the parallel dataset writer
//! ([`dataset::write_dataset`]) and the dataset card ([`card`]).
//!
//! It does not own mesh types, quantization or the tokenizer (`meshpad-mesh`), rendering,
//! edge maps, stroke splitting or sketch augmentation (`meshpad-sketch`), the `meshpad dataset`
//! command line (`meshpad-cli`) or training (`training/`, which reads the shards with
//! safetensors + numpy).
//!
//! ```
//! use meshpad_data::sample::{build_sample, SampleConfig};
//! use meshpad_data::shapes::Split;
//!
//! let sample = build_sample(Split::Test, 7, 0, &SampleConfig::default())?;
//! assert!(!sample.edited.is_empty()); // M_r is never empty
//! assert!(sample.addition_len() <= 2048 && sample.deletion_len() <= 2048);
//! assert_eq!(sample.del_labels.len(), sample.del_tokens.len());
//! let record = sample.to_record(); // what a shard stores
//! assert_eq!(record.sketch.len(), 2 * 128 * 128 / 8);
//! # Ok::<(), meshpad_data::DataError>(())
//! ```

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod card;
pub mod dataset;
pub mod error;
pub mod progress;
pub mod sample;
pub mod shapes;
pub mod shard;
pub mod volume;

pub use error::DataError;
