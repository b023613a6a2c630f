//! Randomly initialised model directories (seeded), for benchmarks and tests while no trained
//! model is shipped. The tensor list is MODEL_SPEC.md section 5's table; the loader checks it
//! like any other file. [`Config::default_raw`](crate::config::Config::default_raw) gives
//! schema version 2 configs (camera-conditioned; deletion with vertex features), which is what
//! these directories then hold.

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use safetensors::{Dtype, View};

use crate::config::{ModelType, RawConfig};
use crate::error::LoadError;
use crate::weights::WeightDtype;

/// Every tensor name and shape the spec gives for `cfg`, in spec order.
pub fn tensor_shapes(cfg: &RawConfig) -> Vec<(String, Vec<usize>)> {
    let (d, f, v) = (cfg.d_model, cfg.d_ff, cfg.vocab_size);
    let n = cfg.image_size / cfg.patch_size.max(1);
    let pp = cfg.sketch_channels * cfg.patch_size * cfg.patch_size;
    let mut t: Vec<(String, Vec<usize>)> = Vec::new();
    let block = |t: &mut Vec<(String, Vec<usize>)>, p: &str| {
        for ln in ["ln1", "ln2"] {
            t.push((format!("{p}.{ln}.weight"), vec![d]));
            t.push((format!("{p}.{ln}.bias"), vec![d]));
        }
        for l in ["q", "k", "v", "o"] {
            t.push((format!("{p}.attn.{l}.weight"), vec![d, d]));
            t.push((format!("{p}.attn.{l}.bias"), vec![d]));
        }
        t.push((format!("{p}.mlp.fc1.weight"), vec![f, d]));
        t.push((format!("{p}.mlp.fc1.bias"), vec![f]));
        t.push((format!("{p}.mlp.fc2.weight"), vec![d, f]));
        t.push((format!("{p}.mlp.fc2.bias"), vec![d]));
    };
    t.push(("sketch.patch.weight".into(), vec![d, pp]));
    t.push(("sketch.patch.bias".into(), vec![d]));
    t.push(("sketch.pos".into(), vec![n * n, d]));
    if cfg.view_features > 0 {
        t.push(("sketch.view.weight".into(), vec![d, cfg.view_features]));
        t.push(("sketch.view.bias".into(), vec![d]));
    }
    for i in 0..cfg.sketch_layers {
        block(&mut t, &format!("sketch.layers.{i}"));
    }
    t.push(("sketch.ln_f.weight".into(), vec![d]));
    t.push(("sketch.ln_f.bias".into(), vec![d]));
    t.push(("embed.token".into(), vec![v, d]));
    t.push(("embed.run".into(), vec![cfg.run_vocab, d]));
    t.push(("embed.segment".into(), vec![cfg.segment_vocab, d]));
    t.push(("embed.pos".into(), vec![cfg.max_seq_len, d]));
    if cfg.vertex_features > 0 {
        t.push(("embed.vertex.weight".into(), vec![d, cfg.vertex_features]));
    }
    for i in 0..cfg.layers {
        block(&mut t, &format!("layers.{i}"));
    }
    t.push(("ln_f.weight".into(), vec![d]));
    t.push(("ln_f.bias".into(), vec![d]));
    match cfg.model_type {
        ModelType::Addition => {
            t.push(("head.weight".into(), vec![v, d]));
            for j in 0..2 {
                t.push((format!("spec.proj.{j}.weight"), vec![d, d]));
                t.push((format!("spec.head.{j}.weight"), vec![v, d]));
                t.push((format!("spec.emb.{j}.weight"), vec![v, d]));
                t.push((format!("spec.ln.{j}.weight"), vec![d]));
                t.push((format!("spec.ln.{j}.bias"), vec![d]));
            }
        }
        ModelType::Deletion => {
            t.push(("del_head.fc1.weight".into(), vec![d, 3 * d]));
            t.push(("del_head.fc1.bias".into(), vec![d]));
            t.push(("del_head.fc2.weight".into(), vec![1, d]));
            t.push(("del_head.fc2.bias".into(), vec![1]));
        }
    }
    t
}

struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Writes `config.json` and a seeded random `model.safetensors` for `cfg` into `dir`
/// (created if needed). Weights and embeddings ~ uniform with std 0.02 (GPT-style), biases
/// small, LayerNorm weights 1 and biases 0.
pub fn write_random_model(
    dir: &Path,
    cfg: &RawConfig,
    seed: u64,
    dtype: WeightDtype,
) -> Result<(), LoadError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| LoadError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let config_path = dir.join("config.json");
    let json = serde_json::to_string_pretty(cfg)?;
    std::fs::write(&config_path, json).map_err(io(&config_path))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = 0.02f32 * 3f32.sqrt();
    let mut tensors = Vec::new();
    for (name, shape) in tensor_shapes(cfg) {
        let count: usize = shape.iter().product();
        let is_ln = name.contains(".ln") || name.starts_with("ln_f") || name.contains("ln_f.");
        let values: Vec<f32> = (0..count)
            .map(|_| {
                let u = (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
                if is_ln {
                    if name.ends_with(".weight") {
                        1.0
                    } else {
                        0.0
                    }
                } else if name.ends_with(".bias") {
                    0.1 * a * u
                } else {
                    a * u
                }
            })
            .collect();
        let (dt, bytes) = match dtype {
            WeightDtype::F32 => (
                Dtype::F32,
                values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
            WeightDtype::Bf16 => (
                Dtype::BF16,
                values
                    .iter()
                    .flat_map(|&v| half::bf16::from_f32(v).to_le_bytes())
                    .collect(),
            ),
            WeightDtype::F16 => (
                Dtype::F16,
                values
                    .iter()
                    .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                    .collect(),
            ),
        };
        tensors.push((
            name,
            Raw {
                dtype: dt,
                shape,
                bytes,
            },
        ));
    }
    let path = dir.join("model.safetensors");
    safetensors::serialize_to_file(tensors.iter().map(|(n, r)| (n.as_str(), r)), None, &path)
        .map_err(|e| LoadError::Safetensors(e.to_string()))?;
    Ok(())
}
