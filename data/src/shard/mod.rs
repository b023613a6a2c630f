//! Training shards: one record per sample, written as safetensors (data/SHARDS.md).
//!
//! [`ShardRecord`] is the flat, mesh-type-free form of one sample exactly as a shard stores it;
//! [`write_shard`] and [`read_shard`] convert between records and a shard file, and
//! [`Manifest`] describes a dataset directory.

mod decode;
mod manifest;
mod reader;
mod writer;

pub use decode::DecodedRecord;
pub use manifest::{
    Manifest, ShardEntry, FORMAT_VERSION, MANIFEST_FILE, READABLE_FORMAT_VERSIONS, SEQUENCE_LAYOUT,
};
pub use meshpad_sketch::VERTEX_FEATURES;
pub use reader::{read_shard, read_shard_bytes};
pub use writer::{shard_file_name, write_shard, write_shard_bytes};

/// Deletion label of a token of a vertex that stays (`M_k`).
pub const LABEL_KEEP: u8 = 0;
/// Deletion label of a token of a vertex of an `M_r` face.
pub const LABEL_DELETE: u8 = 1;
/// Deletion label of a split (`&`) token.
pub const LABEL_SPLIT: u8 = 2;

/// One sample as a shard stores it.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardRecord {
    /// `tokenize(M_k)` without bos/eos.
    pub kept_tokens: Vec<u16>,
    /// `tokenize(M_r)` without bos/eos.
    pub target_tokens: Vec<u16>,
    /// `tokenize(M)` without bos/eos.
    pub del_tokens: Vec<u16>,
    /// One label per `del_tokens` entry: [`LABEL_KEEP`], [`LABEL_DELETE`] or [`LABEL_SPLIT`].
    pub del_labels: Vec<u8>,
    /// One row per `del_tokens` entry: the deletion model's vertex features
    /// (`meshpad_sketch::vertex_features` of the stored sketch, view and mesh render).
    /// `None` in a format 1 shard, which has no `del_features` tensor (and in a format 2 one,
    /// whose six-value rows are not read).
    pub del_features: Option<Vec<[u8; VERTEX_FEATURES]>>,
    /// Packed sketch bits: channel 0 (I_k) then channel 1 (I_r), each `image_size^2 / 8` bytes,
    /// row-major, most significant bit first.
    pub sketch: Vec<u8>,
    /// Index into the manifest's category list.
    pub category: u8,
    /// Seed of the complete shape `M_c`.
    pub shape_seed: u64,
    /// Azimuth and elevation of the sketch view, in degrees.
    pub view: [f32; 2],
    /// Whether `M_k` is empty (generation from scratch).
    pub scratch: bool,
}

/// Bytes of one packed sketch channel for a square image of side `image_size`.
pub fn channel_bytes(image_size: usize) -> usize {
    image_size * image_size / 8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(i: u16, image_size: usize) -> ShardRecord {
        let n = (i as usize) * 3;
        ShardRecord {
            kept_tokens: (0..n as u16).map(|t| 3 + t % 128).collect(),
            target_tokens: vec![3 + i, 4, 5, 131, 6, 7, 8],
            del_tokens: vec![3, 4, 5, 131],
            del_labels: vec![0, 1, 0, 2],
            del_features: Some(vec![
                [1, 2, 3, 4, 5, 6, 7, 31, 1],
                [1, 2, 3, 4, 5, 6, 7, 31, 1],
                [1, 2, 3, 4, 5, 6, 7, 31, 1],
                [0; VERTEX_FEATURES],
            ]),
            sketch: (0..2 * channel_bytes(image_size))
                .map(|b| (b as u8) ^ (i as u8))
                .collect(),
            category: (i % 5) as u8,
            shape_seed: 1_000_000_007 * u64::from(i),
            view: [f32::from(i) - 45.0, 30.0],
            scratch: i.is_multiple_of(2),
        }
    }

    #[test]
    fn records_round_trip_through_a_shard_file() {
        let records: Vec<ShardRecord> = (0..5).map(|i| record(i, 128)).collect();
        let dir = std::env::temp_dir().join(format!("meshpad-shard-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(shard_file_name(0));
        write_shard(&path, &records, 128).expect("write");
        let back = read_shard(&path).expect("read");
        assert_eq!(back, records);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn empty_kept_sequences_round_trip() {
        let mut r = record(0, 128);
        r.kept_tokens.clear();
        let bytes = write_shard_bytes(std::slice::from_ref(&r), 128).expect("write");
        assert_eq!(read_shard_bytes(&bytes).expect("read"), vec![r]);
    }

    #[test]
    fn misaligned_labels_are_refused_at_write_time() {
        let mut r = record(1, 128);
        r.del_labels.pop();
        assert!(matches!(
            write_shard_bytes(&[r], 128),
            Err(crate::DataError::ShardFormat(_))
        ));
    }

    #[test]
    fn format_1_shards_without_features_still_read() {
        let records: Vec<ShardRecord> = (0..3)
            .map(|i| ShardRecord {
                del_features: None,
                ..record(i, 64)
            })
            .collect();
        let bytes = write_shard_bytes(&records, 64).expect("write");
        let st = safetensors::SafeTensors::deserialize(&bytes).expect("parse");
        assert!(
            st.tensor("del_features").is_err(),
            "a v1 shard has no features"
        );
        assert_eq!(read_shard_bytes(&bytes).expect("read"), records);
    }

    #[test]
    fn features_must_be_aligned_and_present_on_every_record_or_none() {
        let mut short = record(1, 128);
        if let Some(f) = short.del_features.as_mut() {
            f.pop();
        }
        assert!(matches!(
            write_shard_bytes(&[short], 128),
            Err(crate::DataError::ShardFormat(_))
        ));
        let mixed = [
            record(1, 128),
            ShardRecord {
                del_features: None,
                ..record(2, 128)
            },
        ];
        assert!(matches!(
            write_shard_bytes(&mixed, 128),
            Err(crate::DataError::ShardFormat(_))
        ));
    }

    #[test]
    fn a_wrong_sketch_size_is_refused_at_write_time() {
        let mut r = record(1, 128);
        r.sketch.pop();
        assert!(write_shard_bytes(&[r], 128).is_err());
    }

    #[test]
    fn garbage_bytes_are_an_error_not_a_panic() {
        assert!(read_shard_bytes(b"not a shard").is_err());
        assert!(read_shard_bytes(&[]).is_err());
    }

    #[test]
    fn corrupted_offsets_are_an_error_not_a_panic() {
        let records: Vec<ShardRecord> = (0..3).map(|i| record(i, 64)).collect();
        let bytes = write_shard_bytes(&records, 64).expect("write");
        // Flip every byte of the file one at a time over a stride: each result must be Ok or Err.
        for pos in (0..bytes.len()).step_by(7) {
            let mut b = bytes.clone();
            b[pos] ^= 0xA5;
            let _ = read_shard_bytes(&b);
        }
    }
}
