//! The pre-LN transformer block of MODEL_SPEC.md section 3, and a stack of them with its final
//! LayerNorm (used by the sketch encoder and both decoders).
//!
//! Residual adds are fused with the LayerNorm that follows them: a block receives
//! `a = ln1(x)` and leaves `a = next(x')`, where `next` is the following block's `ln1` or the
//! stack's `ln_f`; q, k and v are one GEMM over weights concatenated at load.

use crate::backend::{Act, AttnSeq, Backend, BackendResult};
use crate::config::Config;
use crate::error::LoadError;
use crate::models::{concat_rows, LayerNorm, Linear};
use crate::weights::VarBuilder;

/// One block's weights.
#[derive(Debug)]
pub struct Block<B: Backend> {
    ln1: LayerNorm<B>,
    qkv: Linear<B>,
    o: Linear<B>,
    ln2: LayerNorm<B>,
    fc1: Linear<B>,
    fc2: Linear<B>,
}

impl<B: Backend> Block<B> {
    /// Loads `{vb}.ln1`, `{vb}.attn.{q,k,v,o}`, `{vb}.ln2`, `{vb}.mlp.{fc1,fc2}`.
    pub fn load(be: &B, vb: &VarBuilder<'_>, cfg: &Config) -> Result<Self, LoadError> {
        let (d, f) = (cfg.d_model, cfg.d_ff);
        let attn = vb.pp("attn");
        let (mut ws, mut bs) = (Vec::new(), Vec::new());
        for name in ["q", "k", "v"] {
            let p = attn.pp(name);
            ws.push(p.get("weight", &[d, d])?);
            bs.push(p.get("bias", &[d])?);
        }
        let qkv_b: Vec<f32> = bs.iter().flat_map(|b| b.data.to_f32()).collect();
        let mlp = vb.pp("mlp");
        Ok(Self {
            ln1: LayerNorm::load(be, &vb.pp("ln1"), d)?,
            qkv: Linear {
                w: be.matrix(3 * d, d, &concat_rows(&ws))?,
                b: Some(be.tensor_from(1, 3 * d, &qkv_b)?),
            },
            o: Linear::load(be, &attn.pp("o"), d, d, true)?,
            ln2: LayerNorm::load(be, &vb.pp("ln2"), d)?,
            fc1: Linear::load(be, &mlp.pp("fc1"), f, d, true)?,
            fc2: Linear::load(be, &mlp.pp("fc2"), d, f, true)?,
        })
    }

    /// `x = x + attn(a); x = x + mlp(ln2(x)); a = next(x)`.
    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        be: &B,
        s: &mut Scratch<B>,
        x: &mut B::Tensor,
        a: &mut B::Tensor,
        next: &LayerNorm<B>,
        eps: f32,
        cache: &mut B::KvCache,
        layer: usize,
        seqs: &[AttnSeq],
    ) -> BackendResult<()> {
        be.linear(
            a,
            &self.qkv.w,
            self.qkv.b.as_ref(),
            Act::Identity,
            &mut s.qkv,
        )?;
        be.attention(&s.qkv, cache, layer, seqs, &mut s.attn)?;
        be.linear(
            &s.attn,
            &self.o.w,
            self.o.b.as_ref(),
            Act::Identity,
            &mut s.delta,
        )?;
        be.add_layer_norm(x, &s.delta, &self.ln2.w, &self.ln2.b, eps, a)?;
        be.linear(
            a,
            &self.fc1.w,
            self.fc1.b.as_ref(),
            Act::Gelu,
            &mut s.hidden,
        )?;
        be.linear(
            &s.hidden,
            &self.fc2.w,
            self.fc2.b.as_ref(),
            Act::Identity,
            &mut s.delta,
        )?;
        be.add_layer_norm(x, &s.delta, &next.w, &next.b, eps, a)
    }
}

/// Scratch tensors of a block forward, sized for a row count at creation.
#[derive(Debug)]
pub struct Scratch<B: Backend> {
    qkv: B::Tensor,
    attn: B::Tensor,
    delta: B::Tensor,
    hidden: B::Tensor,
}

impl<B: Backend> Scratch<B> {
    /// Scratch for up to `rows` rows (more rows grow it, allocating).
    pub fn new(be: &B, cfg: &Config, rows: usize) -> BackendResult<Self> {
        let d = cfg.d_model;
        Ok(Self {
            qkv: be.tensor(rows, 3 * d)?,
            attn: be.tensor(rows, d)?,
            delta: be.tensor(rows, d)?,
            hidden: be.tensor(rows, cfg.d_ff)?,
        })
    }
}

/// Blocks `{prefix}.{i}` followed by a final LayerNorm.
#[derive(Debug)]
pub struct Stack<B: Backend> {
    blocks: Vec<Block<B>>,
    ln_f: LayerNorm<B>,
}

impl<B: Backend> Stack<B> {
    /// Loads `n` blocks under `blocks` and the final norm at `ln_f`.
    pub fn load(
        be: &B,
        blocks: &VarBuilder<'_>,
        ln_f: &VarBuilder<'_>,
        n: usize,
        cfg: &Config,
    ) -> Result<Self, LoadError> {
        let blocks = (0..n)
            .map(|i| Block::load(be, &blocks.pp(i), cfg))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            blocks,
            ln_f: LayerNorm::load(be, ln_f, cfg.d_model)?,
        })
    }

    /// Number of blocks (KV cache layers).
    pub fn len(&self) -> usize {
        self.blocks.len()
    }

    /// True for a stack without blocks.
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// Runs the blocks over the rows of `x` (updated in place: the residual stream) and
    /// leaves `ln_f(x)` in `a`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        be: &B,
        s: &mut Scratch<B>,
        x: &mut B::Tensor,
        a: &mut B::Tensor,
        eps: f32,
        cache: &mut B::KvCache,
        seqs: &[AttnSeq],
    ) -> BackendResult<()> {
        let first = self.blocks.first().map_or(&self.ln_f, |b| &b.ln1);
        be.layer_norm(x, &first.w, &first.b, eps, a)?;
        for (i, block) in self.blocks.iter().enumerate() {
            let next = self.blocks.get(i + 1).map_or(&self.ln_f, |b| &b.ln1);
            block.forward(be, s, x, a, next, eps, cache, i, seqs)?;
        }
        Ok(())
    }
}
