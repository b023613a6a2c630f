//! The decoder trunk shared by both networks (MODEL_SPEC.md section 3): the four summed
//! embeddings (plus, for a deletion model with vertex features, `embed.vertex` of section
//! 2.3), `layers.{i}` blocks and `ln_f`, over `concat(prefix, tokens)`.

use crate::backend::{AttnSeq, Backend, BackendResult};
use crate::conditioning::{vertex_feature_values, VertexCounts};
use crate::config::Config;
use crate::error::LoadError;
use crate::layout::TokenIds;
use crate::models::block::{Scratch, Stack};
use crate::models::table;
use crate::weights::VarBuilder;

/// Weights under `embed.*`, `layers.*` and `ln_f`.
#[derive(Debug)]
pub struct Decoder<B: Backend> {
    token: B::Tensor,
    run: B::Tensor,
    segment: B::Tensor,
    pos: B::Tensor,
    /// `embed.vertex.weight` `[d, F]` row-major, on the host (`F` = 6 inputs per token).
    vertex: Option<Vec<f32>>,
    d: usize,
    stack: Stack<B>,
}

impl<B: Backend> Decoder<B> {
    /// Loads from the root of the name tree.
    pub fn load(be: &B, root: &VarBuilder<'_>, cfg: &Config) -> Result<Self, LoadError> {
        let (d, v) = (cfg.d_model, cfg.vocab);
        let e = root.pp("embed");
        Ok(Self {
            token: table(be, &e.pp("token").get_self(&[v, d])?)?,
            run: table(be, &e.pp("run").get_self(&[10, d])?)?,
            segment: table(be, &e.pp("segment").get_self(&[2, d])?)?,
            pos: table(be, &e.pp("pos").get_self(&[cfg.max_seq_len, d])?)?,
            vertex: if cfg.vertex_features > 0 {
                Some(
                    e.pp("vertex")
                        .get("weight", &[d, cfg.vertex_features])?
                        .data
                        .to_f32(),
                )
            } else {
                None
            },
            d,
            stack: Stack::load(be, &root.pp("layers"), &root.pp("ln_f"), cfg.layers, cfg)?,
        })
    }

    /// Blocks (KV cache layers).
    pub fn layers(&self) -> usize {
        self.stack.len()
    }

    /// Writes the summed embeddings of `ids` into `x` (rows set to `ids.len()`), through
    /// `flat`, a reusable buffer for the flattened ids.
    pub fn embed(
        &self,
        be: &B,
        ids: &[TokenIds],
        flat: &mut Vec<u32>,
        x: &mut B::Tensor,
    ) -> BackendResult<()> {
        flat.clear();
        flat.extend(ids.iter().flatten());
        be.set_rows(x, ids.len())?;
        be.embed(&[&self.token, &self.run, &self.segment, &self.pos], flat, x)
    }

    /// Whether the embeddings take vertex features (`embed.vertex`).
    pub fn has_vertex_features(&self) -> bool {
        self.vertex.is_some()
    }

    /// `embed.vertex(counts / (2r + 1))` for each row of `counts`, `[counts.len(), d]`
    /// row-major (host values; the caller adds them to the token embeddings). `None` for a
    /// model without vertex features.
    pub fn vertex_rows(&self, counts: &[VertexCounts]) -> Option<Vec<f32>> {
        let w = self.vertex.as_ref()?;
        let f = w.len() / self.d.max(1);
        let mut out = Vec::with_capacity(counts.len() * self.d);
        for c in counts {
            let x = vertex_feature_values(c);
            out.extend(
                w.chunks_exact(f)
                    .map(|row| row.iter().zip(&x).map(|(w, x)| w * x).sum::<f32>()),
            );
        }
        Some(out)
    }

    /// Runs the trunk over `x`; leaves `h = ln_f(x)` in `h`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        be: &B,
        s: &mut Scratch<B>,
        x: &mut B::Tensor,
        h: &mut B::Tensor,
        eps: f32,
        cache: &mut B::KvCache,
        seqs: &[AttnSeq],
    ) -> BackendResult<()> {
        self.stack.forward(be, s, x, h, eps, cache, seqs)
    }
}
