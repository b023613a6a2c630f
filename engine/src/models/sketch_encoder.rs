//! The sketch encoder (MODEL_SPEC.md section 3): a ViT-style encoder over the two-channel
//! keep/edit bitmap, trained from scratch with the decoder (MeshPad paper, Sec. 3.2, with a
//! linear patch embedding in place of a pretrained image encoder). Mirrors `SketchEncoder` in
//! `training/meshpad_model.py`.

use crate::backend::{Act, AttnSeq, Backend};
use crate::config::Config;
use crate::error::{DecodeError, LoadError};
use crate::models::block::{Scratch, Stack};
use crate::models::{table, Linear};
use crate::weights::VarBuilder;

/// Weights under `sketch.*`.
#[derive(Debug)]
pub struct SketchEncoder<B: Backend> {
    patch: Linear<B>,
    pos: B::Tensor,
    stack: Stack<B>,
    cfg: Config,
}

impl<B: Backend> SketchEncoder<B> {
    /// Loads `sketch.patch`, `sketch.pos`, `sketch.layers.{i}` and `sketch.ln_f` from `vb`
    /// (the `sketch` prefix).
    pub fn load(be: &B, vb: &VarBuilder<'_>, cfg: &Config) -> Result<Self, LoadError> {
        let (d, p) = (cfg.d_model, cfg.prefix_len());
        Ok(Self {
            patch: Linear::load(be, &vb.pp("patch"), d, cfg.patch_values(), true)?,
            pos: table(be, &vb.pp("pos").get_self(&[p, d])?),
            stack: Stack::load(be, &vb.pp("layers"), &vb.pp("ln_f"), cfg.sketch_layers, cfg)?,
            cfg: cfg.clone(),
        })
    }

    /// Checks a `[2, S, S]` bitmap.
    pub fn check_sketch(cfg: &Config, sketch: &[f32]) -> Result<(), DecodeError> {
        let s = cfg.image_size;
        let expected = cfg.channels * s * s;
        if sketch.len() != expected {
            return Err(DecodeError::SketchSize {
                expected,
                found: sketch.len(),
                size: s,
            });
        }
        if !sketch.iter().all(|v| v.is_finite()) {
            return Err(DecodeError::SketchNotFinite);
        }
        Ok(())
    }

    /// Flattens the bitmap into `[P, channels * p * p]` patches, row-major patch order, each
    /// patch in (channel, row, column) order (a `Conv2d` weight's order).
    pub fn patches(cfg: &Config, sketch: &[f32]) -> Vec<f32> {
        let (s, p, c) = (cfg.image_size, cfg.patch_size, cfg.channels);
        let n = s / p;
        let mut out = Vec::with_capacity(n * n * c * p * p);
        for py in 0..n {
            for px in 0..n {
                for ch in 0..c {
                    for r in 0..p {
                        let row = ch * s * s + (py * p + r) * s + px * p;
                        out.extend_from_slice(&sketch[row..row + p]);
                    }
                }
            }
        }
        out
    }

    /// Encodes a checked sketch into the `[P, d]` prefix.
    pub fn forward(&self, be: &B, sketch: &[f32]) -> B::Tensor {
        let cfg = &self.cfg;
        let (p, d) = (cfg.prefix_len(), cfg.d_model);
        let patches = Self::patches(cfg, sketch);
        let input = be.tensor_from(p, cfg.patch_values(), &patches);
        let mut x = be.tensor(p, d);
        be.linear(
            &input,
            &self.patch.w,
            self.patch.b.as_ref(),
            Act::Identity,
            &mut x,
        );
        be.add(&mut x, &self.pos);
        let mut a = be.tensor(p, d);
        let mut scratch = Scratch::new(be, cfg, p);
        let mut cache = be.kv_cache(self.stack.len(), cfg.n_heads, cfg.head_dim(), p, 1);
        let seq = AttnSeq {
            slot: 0,
            row0: 0,
            rows: p,
            pos0: 0,
            prefix: p,
        };
        self.stack.forward(
            be,
            &mut scratch,
            &mut x,
            &mut a,
            cfg.ln_eps,
            &mut cache,
            &[seq],
        );
        a
    }
}
