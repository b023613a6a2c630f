//! `config.json` (MODEL_SPEC.md section 5): a serde mirror of the file, checked and resolved
//! into the plain [`Config`] the model code reads.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::conditioning::{VERTEX_FEATURES, VERTEX_FEATURE_WIDTHS, VIEW_FEATURES};
use crate::error::LoadError;
use crate::layout::{LAYOUT_VERSION, VOCAB_SIZE};

/// The schema version this engine reads (2: camera conditioning and deletion vertex
/// features, MODEL_SPEC.md sections 2.3-2.4; version 1 files are rejected).
pub const SCHEMA_VERSION: u32 = 2;

fn schema_error(found: u64) -> LoadError {
    LoadError::Config {
        field: "schema_version",
        reason: format!("is {found}, this engine reads {SCHEMA_VERSION}"),
    }
}

/// Which of the two networks a model directory holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelType {
    /// The causal addition decoder with its speculator.
    Addition,
    /// The bidirectional deletion scorer.
    Deletion,
}

/// `config.json` as written by the training code.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// Must be [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `"addition"` or `"deletion"`.
    pub model_type: ModelType,
    /// Must be the tokenizer's layout version, `amt-v1`.
    pub sequence_layout: String,
    /// Must be 132.
    pub vocab_size: usize,
    /// Must be 128.
    pub quant_bins: usize,
    /// Must be 10.
    pub run_vocab: usize,
    /// Must be 2.
    pub segment_vocab: usize,
    /// Sketch side in pixels.
    pub image_size: usize,
    /// Patch side in pixels; divides `image_size`.
    pub patch_size: usize,
    /// Must be 2 (keep and edit strokes).
    pub sketch_channels: usize,
    /// Model width.
    pub d_model: usize,
    /// Attention heads; divides `d_model`.
    pub n_heads: usize,
    /// MLP width.
    pub d_ff: usize,
    /// Sketch encoder blocks.
    pub sketch_layers: usize,
    /// Decoder blocks.
    pub layers: usize,
    /// Most tokens after the sketch prefix.
    pub max_seq_len: usize,
    /// LayerNorm epsilon.
    pub ln_eps: f64,
    /// View features added to the sketch prefix: 0 (none) or 8 (MODEL_SPEC.md section 2.4).
    pub view_features: usize,
    /// Vertex features added to the deletion token embeddings: 0 (none), 9, or 6 (the first
    /// six, window counts only; MODEL_SPEC.md section 2.3); 0 for an addition model.
    pub vertex_features: usize,
    /// Addition only: the speculator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speculator: Option<RawSpeculator>,
    /// Deletion only: vertex deletion threshold.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delete_threshold: Option<f64>,
}

/// The `speculator` object of `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSpeculator {
    /// Must be 2 (y and z).
    pub n_predict: usize,
    /// `alpha` of MODEL_SPEC.md section 3.
    pub emb_scale: f64,
}

/// A checked model configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Which network.
    pub model_type: ModelType,
    /// Vocabulary size (132).
    pub vocab: usize,
    /// Sketch side `S`.
    pub image_size: usize,
    /// Patch side `p`.
    pub patch_size: usize,
    /// Sketch channels (2).
    pub channels: usize,
    /// Model width `d`.
    pub d_model: usize,
    /// Heads `H`.
    pub n_heads: usize,
    /// MLP width `F`.
    pub d_ff: usize,
    /// Sketch encoder blocks.
    pub sketch_layers: usize,
    /// Decoder blocks.
    pub layers: usize,
    /// Most tokens after the prefix.
    pub max_seq_len: usize,
    /// LayerNorm epsilon.
    pub ln_eps: f32,
    /// View features of the sketch encoder (0 or 8): with 8 every request needs a view.
    pub view_features: usize,
    /// Vertex features of the deletion embeddings (0, 6 or 9): with 6 or 9 every deletion call
    /// needs the vertex features (a 6-feature model reads the first six of each row).
    pub vertex_features: usize,
    /// Speculator embedding scale `alpha` (addition only).
    pub spec_emb_scale: Option<f32>,
    /// Vertex deletion threshold (deletion only).
    pub delete_threshold: f32,
}

impl Config {
    /// Reads and checks `config.json`.
    pub fn from_file(path: &Path) -> Result<Self, LoadError> {
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_json(&text)
    }

    /// Parses and checks the text of `config.json`.
    ///
    /// The schema version is checked before the other fields, so a file of another version
    /// (which may lack this version's fields) is reported as such, not as a missing field.
    pub fn from_json(text: &str) -> Result<Self, LoadError> {
        let value: serde_json::Value = serde_json::from_str(text)?;
        if let Some(v) = value
            .get("schema_version")
            .and_then(serde_json::Value::as_u64)
        {
            if v != u64::from(SCHEMA_VERSION) {
                return Err(schema_error(v));
            }
        }
        let raw: RawConfig = serde_json::from_value(value)?;
        Self::from_raw(&raw)
    }

    /// Checks a parsed config against what this engine implements.
    pub fn from_raw(raw: &RawConfig) -> Result<Self, LoadError> {
        fn bad(field: &'static str, reason: impl Into<String>) -> LoadError {
            LoadError::Config {
                field,
                reason: reason.into(),
            }
        }
        fn exact(field: &'static str, found: usize, want: usize) -> Result<(), LoadError> {
            if found == want {
                Ok(())
            } else {
                Err(bad(field, format!("is {found}, this engine needs {want}")))
            }
        }
        if raw.schema_version != SCHEMA_VERSION {
            return Err(schema_error(u64::from(raw.schema_version)));
        }
        if raw.sequence_layout != LAYOUT_VERSION {
            return Err(bad(
                "sequence_layout",
                format!(
                    "is {:?}, the tokenizer writes {LAYOUT_VERSION:?}",
                    raw.sequence_layout
                ),
            ));
        }
        exact("vocab_size", raw.vocab_size, VOCAB_SIZE)?;
        exact("quant_bins", raw.quant_bins, 128)?;
        exact("run_vocab", raw.run_vocab, 10)?;
        exact("segment_vocab", raw.segment_vocab, 2)?;
        exact("sketch_channels", raw.sketch_channels, 2)?;
        let positive = [
            ("image_size", raw.image_size),
            ("patch_size", raw.patch_size),
            ("d_model", raw.d_model),
            ("n_heads", raw.n_heads),
            ("d_ff", raw.d_ff),
            ("layers", raw.layers),
            ("max_seq_len", raw.max_seq_len),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(bad(field, "must be positive"));
            }
        }
        // Sizes far beyond anything trainable here would only overflow buffer arithmetic.
        let bounded = [
            ("image_size", raw.image_size, 4096),
            ("d_model", raw.d_model, 16384),
            ("d_ff", raw.d_ff, 65536),
            ("layers", raw.layers, 256),
            ("sketch_layers", raw.sketch_layers, 256),
            ("max_seq_len", raw.max_seq_len, 1 << 16),
        ];
        for (field, v, max) in bounded {
            if v > max {
                return Err(bad(field, format!("is {v}, at most {max} is supported")));
            }
        }
        if !raw.image_size.is_multiple_of(raw.patch_size) {
            return Err(bad("patch_size", "must divide image_size"));
        }
        if !raw.d_model.is_multiple_of(raw.n_heads) {
            return Err(bad("n_heads", "must divide d_model"));
        }
        if raw.d_model / raw.n_heads > crate::backend::cpu::MAX_HEAD_DIM {
            return Err(bad(
                "n_heads",
                format!(
                    "head size d_model / n_heads must be at most {}",
                    crate::backend::cpu::MAX_HEAD_DIM
                ),
            ));
        }
        if !(raw.ln_eps.is_finite() && raw.ln_eps > 0.0) {
            return Err(bad("ln_eps", "must be a positive number"));
        }
        if raw.view_features != 0 && raw.view_features != VIEW_FEATURES {
            return Err(bad(
                "view_features",
                format!("is {}, must be 0 or {VIEW_FEATURES}", raw.view_features),
            ));
        }
        if raw.vertex_features != 0 && !VERTEX_FEATURE_WIDTHS.contains(&raw.vertex_features) {
            return Err(bad(
                "vertex_features",
                format!(
                    "is {}, must be 0 or one of {VERTEX_FEATURE_WIDTHS:?}",
                    raw.vertex_features
                ),
            ));
        }
        if raw.model_type == ModelType::Addition && raw.vertex_features != 0 {
            return Err(bad(
                "vertex_features",
                "is a deletion-model input, must be 0 for an addition model",
            ));
        }
        let (spec_emb_scale, delete_threshold) = match raw.model_type {
            ModelType::Addition => {
                let spec = raw
                    .speculator
                    .as_ref()
                    .ok_or_else(|| bad("speculator", "required for an addition model"))?;
                exact("speculator.n_predict", spec.n_predict, 2)?;
                if !spec.emb_scale.is_finite() {
                    return Err(bad("speculator.emb_scale", "must be finite"));
                }
                if raw.delete_threshold.is_some() {
                    return Err(bad("delete_threshold", "only for a deletion model"));
                }
                (Some(spec.emb_scale as f32), 0.5)
            }
            ModelType::Deletion => {
                if raw.speculator.is_some() {
                    return Err(bad("speculator", "only for an addition model"));
                }
                let t = raw.delete_threshold.unwrap_or(0.5);
                if !(0.0..=1.0).contains(&t) {
                    return Err(bad("delete_threshold", "must lie in [0, 1]"));
                }
                (None, t as f32)
            }
        };
        Ok(Self {
            model_type: raw.model_type,
            vocab: raw.vocab_size,
            image_size: raw.image_size,
            patch_size: raw.patch_size,
            channels: raw.sketch_channels,
            d_model: raw.d_model,
            n_heads: raw.n_heads,
            d_ff: raw.d_ff,
            sketch_layers: raw.sketch_layers,
            layers: raw.layers,
            max_seq_len: raw.max_seq_len,
            ln_eps: raw.ln_eps as f32,
            view_features: raw.view_features,
            vertex_features: raw.vertex_features,
            spec_emb_scale,
            delete_threshold,
        })
    }

    /// The default configuration of MODEL_SPEC.md section 5 for `model_type`: camera
    /// conditioned (`view_features` 8), and for deletion with vertex features (6).
    pub fn default_raw(model_type: ModelType) -> RawConfig {
        let n_predict = 2.0f64;
        let sw = 0.5f64.powf(0.5 / n_predict);
        let d = 256.0f64;
        let emb_scale = ((1.0 - sw * sw) * d / 2.0).sqrt() / sw;
        RawConfig {
            schema_version: SCHEMA_VERSION,
            model_type,
            sequence_layout: LAYOUT_VERSION.to_owned(),
            vocab_size: VOCAB_SIZE,
            quant_bins: 128,
            run_vocab: 10,
            segment_vocab: 2,
            image_size: 128,
            patch_size: 16,
            sketch_channels: 2,
            d_model: 256,
            n_heads: 8,
            d_ff: 1024,
            sketch_layers: 2,
            layers: 4,
            max_seq_len: 2048,
            ln_eps: 1e-5,
            view_features: VIEW_FEATURES,
            vertex_features: match model_type {
                ModelType::Addition => 0,
                ModelType::Deletion => VERTEX_FEATURES,
            },
            speculator: (model_type == ModelType::Addition).then_some(RawSpeculator {
                n_predict: 2,
                emb_scale,
            }),
            delete_threshold: (model_type == ModelType::Deletion).then_some(0.5),
        }
    }

    /// Sketch prefix length `P = (S / p)^2`.
    pub fn prefix_len(&self) -> usize {
        let n = self.image_size / self.patch_size;
        n * n
    }

    /// Per-head width `dh`.
    pub fn head_dim(&self) -> usize {
        self.d_model / self.n_heads
    }

    /// Values in one flattened patch, `channels * p * p`.
    pub fn patch_values(&self) -> usize {
        self.channels * self.patch_size * self.patch_size
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_round_trips_and_resolves() {
        let raw = Config::default_raw(ModelType::Addition);
        let json = serde_json::to_string(&raw).unwrap();
        let cfg = Config::from_json(&json).unwrap();
        assert_eq!(cfg.prefix_len(), 64);
        assert_eq!(cfg.head_dim(), 32);
        let alpha = cfg.spec_emb_scale.unwrap();
        assert!((alpha - 7.28).abs() < 0.01, "{alpha}");
    }

    #[test]
    fn rejects_wrong_layout_schema_and_vocab() {
        let mut raw = Config::default_raw(ModelType::Deletion);
        raw.sequence_layout = "amt-v0".into();
        assert!(matches!(
            Config::from_raw(&raw),
            Err(LoadError::Config {
                field: "sequence_layout",
                ..
            })
        ));
        let mut raw = Config::default_raw(ModelType::Deletion);
        raw.schema_version = 1;
        assert!(matches!(
            Config::from_raw(&raw),
            Err(LoadError::Config {
                field: "schema_version",
                ..
            })
        ));
        let mut raw = Config::default_raw(ModelType::Deletion);
        raw.vocab_size = 131;
        assert!(matches!(
            Config::from_raw(&raw),
            Err(LoadError::Config {
                field: "vocab_size",
                ..
            })
        ));
        let mut raw = Config::default_raw(ModelType::Addition);
        raw.n_heads = 7;
        assert!(Config::from_raw(&raw).is_err());
    }

    #[test]
    fn version_1_files_get_the_schema_error_not_a_missing_field() {
        let mut v = serde_json::to_value(Config::default_raw(ModelType::Addition)).unwrap();
        v["schema_version"] = serde_json::json!(1);
        let obj = v.as_object_mut().unwrap();
        obj.remove("view_features");
        obj.remove("vertex_features");
        assert!(matches!(
            Config::from_json(&v.to_string()),
            Err(LoadError::Config {
                field: "schema_version",
                ..
            })
        ));
        // A version 2 file must name both new fields.
        let mut v = serde_json::to_value(Config::default_raw(ModelType::Deletion)).unwrap();
        v.as_object_mut().unwrap().remove("vertex_features");
        assert!(matches!(
            Config::from_json(&v.to_string()),
            Err(LoadError::ConfigSyntax(_))
        ));
    }

    #[test]
    fn checks_view_and_vertex_features() {
        let cfg = Config::from_raw(&Config::default_raw(ModelType::Deletion)).unwrap();
        assert_eq!((cfg.view_features, cfg.vertex_features), (8, 9));
        let cfg = Config::from_raw(&Config::default_raw(ModelType::Addition)).unwrap();
        assert_eq!((cfg.view_features, cfg.vertex_features), (8, 0));
        let field = |raw: &RawConfig| match Config::from_raw(raw) {
            Err(LoadError::Config { field, .. }) => Some(field),
            _ => None,
        };
        let mut raw = Config::default_raw(ModelType::Addition);
        raw.view_features = 4;
        assert_eq!(field(&raw), Some("view_features"));
        raw.view_features = 0;
        assert_eq!(field(&raw), None);
        raw.vertex_features = 6;
        assert_eq!(field(&raw), Some("vertex_features"));
        let mut raw = Config::default_raw(ModelType::Deletion);
        raw.vertex_features = 7;
        assert_eq!(field(&raw), Some("vertex_features"));
        raw.vertex_features = 6;
        assert_eq!(field(&raw), None);
        raw.vertex_features = 0;
        raw.view_features = 0;
        assert_eq!(field(&raw), None);
    }

    #[test]
    fn rejects_unknown_fields() {
        let mut v = serde_json::to_value(Config::default_raw(ModelType::Addition)).unwrap();
        v["surprise"] = serde_json::json!(1);
        assert!(matches!(
            Config::from_json(&v.to_string()),
            Err(LoadError::ConfigSyntax(_))
        ));
    }
}
