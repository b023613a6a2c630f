//! The deletion model (MODEL_SPEC.md sections 2-3; MeshPad Sec. 3.2, eq. 1): a bidirectional
//! encoder over `[sketch prefix][bos][S][eos]` scoring every vertex occurrence from its three
//! coordinate states. Schema version 2 conditions it on the sketch's camera view (section
//! 2.4) and adds, per token of `S`, the stroke counts around the vertex's projection (section
//! 2.3) to the token embeddings. Mirrors `DeletionModel` in `training/meshpad_model.py`.
//!
//! ```no_run
//! use std::sync::Arc;
//! use meshpad_engine::{CpuBackend, DeletionModel, ViewAngles};
//! use meshpad_mesh::io::{import_path, Limits};
//! use meshpad_mesh::tokenizer::tokenize;
//! use meshpad_mesh::QuantizedMesh;
//!
//! let model = DeletionModel::load("models/deletion".as_ref(), Arc::new(CpuBackend::new(0)))?;
//! let mesh = QuantizedMesh::from_mesh(&import_path("chair.glb".as_ref(), &Limits::default())?);
//! let tokens = tokenize(&mesh);
//! let sketch = vec![0.0; 2 * 128 * 128];
//! let view = ViewAngles { azimuth_deg: -45.0, elevation_deg: 30.0 };
//! // One row per token of `tokens.tokens`: `meshpad_sketch::mesh_vertex_features(&strokes,
//! // &camera, &mesh, &tokens.tokens)` computes them from the strokes, camera and mesh.
//! let counts = vec![[0u8; 9]; tokens.tokens.len()];
//! let mask = model.faces_to_delete(&sketch, Some(view), &mesh, &tokens, Some(&counts), None)?;
//! println!("{} faces deleted", mask.face_deleted.iter().filter(|&&d| d).count());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::Path;
use std::sync::Arc;

use meshpad_mesh::tokenizer::Tokens;
use meshpad_mesh::QuantizedMesh;

use crate::backend::{Act, AttnSeq, Backend};
use crate::conditioning::{check_vertex_counts, VertexCounts, ViewAngles, VERTEX_FEATURES};
use crate::config::{Config, ModelType};
use crate::error::{DecodeError, LoadError};
use crate::layout::{segment_ids, vertex_occurrences, BOS, EOS, SPLIT};
use crate::models::addition::open_dir;
use crate::models::block::Scratch;
use crate::models::decoder::Decoder;
use crate::models::deletion_rule::{Decision, DeletionRule};
use crate::models::sketch_encoder::SketchEncoder;
use crate::models::Linear;

/// Index of the hidden flag in a row of vertex features (MODEL_SPEC.md section 2.3).
const HIDDEN_FEATURE: usize = crate::conditioning::VERTEX_FEATURES - 1;

/// A deletion model on backend `B`.
#[derive(Debug)]
pub struct DeletionModel<B: Backend> {
    be: Arc<B>,
    cfg: Config,
    sketch: SketchEncoder<B>,
    decoder: Decoder<B>,
    fc1: Linear<B>,
    fc2: Linear<B>,
}

impl<B: Backend> DeletionModel<B> {
    /// Loads `config.json` and `model.safetensors` from `dir`.
    pub fn load(dir: &Path, be: Arc<B>) -> Result<Self, LoadError> {
        let (cfg, weights) = open_dir(dir, ModelType::Deletion)?;
        let root = weights.root();
        let b = &*be;
        let d = cfg.d_model;
        let head = root.pp("del_head");
        let model = Self {
            sketch: SketchEncoder::load(b, &root.pp("sketch"), &cfg)?,
            decoder: Decoder::load(b, &root, &cfg)?,
            fc1: Linear::load(b, &head.pp("fc1"), d, 3 * d, true)?,
            fc2: Linear::load(b, &head.pp("fc2"), 1, d, true)?,
            cfg,
            be,
        };
        weights.finish()?;
        Ok(model)
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Deletion logits, one per vertex occurrence of `body` (coordinate and `&` tokens, as
    /// `tokenize` writes them) in sequence order.
    ///
    /// `view` is the sketch's camera view: required ([`DecodeError::MissingView`]) when the
    /// model is camera-conditioned. `counts` are the vertex features of MODEL_SPEC.md
    /// section 2.3, one row per token of `body` (`meshpad_sketch::vertex_features`):
    /// required ([`DecodeError::MissingVertexCounts`]) when the model has vertex features;
    /// when given, they must have `body.len()` rows ([`DecodeError::VertexCountsLength`])
    /// with every count at most `2r + 1` ([`DecodeError::VertexCountRange`]).
    ///
    /// A body longer than the context is scored in windows of it (see `predict_windows`), up to
    /// [`MAX_DELETION_WINDOWS`] of them; a longer one is [`DecodeError::SequenceTooLong`].
    pub fn predict_logits(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        body: &[u16],
        counts: Option<&[VertexCounts]>,
    ) -> Result<Vec<f32>, DecodeError> {
        SketchEncoder::<B>::check_sketch(&self.cfg, sketch)?;
        SketchEncoder::<B>::check_view(&self.cfg, view)?;
        let starts = vertex_occurrences(body)?;
        match counts {
            Some(c) => check_vertex_counts(c, body.len())?,
            None if self.decoder.has_vertex_features() => {
                return Err(DecodeError::MissingVertexCounts)
            }
            None => {}
        }
        if body.len() + 2 > self.cfg.max_seq_len {
            let max = MAX_DELETION_WINDOWS * self.cfg.max_seq_len.saturating_sub(2);
            if body.len() > max {
                return Err(DecodeError::SequenceTooLong {
                    tokens: body.len() + 2,
                    max: max + 2,
                });
            }
            return self.predict_windows(sketch, view, body, counts, &starts);
        }
        self.predict_window(sketch, view, body, counts, &starts)
    }

    /// [`Self::predict_logits`] of a body longer than the context, in windows that fit it.
    ///
    /// A generated mesh at the default face budget can be longer than the deletion model's
    /// context (the addition model's budget counts faces, not tokens). Each window is whole
    /// runs joined by `&` (a run is a strip of faces, so every face stays whole in one
    /// window); a run longer than a window is cut at vertices into pieces that overlap by two
    /// vertices, so every face (three consecutive vertices) is still whole in some piece, and
    /// each vertex occurrence takes its logit from the piece that holds it with the most
    /// context before it. A window sees only its own faces: the logits of a split mesh are
    /// not those of one pass with a longer context, which no shipped model has.
    fn predict_windows(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        body: &[u16],
        counts: Option<&[VertexCounts]>,
        starts: &[usize],
    ) -> Result<Vec<f32>, DecodeError> {
        let window = self.cfg.max_seq_len.saturating_sub(2);
        let mut out = Vec::with_capacity(starts.len());
        for pieces in windows(body, window) {
            let mut wbody = Vec::with_capacity(window);
            let mut wcounts = Vec::with_capacity(window);
            for (k, piece) in pieces.iter().enumerate() {
                if k > 0 {
                    wbody.push(SPLIT);
                    wcounts.push([0; VERTEX_FEATURES]);
                }
                wbody.extend_from_slice(&body[piece.tokens.clone()]);
                if let Some(c) = counts {
                    wcounts.extend_from_slice(&c[piece.tokens.clone()]);
                }
            }
            let wstarts = vertex_occurrences(&wbody)?;
            let logits =
                self.predict_window(sketch, view, &wbody, counts.map(|_| &wcounts[..]), &wstarts)?;
            let mut next = logits.into_iter();
            for piece in &pieces {
                let vertices = piece.tokens.len() / 3;
                // The first `skip` vertices' logits come from the previous piece.
                out.extend(next.by_ref().take(vertices).skip(piece.skip));
            }
        }
        debug_assert_eq!(out.len(), starts.len());
        Ok(out)
    }

    /// One pass over a body that fits the context; `starts` are its vertex occurrences.
    fn predict_window(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        body: &[u16],
        counts: Option<&[VertexCounts]>,
        starts: &[usize],
    ) -> Result<Vec<f32>, DecodeError> {
        let cfg = &self.cfg;
        let t = body.len() + 2;
        if t > cfg.max_seq_len {
            return Err(DecodeError::SequenceTooLong {
                tokens: t,
                max: cfg.max_seq_len,
            });
        }
        let be = &*self.be;
        let (p, d) = (cfg.prefix_len(), cfg.d_model);
        let mut seq = Vec::with_capacity(t);
        seq.push(BOS);
        seq.extend_from_slice(body);
        seq.push(EOS);
        let mut ids = Vec::with_capacity(t);
        segment_ids(&seq, 0, 0, &mut ids);
        let rows = p + t;
        let prefix = self.sketch.forward(be, sketch, view)?;
        let mut x = be.tensor(rows, d)?;
        be.copy_rows(&prefix, 0, p, &mut x, 0)?;
        let mut emb = be.tensor(t, d)?;
        let mut flat = Vec::new();
        self.decoder.embed(be, &ids, &mut flat, &mut emb)?;
        if let Some(v) = counts.and_then(|c| self.decoder.vertex_rows(c)) {
            // Rows of S get their vertex features; bos and eos get zero.
            let mut rows_v = vec![0.0; t * d];
            rows_v[d..(t - 1) * d].copy_from_slice(&v);
            be.add(&mut emb, &be.tensor_from(t, d, &rows_v)?)?;
        }
        be.copy_rows(&emb, 0, t, &mut x, p)?;
        let mut h = be.tensor(rows, d)?;
        let mut scratch = Scratch::new(be, cfg, rows)?;
        let mut cache = be.kv_cache(self.decoder.layers(), cfg.n_heads, cfg.head_dim(), rows, 1)?;
        // Full bidirectional attention: every position is "prefix".
        let all = AttnSeq {
            slot: 0,
            row0: 0,
            rows,
            pos0: 0,
            prefix: rows,
        };
        self.decoder.forward(
            be,
            &mut scratch,
            &mut x,
            &mut h,
            cfg.ln_eps,
            &mut cache,
            &[all],
        )?;
        if starts.is_empty() {
            return Ok(Vec::new());
        }
        // Body index i is row p + 1 + i (after the prefix and bos).
        let rows_at: Vec<usize> = starts.iter().map(|&s| p + 1 + s).collect();
        let mut cat = be.tensor(starts.len(), 3 * d)?;
        be.gather_rows(&h, &rows_at, 3, &mut cat)?;
        let mut hid = be.tensor(starts.len(), d)?;
        be.linear(&cat, &self.fc1.w, self.fc1.b.as_ref(), Act::Gelu, &mut hid)?;
        let mut logit = be.tensor(starts.len(), 1)?;
        be.linear(
            &hid,
            &self.fc2.w,
            self.fc2.b.as_ref(),
            Act::Identity,
            &mut logit,
        )?;
        let mut out = vec![0.0; starts.len()];
        be.read(&logit, 0, &mut out)?;
        Ok(out)
    }

    /// `p_delete = sigmoid(logit)` per vertex occurrence of `body` (arguments as
    /// [`Self::predict_logits`]).
    pub fn predict(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        body: &[u16],
        counts: Option<&[VertexCounts]>,
    ) -> Result<Vec<f32>, DecodeError> {
        Ok(self
            .predict_logits(sketch, view, body, counts)?
            .into_iter()
            .map(|l| 1.0 / (1.0 + (-l).exp()))
            .collect())
    }

    /// Runs [`Self::predict`] on `tokens = tokenize(mesh)` (with `counts` aligned with
    /// `tokens.tokens`) and applies [`deletion_mask`] with `rule` (`None`: eq. 1 at the
    /// config's threshold).
    pub fn faces_to_delete(
        &self,
        sketch: &[f32],
        view: Option<ViewAngles>,
        mesh: &QuantizedMesh,
        tokens: &Tokens,
        counts: Option<&[VertexCounts]>,
        rule: Option<DeletionRule>,
    ) -> Result<DeletionMask, DecodeError> {
        let probs = self.predict(sketch, view, &tokens.tokens, counts)?;
        let rule = rule.unwrap_or(DeletionRule::Vertex {
            threshold: self.cfg.delete_threshold,
        });
        deletion_mask(mesh, tokens, &probs, counts, &rule)
    }
}

/// Per-vertex deletion probabilities and the faces to remove.
#[derive(Debug, Clone, PartialEq)]
pub struct DeletionMask {
    /// Mean probability over each mesh vertex's occurrences (0 for a vertex that never occurs).
    pub vertex_prob: Vec<f32>,
    /// Whether each vertex is hidden in the sketch's view (the vertex features' hidden flag;
    /// all false without features).
    pub vertex_hidden: Vec<bool>,
    /// Whether each vertex is deleted, as [`Decision::vertex_deleted`] says for the rule.
    pub vertex_deleted: Vec<bool>,
    /// Whether each face of the mesh is deleted, by the rule.
    pub face_deleted: Vec<bool>,
}

/// Aggregates per-occurrence probabilities (`probs`, in sequence order) per vertex of `mesh`
/// through `tokens.vertex_of_token`, reads each vertex's hidden flag from `counts` (aligned with
/// `tokens.tokens`, when given) and decides by `rule`.
pub fn deletion_mask(
    mesh: &QuantizedMesh,
    tokens: &Tokens,
    probs: &[f32],
    counts: Option<&[VertexCounts]>,
    rule: &DeletionRule,
) -> Result<DeletionMask, DecodeError> {
    let starts = vertex_occurrences(&tokens.tokens)?;
    if starts.len() != probs.len() || tokens.vertex_of_token.len() != tokens.tokens.len() {
        return Err(DecodeError::MalformedSequence(
            "probabilities, tokens and vertex map differ in length",
        ));
    }
    if let Some(c) = counts {
        check_vertex_counts(c, tokens.tokens.len())?;
    }
    let n = mesh.vertices().len();
    let mut sum = vec![0.0f64; n];
    let mut count = vec![0u32; n];
    let mut vertex_hidden = vec![false; n];
    for (&s, &p) in starts.iter().zip(probs) {
        let v = tokens.vertex_of_token[s]
            .map(|v| v as usize)
            .filter(|&v| v < n)
            .ok_or(DecodeError::MalformedSequence(
                "a vertex occurrence maps to no mesh vertex",
            ))?;
        sum[v] += f64::from(p);
        count[v] += 1;
        if let Some(c) = counts {
            vertex_hidden[v] |= c[s][HIDDEN_FEATURE] > 0;
        }
    }
    let vertex_prob: Vec<f32> = sum
        .iter()
        .zip(&count)
        .map(|(&s, &c)| {
            if c == 0 {
                0.0
            } else {
                (s / f64::from(c)) as f32
            }
        })
        .collect();
    let Decision {
        vertex_deleted,
        face_deleted,
    } = rule.decide(mesh, &vertex_prob, &vertex_hidden);
    Ok(DeletionMask {
        vertex_prob,
        vertex_hidden,
        vertex_deleted,
        face_deleted,
    })
}

/// Most context-sized windows one deletion runs in ([`DeletionModel::predict_logits`]): about
/// 32k tokens at a 2048-token context, some 8,000 faces, well past the addition model's face
/// budget; a longer mesh is refused as too long rather than held for minutes of windows.
pub const MAX_DELETION_WINDOWS: usize = 16;

/// A run's tokens (or a piece of a long run) in a deletion window; its first `skip` vertices'
/// logits are taken from the piece before it.
#[derive(Debug, Clone, PartialEq)]
struct Piece {
    tokens: std::ops::Range<usize>,
    skip: usize,
}

/// Vertices two consecutive pieces of one run share, so every face of the run is whole in one.
const PIECE_OVERLAP: usize = 2;

/// Splits a validated body (runs of whole vertices joined by `&`) into windows of at most
/// `window` tokens, each a list of pieces to join by `&`; pieces cover every vertex
/// occurrence once (past their `skip`), in body order.
fn windows(body: &[u16], window: usize) -> Vec<Vec<Piece>> {
    // A piece needs a face (three vertices), and a cut must advance past the overlap.
    let cap = (window / 3).max(PIECE_OVERLAP + 1);
    let mut pieces = Vec::new();
    let mut start = 0;
    for end in body
        .iter()
        .enumerate()
        .filter(|&(_, &t)| t == SPLIT)
        .map(|(i, _)| i)
        .chain(std::iter::once(body.len()))
    {
        let vertices = (end - start) / 3;
        let mut first = 0;
        loop {
            let last = (first + cap).min(vertices);
            pieces.push(Piece {
                tokens: start + 3 * first..start + 3 * last,
                skip: if first == 0 { 0 } else { PIECE_OVERLAP },
            });
            if last == vertices {
                break;
            }
            first = last - PIECE_OVERLAP;
        }
        start = end + 1;
    }
    let mut out: Vec<Vec<Piece>> = Vec::new();
    let mut len = 0;
    for piece in pieces {
        let add = piece.tokens.len();
        match out.last_mut() {
            Some(w) if len + 1 + add <= window => {
                w.push(piece);
                len += 1 + add;
            }
            _ => {
                out.push(vec![piece]);
                len = add;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_mesh::tokenizer::tokenize;

    #[test]
    fn mask_averages_occurrences_and_removes_touching_faces() {
        let mesh = QuantizedMesh::from_grid(
            vec![
                [0, 0, 0],
                [10, 0, 0],
                [0, 10, 0],
                [10, 10, 0],
                [50, 50, 50],
                [60, 50, 50],
                [50, 60, 50],
            ],
            vec![[0, 1, 2], [1, 3, 2], [4, 5, 6]],
        )
        .unwrap();
        let tokens = tokenize(&mesh);
        let n_occ = vertex_occurrences(&tokens.tokens).unwrap().len();
        // Only the occurrence(s) of the first vertex of the second run are "deleted".
        let starts = vertex_occurrences(&tokens.tokens).unwrap();
        let target = tokens.vertex_of_token[starts[4]].unwrap() as usize;
        let probs: Vec<f32> = starts
            .iter()
            .map(|&s| {
                if tokens.vertex_of_token[s] == Some(target as u32) {
                    0.9
                } else {
                    0.1
                }
            })
            .collect();
        assert_eq!(probs.len(), n_occ);
        let eq1 = DeletionRule::Vertex { threshold: 0.5 };
        let m = deletion_mask(&mesh, &tokens, &probs, None, &eq1).unwrap();
        assert!(m.vertex_deleted[target]);
        assert_eq!(m.vertex_deleted.iter().filter(|&&d| d).count(), 1);
        for (f, &del) in mesh.faces().iter().zip(&m.face_deleted) {
            assert_eq!(del, f.contains(&(target as u32)));
        }
        assert!(deletion_mask(&mesh, &tokens, &probs[1..], None, &eq1).is_err());
        assert!(m.vertex_hidden.iter().all(|&h| !h));
    }
}
