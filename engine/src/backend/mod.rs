//! The seam between the model graphs and the hardware.
//!
//! A [`Backend`] owns three kinds of objects: weight matrices in whatever layout its kernels
//! want ([`Backend::Matrix`]), f32 tensors of `[rows, cols]` for activations and small
//! parameters ([`Backend::Tensor`]), and KV caches ([`Backend::KvCache`]). The model code in
//! [`crate::models`] is written once against the operations below, which are the fused units
//! the kernels implement (a GEMM with its bias and activation, a residual add with the next
//! LayerNorm, attention over the cache including the cache update). A backend keeps tensors
//! where its kernels run; the host only writes inputs and reads logits, both through caller
//! buffers. Two backends implement it: [`cpu`] (hand-written SIMD kernels) and [`vulkan`]
//! (compute shaders through raw Vulkan); [`select`] picks one at run time.
//!
//! Every operation can fail with a [`BackendError`]: a device can be lost or run out of
//! memory, and that reaches the caller as a value. A device backend may record operations and
//! run them later; [`Backend::read`] (and [`Backend::finish`]) wait for everything recorded
//! before it, so a device error may surface there rather than at the operation that caused it.
//!
//! Tensors carry a row capacity fixed at creation; [`Backend::set_rows`] changes the logical row
//! count within it without allocating, which is what keeps the decode loop allocation-free.

mod args;
pub mod cpu;
mod error;
pub mod select;
pub mod vulkan;

use std::fmt;

pub use args::{Act, AttnSeq};
pub use error::{BackendError, BackendResult};

use crate::weights::TensorData;

/// Operations the model graphs run; see the module docs.
///
/// Sizes passed in are checked by the model code (they follow from the config); a backend may
/// panic on inconsistent sizes, which would be a bug in the engine, not bad input. Device
/// failures are returned as [`BackendError`]s.
pub trait Backend: Send + Sync + fmt::Debug + 'static {
    /// A weight matrix `[out, in]`.
    type Matrix: Send + Sync + fmt::Debug;
    /// An f32 tensor `[rows, cols]`.
    type Tensor: Send + Sync + fmt::Debug;
    /// Keys and values of a set of sequences ("slots").
    type KvCache: Send + Sync + fmt::Debug;

    /// Short description for reports (`cpu-avx512 x2`).
    fn name(&self) -> String;

    /// Uploads a row-major weight matrix `[rows, cols]`.
    fn matrix(&self, rows: usize, cols: usize, data: &TensorData) -> BackendResult<Self::Matrix>;
    /// A zeroed tensor with room for `rows` rows.
    fn tensor(&self, rows: usize, cols: usize) -> BackendResult<Self::Tensor>;
    /// A tensor holding `data` (`rows * cols` values).
    fn tensor_from(&self, rows: usize, cols: usize, data: &[f32]) -> BackendResult<Self::Tensor>;
    /// Logical row count.
    fn rows(&self, t: &Self::Tensor) -> usize;
    /// Sets the logical row count; grows the capacity (allocating) only if needed.
    fn set_rows(&self, t: &mut Self::Tensor, rows: usize) -> BackendResult<()>;
    /// Writes `data` into rows starting at `row0`.
    fn write(&self, t: &mut Self::Tensor, row0: usize, data: &[f32]) -> BackendResult<()>;
    /// Copies rows `row0 .. row0 + out.len() / cols` into `out`, after everything recorded
    /// before it has run.
    fn read(&self, t: &Self::Tensor, row0: usize, out: &mut [f32]) -> BackendResult<()>;
    /// Waits until everything recorded so far has run (benchmarks time with it). A backend
    /// that runs each operation when it is called has nothing to wait for.
    fn finish(&self) -> BackendResult<()> {
        Ok(())
    }

    /// Copies `rows` rows of `src` from `src_row0` to `dst` at `dst_row0`.
    fn copy_rows(
        &self,
        src: &Self::Tensor,
        src_row0: usize,
        rows: usize,
        dst: &mut Self::Tensor,
        dst_row0: usize,
    ) -> BackendResult<()>;
    /// `out[r] = sum_j tables[j][ids[r * tables.len() + j]]`.
    fn embed(
        &self,
        tables: &[&Self::Tensor],
        ids: &[u32],
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
    /// `x += y`, same shape.
    fn add(&self, x: &mut Self::Tensor, y: &Self::Tensor) -> BackendResult<()>;
    /// `out = act(x W^T + bias)`.
    fn linear(
        &self,
        x: &Self::Tensor,
        w: &Self::Matrix,
        bias: Option<&Self::Tensor>,
        act: Act,
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
    /// `out = LN(x)`.
    fn layer_norm(
        &self,
        x: &Self::Tensor,
        w: &Self::Tensor,
        b: &Self::Tensor,
        eps: f32,
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
    /// `x += delta; out = LN(x)`.
    fn add_layer_norm(
        &self,
        x: &mut Self::Tensor,
        delta: &Self::Tensor,
        w: &Self::Tensor,
        b: &Self::Tensor,
        eps: f32,
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
    /// The speculator step: `out = GELU(RMSLN(x + alpha * table[ids[r]]) * w + b)`.
    #[allow(clippy::too_many_arguments)]
    fn spec_mix(
        &self,
        x: &Self::Tensor,
        table: &Self::Tensor,
        ids: &[u32],
        alpha: f32,
        w: &Self::Tensor,
        b: &Self::Tensor,
        eps: f32,
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
    /// `out[i] = concat(x[starts[i]], ..., x[starts[i] + width - 1])`.
    fn gather_rows(
        &self,
        x: &Self::Tensor,
        starts: &[usize],
        width: usize,
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;

    /// How many independent parts of a workload [`Backend::run_parts`] runs at once (1: one
    /// after another).
    fn parallel_parts(&self) -> usize {
        1
    }
    /// Calls `f(i, be)` for every `i < parts`, possibly concurrently; `be` is the backend that
    /// part `i` runs its kernels on. The CPU backend spreads the parts over its threads and
    /// hands each a single-threaded view of itself (same ISA, same numbers: a kernel's
    /// results do not depend on its thread split), so that a decode batch split into parts
    /// synchronises once per step instead of once per kernel. The default runs the parts one
    /// after another on `self`.
    /// Stops at the first part that fails and returns its error (parts already running finish).
    fn run_parts(
        &self,
        parts: usize,
        f: &(dyn Fn(usize, &Self) -> BackendResult<()> + Sync),
    ) -> BackendResult<()> {
        for i in 0..parts {
            f(i, self)?;
        }
        Ok(())
    }

    /// A cache for `slots` sequences of up to `capacity` positions.
    fn kv_cache(
        &self,
        layers: usize,
        heads: usize,
        head_dim: usize,
        capacity: usize,
        slots: usize,
    ) -> BackendResult<Self::KvCache>;
    /// Grows a cache to at least `slots` slots.
    fn kv_ensure_slots(&self, cache: &mut Self::KvCache, slots: usize) -> BackendResult<()>;
    /// Copies the keys and values of positions `0..positions` (every layer and head) of slot
    /// `src_slot` into slot `dst_slot` of `dst`: from `src`, another cache of this backend
    /// made with the same shape, or with `None` from `dst` itself (then the slots differ).
    /// Lets sequences that share a prefix prefill it once.
    fn kv_copy_prefix(
        &self,
        src: Option<&Self::KvCache>,
        src_slot: usize,
        dst: &mut Self::KvCache,
        dst_slot: usize,
        positions: usize,
    ) -> BackendResult<()>;
    /// Stores the keys and values of `qkv` (`[rows, 3d]`) at each sequence's positions, then
    /// `out = softmax(q k^T / sqrt(dh) + mask) v` per head (mask from [`AttnSeq::prefix`]).
    fn attention(
        &self,
        qkv: &Self::Tensor,
        cache: &mut Self::KvCache,
        layer: usize,
        seqs: &[AttnSeq],
        out: &mut Self::Tensor,
    ) -> BackendResult<()>;
}
