//! Reading a safetensors shard back into records, checking every contract rule on the way.

use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use super::{ShardRecord, LABEL_SPLIT, VERTEX_FEATURES};

/// Width of format 2's `del_features` rows (window counts only).
const FORMAT_2_VERTEX_FEATURES: usize = 6;
use crate::error::DataError;

fn bad(msg: impl Into<String>) -> DataError {
    DataError::ShardFormat(msg.into())
}

/// Fetches a tensor and checks its dtype and rank.
fn tensor<'a>(
    st: &SafeTensors<'a>,
    name: &str,
    dtype: Dtype,
    rank: usize,
) -> Result<(Vec<usize>, &'a [u8]), DataError> {
    let t = st
        .tensor(name)
        .map_err(|e| bad(format!("tensor {name}: {e}")))?;
    if t.dtype() != dtype {
        return Err(bad(format!(
            "tensor {name} is {:?}, expected {dtype:?}",
            t.dtype()
        )));
    }
    if t.shape().len() != rank {
        return Err(bad(format!(
            "tensor {name} has shape {:?}, expected rank {rank}",
            t.shape()
        )));
    }
    Ok((t.shape().to_vec(), t.data()))
}

fn u16s(bytes: &[u8]) -> Vec<u16> {
    bytes
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect()
}

fn i64s(bytes: &[u8]) -> Vec<i64> {
    bytes
        .chunks_exact(8)
        .map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            i64::from_le_bytes(a)
        })
        .collect()
}

/// Reads a ragged field and returns one range per sample, checked against the values' length.
fn ragged(
    st: &SafeTensors<'_>,
    values: &str,
    offsets: &str,
    n: usize,
) -> Result<(Vec<u16>, Vec<std::ops::Range<usize>>), DataError> {
    let (_, vb) = tensor(st, values, Dtype::U16, 1)?;
    let (oshape, ob) = tensor(st, offsets, Dtype::I64, 1)?;
    if oshape[0] != n + 1 {
        return Err(bad(format!(
            "{offsets} has {} entries for {n} samples",
            oshape[0]
        )));
    }
    let vals = u16s(vb);
    let offs = i64s(ob);
    let mut ranges = Vec::with_capacity(n);
    for (i, w) in offs.windows(2).enumerate() {
        let (lo, hi) = (w[0], w[1]);
        if lo < 0 || hi < lo || hi as u64 > vals.len() as u64 {
            return Err(bad(format!(
                "{offsets}[{i}..{}] = {lo}..{hi} is outside 0..{}",
                i + 1,
                vals.len()
            )));
        }
        ranges.push(lo as usize..hi as usize);
    }
    if offs.first() != Some(&0) || offs.last().map(|&l| l as u64) != Some(vals.len() as u64) {
        return Err(bad(format!("{offsets} does not span {values} exactly")));
    }
    Ok((vals, ranges))
}

/// The optional `del_features` tensor (format 3): `[del_tokens, VERTEX_FEATURES]` u8 rows, or
/// `None` when the shard has none (format 1) or has format 2's six window counts per token,
/// which lack the stroke distances and the hidden flag of [`VERTEX_FEATURES`] and cannot be
/// completed from the shard (training/shards.py still reads them for six-feature models).
fn del_features(
    st: &SafeTensors<'_>,
    tokens: usize,
) -> Result<Option<Vec<[u8; VERTEX_FEATURES]>>, DataError> {
    if !st.names().contains(&"del_features") {
        return Ok(None);
    }
    let (shape, bytes) = tensor(st, "del_features", Dtype::U8, 2)?;
    if shape == [tokens, FORMAT_2_VERTEX_FEATURES] {
        return Ok(None);
    }
    if shape != [tokens, VERTEX_FEATURES] {
        return Err(bad(format!(
            "del_features has shape {shape:?}, expected [{tokens}, {VERTEX_FEATURES}]"
        )));
    }
    let rows = bytes
        .chunks_exact(VERTEX_FEATURES)
        .map(|c| {
            let mut row = [0u8; VERTEX_FEATURES];
            row.copy_from_slice(c);
            row
        })
        .collect();
    Ok(Some(rows))
}

/// Parses shard bytes into records.
pub fn read_shard_bytes(bytes: &[u8]) -> Result<Vec<ShardRecord>, DataError> {
    let st = SafeTensors::deserialize(bytes)?;
    let (cshape, category) = tensor(&st, "category", Dtype::U8, 1)?;
    let n = cshape[0];
    let (sshape, sketch) = tensor(&st, "sketch", Dtype::U8, 3)?;
    if sshape[0] != n || sshape[1] != 2 {
        return Err(bad(format!(
            "sketch shape {sshape:?}, expected [{n}, 2, bytes]"
        )));
    }
    let per_sample = 2 * sshape[2];
    let (seed_shape, seeds) = tensor(&st, "shape_seed", Dtype::U64, 1)?;
    let (vshape, views) = tensor(&st, "view", Dtype::F32, 2)?;
    let (xshape, scratch) = tensor(&st, "scratch", Dtype::U8, 1)?;
    if seed_shape[0] != n || vshape != [n, 2] || xshape[0] != n {
        return Err(bad("per-sample tensors disagree on the sample count"));
    }
    let (kept, kept_r) = ragged(&st, "kept_tokens", "kept_offsets", n)?;
    let (target, target_r) = ragged(&st, "target_tokens", "target_offsets", n)?;
    let (del, del_r) = ragged(&st, "del_tokens", "del_offsets", n)?;
    let (lshape, labels) = tensor(&st, "del_labels", Dtype::U8, 1)?;
    if lshape[0] != del.len() {
        return Err(bad(format!(
            "{} deletion labels for {} deletion tokens",
            lshape[0],
            del.len()
        )));
    }
    if let Some(&l) = labels.iter().find(|&&l| l > LABEL_SPLIT) {
        return Err(bad(format!("deletion label {l} is not 0, 1 or 2")));
    }
    let features = del_features(&st, del.len())?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut s = [0u8; 8];
        s.copy_from_slice(&seeds[i * 8..i * 8 + 8]);
        let f = |k: usize| {
            let o = (i * 2 + k) * 4;
            f32::from_le_bytes([views[o], views[o + 1], views[o + 2], views[o + 3]])
        };
        out.push(ShardRecord {
            kept_tokens: kept[kept_r[i].clone()].to_vec(),
            target_tokens: target[target_r[i].clone()].to_vec(),
            del_tokens: del[del_r[i].clone()].to_vec(),
            del_labels: labels[del_r[i].clone()].to_vec(),
            del_features: features.as_ref().map(|f| f[del_r[i].clone()].to_vec()),
            sketch: sketch[i * per_sample..(i + 1) * per_sample].to_vec(),
            category: category[i],
            shape_seed: u64::from_le_bytes(s),
            view: [f(0), f(1)],
            scratch: scratch[i] != 0,
        });
    }
    Ok(out)
}

/// Reads a shard file into records.
pub fn read_shard(path: &Path) -> Result<Vec<ShardRecord>, DataError> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_shard_bytes(&bytes)
}
