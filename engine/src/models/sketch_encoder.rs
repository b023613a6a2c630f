//! The sketch encoder (MODEL_SPEC.md section 3): a ViT-style encoder over the two-channel
//! keep/edit bitmap, trained from scratch with the decoder (MeshPad paper, Sec. 3.2, with a
//! linear patch embedding in place of a pretrained image encoder), conditioned on the camera
//! view (section 2.4). Mirrors `SketchEncoder` in `training/meshpad_model.py`.

use crate::backend::{Act, AttnSeq, Backend, BackendResult};
use crate::conditioning::{view_features, ViewAngles};
use crate::config::Config;
use crate::error::{DecodeError, LoadError};
use crate::models::block::{Scratch, Stack};
use crate::models::{table, Linear};
use crate::weights::VarBuilder;

/// `sketch.view`: `Linear(view_features, d)` kept on the host (8 inputs: one small
/// matrix-vector product per request).
#[derive(Debug, Clone)]
struct ViewProjection {
    /// `[d, F]` row-major.
    w: Vec<f32>,
    /// `[d]`.
    b: Vec<f32>,
    inputs: usize,
}

/// Weights under `sketch.*`.
#[derive(Debug)]
pub struct SketchEncoder<B: Backend> {
    patch: Linear<B>,
    pos: B::Tensor,
    view: Option<ViewProjection>,
    stack: Stack<B>,
    cfg: Config,
}

impl<B: Backend> SketchEncoder<B> {
    /// Loads `sketch.patch`, `sketch.pos`, `sketch.view` (when the config has
    /// `view_features`), `sketch.layers.{i}` and `sketch.ln_f` from `vb` (the `sketch` prefix).
    pub fn load(be: &B, vb: &VarBuilder<'_>, cfg: &Config) -> Result<Self, LoadError> {
        let (d, p) = (cfg.d_model, cfg.prefix_len());
        let view = if cfg.view_features > 0 {
            let v = vb.pp("view");
            Some(ViewProjection {
                w: v.get("weight", &[d, cfg.view_features])?.data.to_f32(),
                b: v.get("bias", &[d])?.data.to_f32(),
                inputs: cfg.view_features,
            })
        } else {
            None
        };
        Ok(Self {
            patch: Linear::load(be, &vb.pp("patch"), d, cfg.patch_values(), true)?,
            pos: table(be, &vb.pp("pos").get_self(&[p, d])?)?,
            view,
            stack: Stack::load(be, &vb.pp("layers"), &vb.pp("ln_f"), cfg.sketch_layers, cfg)?,
            cfg: cfg.clone(),
        })
    }

    /// Checks a request's view against the config: a camera-conditioned model
    /// (`view_features` > 0) needs one ([`DecodeError::MissingView`]); a given view must be
    /// finite. A model without view features ignores the view, as the reference does.
    pub fn check_view(cfg: &Config, view: Option<ViewAngles>) -> Result<(), DecodeError> {
        match view {
            Some(v) => v.check().map(|_| ()),
            None if cfg.view_features > 0 => Err(DecodeError::MissingView),
            None => Ok(()),
        }
    }

    /// `sketch.view(view_features(view))`, the `[d]` vector added to every prefix row; `None`
    /// for a model without view features.
    fn view_row(&self, view: Option<ViewAngles>) -> Option<Vec<f32>> {
        let proj = self.view.as_ref()?;
        // Checked by `check_view`; a missing view here would be an engine bug, and the zero
        // vector keeps the function total.
        let f = view.map(view_features).unwrap_or_default();
        let f = &f[..proj.inputs.min(f.len())];
        Some(
            proj.w
                .chunks_exact(proj.inputs)
                .zip(&proj.b)
                .map(|(row, &b)| row.iter().zip(f).map(|(w, x)| w * x).sum::<f32>() + b)
                .collect(),
        )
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

    /// Encodes a checked sketch and view (see [`Self::check_sketch`], [`Self::check_view`])
    /// into the `[P, d]` prefix: `e = patch(patches) + pos + view(view_features)`, then the
    /// blocks and `ln_f`.
    pub fn forward(
        &self,
        be: &B,
        sketch: &[f32],
        view: Option<ViewAngles>,
    ) -> BackendResult<B::Tensor> {
        let cfg = &self.cfg;
        let (p, d) = (cfg.prefix_len(), cfg.d_model);
        let patches = Self::patches(cfg, sketch);
        let input = be.tensor_from(p, cfg.patch_values(), &patches)?;
        let mut x = be.tensor(p, d)?;
        be.linear(
            &input,
            &self.patch.w,
            self.patch.b.as_ref(),
            Act::Identity,
            &mut x,
        )?;
        be.add(&mut x, &self.pos)?;
        if let Some(v) = self.view_row(view) {
            let rows: Vec<f32> = (0..p).flat_map(|_| v.iter().copied()).collect();
            be.add(&mut x, &be.tensor_from(p, d, &rows)?)?;
        }
        let mut a = be.tensor(p, d)?;
        let mut scratch = Scratch::new(be, cfg, p)?;
        let mut cache = be.kv_cache(self.stack.len(), cfg.n_heads, cfg.head_dim(), p, 1)?;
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
        )?;
        Ok(a)
    }
}
