//! The two networks of MODEL_SPEC.md, one model per file, written once against
//! [`Backend`](crate::backend::Backend): the shared [`block`] and [`sketch_encoder`], the
//! [`addition`] decoder with its [`speculator`], and the [`deletion`] scorer with the
//! [`deletion_rule`] that turns its scores into deleted faces.
//!
//! Every layer has a `load(vb, ...)` that takes its tensors by the names of the spec, built
//! from nested prefixes, and a forward that runs backend operations; runtime state (KV caches,
//! scratch tensors) lives apart from the weights.

pub mod addition;
pub mod block;
pub mod decoder;
pub mod deletion;
pub mod deletion_rule;
pub mod sketch_encoder;
pub mod speculator;

use crate::backend::{Backend, BackendResult};
use crate::error::LoadError;
use crate::weights::{HostTensor, TensorData, VarBuilder};

/// `Linear(x) = x W^T + b` with `W` `[out, in]`.
#[derive(Debug)]
pub struct Linear<B: Backend> {
    /// Weight, in the backend's layout.
    pub w: B::Matrix,
    /// Bias `[1, out]`, if the layer has one.
    pub b: Option<B::Tensor>,
}

impl<B: Backend> Linear<B> {
    /// Loads `{vb}.weight` `[out, in]` and, with `bias`, `{vb}.bias` `[out]`.
    pub fn load(
        be: &B,
        vb: &VarBuilder<'_>,
        out: usize,
        inp: usize,
        bias: bool,
    ) -> Result<Self, LoadError> {
        let w = vb.get("weight", &[out, inp])?;
        let b = if bias {
            Some(vector(be, &vb.get("bias", &[out])?)?)
        } else {
            None
        };
        Ok(Self {
            w: be.matrix(out, inp, &w.data)?,
            b,
        })
    }
}

/// LayerNorm weight and bias.
#[derive(Debug)]
pub struct LayerNorm<B: Backend> {
    /// Scale `[1, d]`.
    pub w: B::Tensor,
    /// Shift `[1, d]`.
    pub b: B::Tensor,
}

impl<B: Backend> LayerNorm<B> {
    /// Loads `{vb}.weight` and `{vb}.bias`, both `[d]`.
    pub fn load(be: &B, vb: &VarBuilder<'_>, d: usize) -> Result<Self, LoadError> {
        Ok(Self {
            w: vector(be, &vb.get("weight", &[d])?)?,
            b: vector(be, &vb.get("bias", &[d])?)?,
        })
    }
}

/// A 1-D parameter as a `[1, n]` tensor.
pub fn vector<B: Backend>(be: &B, t: &HostTensor) -> BackendResult<B::Tensor> {
    let v = t.data.to_f32();
    be.tensor_from(1, v.len(), &v)
}

/// A 2-D parameter (embedding table) as a `[rows, cols]` f32 tensor.
pub fn table<B: Backend>(be: &B, t: &HostTensor) -> BackendResult<B::Tensor> {
    let v = t.data.to_f32();
    let cols = t.shape.get(1).copied().unwrap_or(1);
    be.tensor_from(t.shape[0], cols, &v)
}

/// Stacks row-major tensors of the same dtype along rows (fused q/k/v).
pub fn concat_rows(parts: &[HostTensor]) -> TensorData {
    match parts.first().map(|p| &p.data) {
        Some(TensorData::Bf16(_)) => TensorData::Bf16(
            parts
                .iter()
                .flat_map(|p| match &p.data {
                    TensorData::Bf16(v) => v.clone(),
                    // One file has one dtype (checked at open), so this does not happen; widen
                    // to stay total.
                    TensorData::F32(v) => v
                        .iter()
                        .map(|&x| half::bf16::from_f32(x).to_bits())
                        .collect(),
                })
                .collect(),
        ),
        _ => TensorData::F32(parts.iter().flat_map(|p| p.data.to_f32()).collect()),
    }
}
