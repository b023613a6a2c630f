//! The addition model (MODEL_SPEC.md sections 2-4; MeshPad Sec. 3.2-3.3): a causal decoder over
//! `[sketch prefix][kept tokens S_k][bos][generated S_r]` with the vertex-aligned speculator;
//! the sketch prefix is conditioned on the sketch's camera view (section 2.4). Mirrors
//! `AdditionModel` in `training/meshpad_model.py`.
//!
//! This file holds the weights and the forward passes; the decoding loop (grammar, sampling,
//! batching) is in [`crate::decode`].

use std::path::Path;
use std::sync::Arc;

use crate::backend::{Act, AttnSeq, Backend, BackendResult};
use crate::conditioning::ViewAngles;
use crate::config::{Config, ModelType};
use crate::error::{DecodeError, LoadError};
use crate::layout::{segment_ids, vertex_occurrences, TokenIds, BOS};
use crate::models::block::Scratch;
use crate::models::decoder::Decoder;
use crate::models::sketch_encoder::SketchEncoder;
use crate::models::speculator::Speculator;
use crate::models::Linear;
use crate::weights::{VarBuilder, Weights};

/// An addition model on backend `B`.
#[derive(Debug)]
pub struct AdditionModel<B: Backend> {
    pub(crate) be: Arc<B>,
    pub(crate) cfg: Config,
    pub(crate) sketch: SketchEncoder<B>,
    pub(crate) decoder: Decoder<B>,
    pub(crate) head: Linear<B>,
    pub(crate) spec: Speculator<B>,
}

/// Reads `config.json` and opens `model.safetensors` of a model directory.
pub(crate) fn open_dir(dir: &Path, want: ModelType) -> Result<(Config, Weights), LoadError> {
    let cfg = Config::from_file(&dir.join("config.json"))?;
    if cfg.model_type != want {
        return Err(LoadError::WrongModelType {
            expected: format!("{want:?}").to_lowercase(),
            found: format!("{:?}", cfg.model_type).to_lowercase(),
        });
    }
    let weights = Weights::open(&dir.join("model.safetensors"))?;
    Ok((cfg, weights))
}

/// Hidden states and head logits of a whole sequence, from one full forward pass.
#[derive(Debug, Clone, PartialEq)]
pub struct FullForward {
    /// `h = ln_f(x)` at every token position, `[T, d]` (prefix rows excluded).
    pub hidden: Vec<f32>,
    /// `head(h)` at every token position, `[T, V]`.
    pub logits: Vec<f32>,
}

impl<B: Backend> AdditionModel<B> {
    /// Loads `config.json` and `model.safetensors` from `dir`.
    pub fn load(dir: &Path, be: Arc<B>) -> Result<Self, LoadError> {
        let (cfg, weights) = open_dir(dir, ModelType::Addition)?;
        let model = Self::from_weights(&cfg, &weights.root(), be)?;
        weights.finish()?;
        Ok(model)
    }

    fn from_weights(cfg: &Config, root: &VarBuilder<'_>, be: Arc<B>) -> Result<Self, LoadError> {
        let alpha = cfg.spec_emb_scale.ok_or(LoadError::Config {
            field: "speculator",
            reason: "required for an addition model".into(),
        })?;
        let b = &*be;
        Ok(Self {
            sketch: SketchEncoder::load(b, &root.pp("sketch"), cfg)?,
            decoder: Decoder::load(b, root, cfg)?,
            head: Linear::load(b, &root.pp("head"), cfg.vocab, cfg.d_model, false)?,
            spec: Speculator::load(b, &root.pp("spec"), cfg, alpha)?,
            cfg: cfg.clone(),
            be,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The backend.
    pub fn backend(&self) -> &Arc<B> {
        &self.be
    }

    /// Embedding ids of `kept` (segment 0) followed by `gen` (segment 1).
    pub(crate) fn token_ids(kept: &[u16], gen: &[u16]) -> Vec<TokenIds> {
        let mut ids = Vec::with_capacity(kept.len() + gen.len());
        segment_ids(kept, 0, 0, &mut ids);
        segment_ids(gen, 1, kept.len(), &mut ids);
        ids
    }

    /// Runs the sketch encoder (checked sketch and view) and the decoder over
    /// `[prefix][tokens]` in one pass, writing the cache of `slot`; returns `h` for every row.
    pub(crate) fn prefill(
        &self,
        cache: &mut B::KvCache,
        slot: usize,
        sketch: &[f32],
        view: Option<ViewAngles>,
        ids: &[TokenIds],
    ) -> BackendResult<B::Tensor> {
        let be = &*self.be;
        let cfg = &self.cfg;
        let (p, d) = (cfg.prefix_len(), cfg.d_model);
        let rows = p + ids.len();
        let prefix = self.sketch.forward(be, sketch, view)?;
        let mut x = be.tensor(rows, d)?;
        be.copy_rows(&prefix, 0, p, &mut x, 0)?;
        if !ids.is_empty() {
            let mut emb = be.tensor(ids.len(), d)?;
            let mut flat = Vec::new();
            self.decoder.embed(be, ids, &mut flat, &mut emb)?;
            be.copy_rows(&emb, 0, ids.len(), &mut x, p)?;
        }
        let mut h = be.tensor(rows, d)?;
        let mut scratch = Scratch::new(be, cfg, rows)?;
        let seq = AttnSeq {
            slot,
            row0: 0,
            rows,
            pos0: 0,
            prefix: p,
        };
        self.decoder
            .forward(be, &mut scratch, &mut x, &mut h, cfg.ln_eps, cache, &[seq])?;
        Ok(h)
    }

    /// Checks the kept body and a generated prefix (`gen` must start with bos); the total
    /// must fit `max_seq_len`.
    fn check_sequence(&self, kept: &[u16], gen: &[u16]) -> Result<(), DecodeError> {
        vertex_occurrences(kept)?;
        if let Some((i, &t)) = gen
            .iter()
            .enumerate()
            .find(|&(i, &t)| usize::from(t) >= self.cfg.vocab || (i == 0) != (t == BOS))
        {
            return Err(DecodeError::InvalidToken {
                position: kept.len() + i,
                token: u32::from(t),
            });
        }
        let total = kept.len() + gen.len();
        if total > self.cfg.max_seq_len {
            return Err(DecodeError::SequenceTooLong {
                tokens: total,
                max: self.cfg.max_seq_len,
            });
        }
        Ok(())
    }

    /// One full forward pass over `[sketch][kept][gen]` (no cache reuse): hidden states and
    /// head logits at every token position. The reference the parity tests compare with, and
    /// the check that incremental decoding matches it. `view` is the sketch's camera view
    /// (required by a camera-conditioned model: [`DecodeError::MissingView`]).
    pub fn forward_full(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        kept: &[u16],
        gen: &[u16],
    ) -> Result<FullForward, DecodeError> {
        SketchEncoder::<B>::check_sketch(&self.cfg, sketch)?;
        SketchEncoder::<B>::check_view(&self.cfg, view)?;
        self.check_sequence(kept, gen)?;
        let be = &*self.be;
        let cfg = &self.cfg;
        let (p, d, v) = (cfg.prefix_len(), cfg.d_model, cfg.vocab);
        let ids = Self::token_ids(kept, gen);
        let t = ids.len();
        let mut cache =
            be.kv_cache(self.decoder.layers(), cfg.n_heads, cfg.head_dim(), p + t, 1)?;
        let h = self.prefill(&mut cache, 0, sketch, view, &ids)?;
        let mut hidden = vec![0.0; t * d];
        be.read(&h, p, &mut hidden)?;
        let mut ht = be.tensor(t, d)?;
        be.copy_rows(&h, p, t, &mut ht, 0)?;
        let mut lt = be.tensor(t, v)?;
        be.linear(&ht, &self.head.w, None, Act::Identity, &mut lt)?;
        let mut logits = vec![0.0; t * v];
        be.read(&lt, 0, &mut logits)?;
        Ok(FullForward { hidden, logits })
    }

    /// Head logits at every token position like [`Self::forward_full`], but computed the way
    /// decoding does: one prefill of `[sketch][kept]` into a KV cache, then `gen` fed
    /// `rows_per_step` tokens at a time (1: one token per step, 3: vertex steps). Lets tests
    /// hold the cached path to the full forward pass.
    pub fn forward_incremental(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        kept: &[u16],
        gen: &[u16],
        rows_per_step: usize,
    ) -> Result<Vec<f32>, DecodeError> {
        SketchEncoder::<B>::check_sketch(&self.cfg, sketch)?;
        SketchEncoder::<B>::check_view(&self.cfg, view)?;
        self.check_sequence(kept, gen)?;
        let be = &*self.be;
        let cfg = &self.cfg;
        let (p, d, v) = (cfg.prefix_len(), cfg.d_model, cfg.vocab);
        let ids = Self::token_ids(kept, gen);
        let t = ids.len();
        let mut cache =
            be.kv_cache(self.decoder.layers(), cfg.n_heads, cfg.head_dim(), p + t, 1)?;
        let mut logits = vec![0.0; t * v];
        let h = self.prefill(&mut cache, 0, sketch, view, &ids[..kept.len()])?;
        let head =
            |h: &B::Tensor, row0: usize, rows: usize, out: &mut [f32]| -> BackendResult<()> {
                let mut ht = be.tensor(rows, d)?;
                be.copy_rows(h, row0, rows, &mut ht, 0)?;
                let mut lt = be.tensor(rows, v)?;
                be.linear(&ht, &self.head.w, None, Act::Identity, &mut lt)?;
                be.read(&lt, 0, out)
            };
        if !kept.is_empty() {
            head(&h, p, kept.len(), &mut logits[..kept.len() * v])?;
        }
        let step = rows_per_step.max(1);
        let mut scratch = Scratch::new(be, cfg, step)?;
        let (mut x, mut hs) = (be.tensor(step, d)?, be.tensor(step, d)?);
        let mut flat = Vec::new();
        let mut pos = kept.len();
        while pos < t {
            let rows = step.min(t - pos);
            self.decoder
                .embed(be, &ids[pos..pos + rows], &mut flat, &mut x)?;
            be.set_rows(&mut hs, rows)?;
            let seq = AttnSeq {
                slot: 0,
                row0: 0,
                rows,
                pos0: p + pos,
                prefix: p,
            };
            self.decoder.forward(
                be,
                &mut scratch,
                &mut x,
                &mut hs,
                cfg.ln_eps,
                &mut cache,
                &[seq],
            )?;
            head(&hs, 0, rows, &mut logits[pos * v..(pos + rows) * v])?;
            pos += rows;
        }
        Ok(logits)
    }

    /// Speculator logits `(logits_y, logits_z)`, each `[n, V]`, from hidden states `s0`
    /// (`[n, d]`) and teacher-forced `x`, `y` tokens.
    pub fn speculator_logits(
        &self,
        s0: &[f32],
        x: &[u16],
        y: &[u16],
    ) -> Result<(Vec<f32>, Vec<f32>), DecodeError> {
        let be = &*self.be;
        let (d, v) = (self.cfg.d_model, self.cfg.vocab);
        let n = x.len();
        if s0.len() != n * d || y.len() != n {
            return Err(DecodeError::MalformedSequence(
                "speculator inputs differ in length",
            ));
        }
        if let Some((position, &t)) = x
            .iter()
            .chain(y)
            .enumerate()
            .find(|(_, &t)| usize::from(t) >= v)
        {
            return Err(DecodeError::InvalidToken {
                position,
                token: u32::from(t),
            });
        }
        let s0t = be.tensor_from(n, d, s0)?;
        let (mut tmp, mut s1, mut s2) = (be.tensor(n, d)?, be.tensor(n, d)?, be.tensor(n, d)?);
        let (mut ly, mut lz) = (be.tensor(n, v)?, be.tensor(n, v)?);
        let xi: Vec<u32> = x.iter().map(|&t| u32::from(t)).collect();
        let yi: Vec<u32> = y.iter().map(|&t| u32::from(t)).collect();
        self.spec
            .stage(be, 0, &s0t, &xi, &mut tmp, &mut s1, &mut ly)?;
        self.spec
            .stage(be, 1, &s1, &yi, &mut tmp, &mut s2, &mut lz)?;
        let (mut oy, mut oz) = (vec![0.0; n * v], vec![0.0; n * v]);
        be.read(&ly, 0, &mut oy)?;
        be.read(&lz, 0, &mut oz)?;
        Ok((oy, oz))
    }
}
