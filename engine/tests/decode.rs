//! Decoding behaviour on small random-init models: valid meshes, limits, seeded determinism
//! independent of batch composition, cancellation, and typed load errors.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use meshpad_engine::config::{Config, RawConfig};
use meshpad_engine::random::write_random_model;
use meshpad_engine::weights::WeightDtype;
use meshpad_engine::{
    generate, AdditionModel, AdditionRequest, CancelToken, CpuBackend, DecodeBatch, DecodeError,
    DeletionModel, FinishReason, LoadError, ModelType, SamplingParams,
};
use meshpad_mesh::tokenizer::detokenize;
use safetensors::SafeTensors;

fn small(kind: ModelType) -> RawConfig {
    let mut c = Config::default_raw(kind);
    c.image_size = 32;
    c.patch_size = 8;
    c.d_model = 64;
    c.n_heads = 2;
    c.d_ff = 128;
    c.sketch_layers = 1;
    c.layers = 2;
    c.max_seq_len = 256;
    c
}

fn model_dir(kind: ModelType, dtype: WeightDtype) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_random_model(dir.path(), &small(kind), 7, dtype).unwrap();
    dir
}

fn addition(dir: &Path) -> Arc<AdditionModel<CpuBackend>> {
    Arc::new(AdditionModel::load(dir, Arc::new(CpuBackend::new(2))).unwrap())
}

fn request(seed: u64, spec: bool) -> AdditionRequest {
    let mut sketch = vec![0.0; 2 * 32 * 32];
    for i in 0..32 {
        let n = sketch.len();
        sketch[(seed as usize * 5 + i * 33) % n] = 1.0;
    }
    AdditionRequest {
        sketch,
        kept: Vec::new(),
        sampling: SamplingParams {
            temperature: 1.0,
            top_k: 20,
            top_p: 0.95,
            seed,
        },
        use_speculator: spec,
        max_faces: 40,
        min_new_tokens: 0,
    }
}

#[test]
fn generations_decode_to_valid_meshes_within_limits() {
    let dir = model_dir(ModelType::Addition, WeightDtype::Bf16);
    let model = addition(dir.path());
    for spec in [true, false] {
        for seed in 0..4 {
            let mut req = request(seed, spec);
            req.max_faces = 3 + seed as usize * 5;
            req.min_new_tokens = 30;
            let out = generate(&model, &req, &CancelToken::new(), |_| {}).unwrap();
            let mesh = detokenize(&out.tokens).expect("generated tokens decode");
            assert!(out.faces <= req.max_faces && mesh.faces().len() <= out.faces);
            assert!(out.tokens.len() + 2 <= 256);
            assert!(matches!(
                out.finish,
                FinishReason::Eos | FinishReason::FaceLimit | FinishReason::MaxLength
            ));
        }
    }
}

#[test]
fn kept_mesh_prefix_is_accepted_and_bad_input_rejected() {
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    let model = addition(dir.path());
    let mut req = request(1, true);
    req.kept = (0..4u16)
        .flat_map(|i| [3 + i, 10 + 2 * i, 20 + i * i])
        .collect();
    let out = generate(&model, &req, &CancelToken::new(), |_| {}).unwrap();
    assert!(detokenize(&out.tokens).is_ok());
    let mut bad = req.clone();
    bad.kept.pop();
    assert!(matches!(
        generate(&model, &bad, &CancelToken::new(), |_| {}),
        Err(DecodeError::MalformedSequence(_))
    ));
    let mut bad = req.clone();
    bad.sketch.pop();
    assert!(matches!(
        generate(&model, &bad, &CancelToken::new(), |_| {}),
        Err(DecodeError::SketchSize { .. })
    ));
    let mut bad = req;
    bad.sampling.top_p = 2.0;
    assert!(matches!(
        generate(&model, &bad, &CancelToken::new(), |_| {}),
        Err(DecodeError::Sampling { .. })
    ));
}

#[test]
fn same_request_and_seed_give_the_same_tokens_in_any_batch() {
    let dir = model_dir(ModelType::Addition, WeightDtype::Bf16);
    let model = addition(dir.path());
    for spec in [true, false] {
        let alone = generate(&model, &request(9, spec), &CancelToken::new(), |_| {})
            .unwrap()
            .tokens;
        let mut batch = DecodeBatch::new(Arc::clone(&model), 2);
        let mut tokens: HashMap<u64, Vec<u16>> = HashMap::new();
        let others = [
            batch.add(&request(1, !spec)).unwrap(),
            batch.add(&request(2, spec)).unwrap(),
        ];
        let target = batch.add(&request(9, spec)).unwrap();
        let mut steps = 0;
        while !batch.is_empty() {
            for ev in batch.step() {
                tokens
                    .entry(ev.id)
                    .or_default()
                    .extend_from_slice(ev.tokens());
            }
            steps += 1;
            if steps == 5 {
                batch.remove(others[0]).unwrap();
                assert!(matches!(
                    batch.remove(others[0]),
                    Err(DecodeError::UnknownSequence(_))
                ));
            }
        }
        assert_eq!(tokens[&target], alone, "speculator {spec}");
    }
}

#[test]
fn cancellation_stops_between_steps() {
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    let model = addition(dir.path());
    let cancel = CancelToken::new();
    let mut steps = 0;
    let mut req = request(3, true);
    req.min_new_tokens = 200;
    let r = generate(&model, &req, &cancel, |_| {
        steps += 1;
        if steps == 3 {
            cancel.cancel();
        }
    });
    assert_eq!(r, Err(DecodeError::Cancelled));
    assert_eq!(steps, 3);
}

#[test]
fn deletion_scores_every_vertex_occurrence() {
    let dir = model_dir(ModelType::Deletion, WeightDtype::F16);
    let model = DeletionModel::load(dir.path(), Arc::new(CpuBackend::new(1))).unwrap();
    let body: Vec<u16> = (0..5u16)
        .flat_map(|i| [3 + i, 30 + i, 60 + 2 * i])
        .collect();
    let p = model.predict(&request(0, false).sketch, &body).unwrap();
    assert_eq!(p.len(), 5);
    assert!(p.iter().all(|x| (0.0..=1.0).contains(x)));
    assert!(
        AdditionModel::load(dir.path(), Arc::new(CpuBackend::new(1)))
            .is_err_and(|e| matches!(e, LoadError::WrongModelType { .. }))
    );
}

/// Rewrites `model.safetensors` of `dir` through `edit` (name -> (dtype, shape, bytes)).
fn rewrite(
    dir: &Path,
    edit: impl FnOnce(&mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>),
) {
    let path = dir.join("model.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut t: Vec<_> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
        .collect();
    edit(&mut t);
    let views: Vec<_> = t
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, None, &path).unwrap();
}

#[test]
fn weight_file_mismatches_are_typed_errors_naming_the_tensor() {
    let load = |dir: &Path| AdditionModel::load(dir, Arc::new(CpuBackend::new(1))).map(|_| ());
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        t.retain(|x| x.0 != "layers.1.attn.k.weight")
    });
    match load(dir.path()) {
        Err(LoadError::MissingTensor { name }) => assert_eq!(name, "layers.1.attn.k.weight"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        let extra = t.iter().find(|x| x.0 == "ln_f.bias").unwrap().clone();
        t.push(("ln_f.surprise".into(), extra.1, extra.2, extra.3));
    });
    match load(dir.path()) {
        Err(LoadError::UnexpectedTensor { name }) => assert_eq!(name, "ln_f.surprise"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        let x = t.iter_mut().find(|x| x.0 == "spec.head.1.weight").unwrap();
        x.2 = vec![x.2[1], x.2[0]];
    });
    match load(dir.path()) {
        Err(LoadError::TensorShape { name, .. }) => assert_eq!(name, "spec.head.1.weight"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        let x = t.iter_mut().find(|x| x.0 == "head.weight").unwrap();
        x.1 = safetensors::Dtype::I32;
    });
    match load(dir.path()) {
        Err(LoadError::TensorDtype { name, .. }) => assert_eq!(name, "head.weight"),
        other => panic!("{other:?}"),
    }
}
