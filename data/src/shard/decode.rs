//! Turning a record back into meshes and a sketch (the Rust side of the round trip).

use meshpad_mesh::{tokenizer, QuantizedMesh};
use meshpad_sketch::{Bitmap, StrokeSet};

use super::{channel_bytes, ShardRecord};
use crate::error::DataError;

/// A record decoded into the types the rest of MeshPad works with.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedRecord {
    /// `M_k`, decoded from `kept_tokens`.
    pub kept: QuantizedMesh,
    /// `M_r`, decoded from `target_tokens`.
    pub edited: QuantizedMesh,
    /// `M`, decoded from `del_tokens`.
    pub mesh: QuantizedMesh,
    /// The sketch, unpacked.
    pub strokes: StrokeSet,
}

impl ShardRecord {
    /// Decodes the token sequences into meshes and unpacks the sketch bits.
    pub fn decode(&self, image_size: u32) -> Result<DecodedRecord, DataError> {
        let n = channel_bytes(image_size as usize);
        if self.sketch.len() != 2 * n {
            return Err(DataError::ShardFormat(format!(
                "sketch of {} bytes, expected {} for {image_size}x{image_size}",
                self.sketch.len(),
                2 * n
            )));
        }
        let (keep, edit) = self.sketch.split_at(n);
        Ok(DecodedRecord {
            kept: tokenizer::detokenize(&self.kept_tokens)?,
            edited: tokenizer::detokenize(&self.target_tokens)?,
            mesh: tokenizer::detokenize(&self.del_tokens)?,
            strokes: StrokeSet {
                keep: Bitmap::from_packed(image_size, image_size, keep)?,
                edit: Bitmap::from_packed(image_size, image_size, edit)?,
            },
        })
    }
}
