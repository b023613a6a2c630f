//! Writing records to a safetensors shard.

use std::borrow::Cow;
use std::path::Path;

use safetensors::{Dtype, View};

use super::{channel_bytes, ShardRecord, VERTEX_FEATURES};
use crate::error::DataError;

/// File name of shard number `index` (`shard-00000.safetensors`, ...).
pub fn shard_file_name(index: usize) -> String {
    format!("shard-{index:05}.safetensors")
}

/// An owned little-endian tensor for the safetensors serializer.
struct Column {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Column {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Concatenates a variable-length field into (values, offsets) columns.
fn ragged_u16<'a>(rows: impl Iterator<Item = &'a [u16]>, n: usize) -> (Column, Column) {
    let mut values = Vec::new();
    let mut offsets = Vec::with_capacity((n + 1) * 8);
    let mut total: i64 = 0;
    offsets.extend_from_slice(&total.to_le_bytes());
    for row in rows {
        for t in row {
            values.extend_from_slice(&t.to_le_bytes());
        }
        total += row.len() as i64;
        offsets.extend_from_slice(&total.to_le_bytes());
    }
    (
        Column {
            dtype: Dtype::U16,
            shape: vec![values.len() / 2],
            bytes: values,
        },
        Column {
            dtype: Dtype::I64,
            shape: vec![n + 1],
            bytes: offsets,
        },
    )
}

/// Checks one record against the contract before anything is written.
fn check(i: usize, r: &ShardRecord, image_size: usize) -> Result<(), DataError> {
    if r.del_labels.len() != r.del_tokens.len() {
        return Err(DataError::ShardFormat(format!(
            "record {i}: {} deletion labels for {} deletion tokens",
            r.del_labels.len(),
            r.del_tokens.len()
        )));
    }
    if let Some(f) = &r.del_features {
        if f.len() != r.del_tokens.len() {
            return Err(DataError::ShardFormat(format!(
                "record {i}: {} deletion feature rows for {} deletion tokens",
                f.len(),
                r.del_tokens.len()
            )));
        }
    }
    let want = 2 * channel_bytes(image_size);
    if r.sketch.len() != want {
        return Err(DataError::ShardFormat(format!(
            "record {i}: sketch of {} bytes, expected {want} for {image_size}x{image_size}",
            r.sketch.len()
        )));
    }
    Ok(())
}

/// The `del_features` column: present when every record has features (format 3), absent when
/// none has (a format 1 shard); a shard mixing both could not be described by one manifest
/// version, so that is an error.
fn features_column(records: &[ShardRecord]) -> Result<Option<Column>, DataError> {
    let with = records.iter().filter(|r| r.del_features.is_some()).count();
    if with == 0 && !records.is_empty() {
        return Ok(None);
    }
    if with != records.len() {
        return Err(DataError::ShardFormat(format!(
            "{with} of {} records have deletion features: all or none must",
            records.len()
        )));
    }
    let bytes: Vec<u8> = records
        .iter()
        .flat_map(|r| r.del_features.iter().flatten().flatten().copied())
        .collect();
    Ok(Some(Column {
        dtype: Dtype::U8,
        shape: vec![bytes.len() / VERTEX_FEATURES, VERTEX_FEATURES],
        bytes,
    }))
}

/// Serializes records into the bytes of one shard.
pub fn write_shard_bytes(records: &[ShardRecord], image_size: usize) -> Result<Vec<u8>, DataError> {
    if image_size == 0 || !image_size.is_multiple_of(8) {
        return Err(DataError::InvalidConfig {
            field: "image_size",
            reason: format!("{image_size} is not a positive multiple of 8"),
        });
    }
    for (i, r) in records.iter().enumerate() {
        check(i, r, image_size)?;
    }
    let n = records.len();
    let (kept, kept_off) = ragged_u16(records.iter().map(|r| r.kept_tokens.as_slice()), n);
    let (target, target_off) = ragged_u16(records.iter().map(|r| r.target_tokens.as_slice()), n);
    let (del, del_off) = ragged_u16(records.iter().map(|r| r.del_tokens.as_slice()), n);
    let labels: Vec<u8> = records
        .iter()
        .flat_map(|r| r.del_labels.iter().copied())
        .collect();
    let sketch: Vec<u8> = records
        .iter()
        .flat_map(|r| r.sketch.iter().copied())
        .collect();
    let features = features_column(records)?;
    let mut columns = vec![
        ("kept_tokens", kept),
        ("kept_offsets", kept_off),
        ("target_tokens", target),
        ("target_offsets", target_off),
        ("del_tokens", del),
        ("del_offsets", del_off),
        (
            "del_labels",
            Column {
                dtype: Dtype::U8,
                shape: vec![labels.len()],
                bytes: labels,
            },
        ),
        (
            "sketch",
            Column {
                dtype: Dtype::U8,
                shape: vec![n, 2, channel_bytes(image_size)],
                bytes: sketch,
            },
        ),
        (
            "category",
            Column {
                dtype: Dtype::U8,
                shape: vec![n],
                bytes: records.iter().map(|r| r.category).collect(),
            },
        ),
        (
            "shape_seed",
            Column {
                dtype: Dtype::U64,
                shape: vec![n],
                bytes: records
                    .iter()
                    .flat_map(|r| r.shape_seed.to_le_bytes())
                    .collect(),
            },
        ),
        (
            "view",
            Column {
                dtype: Dtype::F32,
                shape: vec![n, 2],
                bytes: records
                    .iter()
                    .flat_map(|r| r.view.iter().flat_map(|v| v.to_le_bytes()))
                    .collect(),
            },
        ),
        (
            "scratch",
            Column {
                dtype: Dtype::U8,
                shape: vec![n],
                bytes: records.iter().map(|r| u8::from(r.scratch)).collect(),
            },
        ),
    ];
    if let Some(f) = features {
        columns.push(("del_features", f));
    }
    let views = columns.iter().map(|(name, c)| (*name, c));
    Ok(safetensors::serialize(views, None)?)
}

/// Writes records to a shard file, via a temporary file renamed into place so a reader never
/// sees a half-written shard.
pub fn write_shard(
    path: &Path,
    records: &[ShardRecord],
    image_size: usize,
) -> Result<(), DataError> {
    let bytes = write_shard_bytes(records, image_size)?;
    let tmp = path.with_extension("safetensors.partial");
    std::fs::write(&tmp, &bytes).map_err(|source| DataError::Io {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })
}
