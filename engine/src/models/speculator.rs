//! The vertex-aligned speculator (MODEL_SPEC.md section 3; MeshPad Sec. 3.3 on the MLP
//! speculator of Wertheimer et al. 2024, prior-art section 2): from the hidden state that
//! produced an x coordinate and the sampled x it predicts y, then from its own state and y it
//! predicts z. Mirrors `Speculator` in `training/meshpad_model.py`.

use crate::backend::{Act, Backend, BackendResult};
use crate::config::Config;
use crate::error::LoadError;
use crate::models::{table, LayerNorm, Linear};
use crate::weights::VarBuilder;

/// One prediction stage `j`: `spec.proj.j`, `spec.emb.j`, `spec.ln.j`, `spec.head.j`.
#[derive(Debug)]
struct Stage<B: Backend> {
    proj: Linear<B>,
    emb: B::Tensor,
    ln: LayerNorm<B>,
    head: Linear<B>,
}

/// Weights under `spec.*`.
#[derive(Debug)]
pub struct Speculator<B: Backend> {
    stages: [Stage<B>; 2],
    alpha: f32,
    eps: f32,
}

impl<B: Backend> Speculator<B> {
    /// Loads from the `spec` prefix.
    pub fn load(be: &B, vb: &VarBuilder<'_>, cfg: &Config, alpha: f32) -> Result<Self, LoadError> {
        let (d, v) = (cfg.d_model, cfg.vocab);
        let stage = |j: usize| -> Result<Stage<B>, LoadError> {
            Ok(Stage {
                proj: Linear::load(be, &vb.pp("proj").pp(j), d, d, false)?,
                emb: table(be, &vb.pp("emb").pp(j).get("weight", &[v, d])?)?,
                ln: LayerNorm::load(be, &vb.pp("ln").pp(j), d)?,
                head: Linear::load(be, &vb.pp("head").pp(j), v, d, false)?,
            })
        };
        Ok(Self {
            stages: [stage(0)?, stage(1)?],
            alpha,
            eps: cfg.ln_eps,
        })
    }

    /// Stage `j` (0: y from x, 1: z from y) for every row:
    /// `state_out = GELU(RMSLN_j(proj_j(state_in) + alpha * emb_j[ids]))`,
    /// `logits = head_j(state_out)`. `tmp` is scratch of the state's shape.
    #[allow(clippy::too_many_arguments)]
    pub fn stage(
        &self,
        be: &B,
        j: usize,
        state_in: &B::Tensor,
        ids: &[u32],
        tmp: &mut B::Tensor,
        state_out: &mut B::Tensor,
        logits: &mut B::Tensor,
    ) -> BackendResult<()> {
        let st = &self.stages[j.min(1)];
        be.linear(state_in, &st.proj.w, None, Act::Identity, tmp)?;
        be.spec_mix(
            tmp, &st.emb, ids, self.alpha, &st.ln.w, &st.ln.b, self.eps, state_out,
        )?;
        be.linear(state_out, &st.head.w, None, Act::Identity, logits)
    }
}
