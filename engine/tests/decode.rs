//! Decoding behaviour on small random-init models: valid meshes, limits, seeded determinism
//! independent of batch composition, cancellation, and typed load errors.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use meshpad_engine::config::{Config, RawConfig};
use meshpad_engine::random::write_random_model;
use meshpad_engine::weights::WeightDtype;
use meshpad_engine::{
    decode_groups, generate, AdditionModel, AdditionRequest, CancelToken, CpuBackend, DecodeBatch,
    DecodeError, Decoded, DeletionModel, FinishReason, Group, LoadError, ModelType, SamplingParams,
    VertexCounts, ViewAngles,
};
use meshpad_mesh::tokenizer::{detokenize, SPLIT};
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

fn view(seed: u64) -> ViewAngles {
    ViewAngles {
        azimuth_deg: -90.0 + 20.0 * (seed % 10) as f32,
        elevation_deg: 10.0 + 5.0 * (seed % 7) as f32,
    }
}

fn request(seed: u64, spec: bool) -> AdditionRequest {
    let mut sketch = vec![0.0; 2 * 32 * 32];
    for i in 0..32 {
        let n = sketch.len();
        sketch[(seed as usize * 5 + i * 33) % n] = 1.0;
    }
    AdditionRequest {
        sketch,
        view: Some(view(seed)),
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
        constraint: None,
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
        let mut batch = DecodeBatch::new(Arc::clone(&model), 2).unwrap();
        let mut tokens: HashMap<u64, Vec<u16>> = HashMap::new();
        let others = [
            batch.add(&request(1, !spec)).unwrap(),
            batch.add(&request(2, spec)).unwrap(),
        ];
        let target = batch.add(&request(9, spec)).unwrap();
        let mut steps = 0;
        while !batch.is_empty() {
            for ev in batch.step().unwrap() {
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
fn the_view_conditions_generation_and_is_required() {
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    let model = addition(dir.path());
    let req = request(4, true);
    let gen = [0u16];
    let a = model
        .forward_full(&req.sketch, req.view, &[], &gen)
        .unwrap()
        .logits;
    let b = model
        .forward_full(&req.sketch, Some(view(5)), &[], &gen)
        .unwrap()
        .logits;
    assert_ne!(a, b, "the view does not reach the logits");
    let mut no_view = req.clone();
    no_view.view = None;
    assert_eq!(
        generate(&model, &no_view, &CancelToken::new(), |_| {}),
        Err(DecodeError::MissingView)
    );
    let mut batch = DecodeBatch::new(Arc::clone(&model), 2).unwrap();
    assert_eq!(batch.add(&no_view), Err(DecodeError::MissingView));
    assert!(batch.is_empty());
    assert_eq!(
        model.forward_full(&req.sketch, None, &[], &gen),
        Err(DecodeError::MissingView)
    );

    // A model without view features (view_features 0) ignores the view.
    let mut raw = small(ModelType::Addition);
    raw.view_features = 0;
    let dir = tempfile::tempdir().unwrap();
    write_random_model(dir.path(), &raw, 7, WeightDtype::F32).unwrap();
    let plain = addition(dir.path());
    let with = generate(&plain, &req, &CancelToken::new(), |_| {}).unwrap();
    let without = generate(&plain, &no_view, &CancelToken::new(), |_| {}).unwrap();
    assert_eq!(with, without);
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
    assert_eq!(model.config().vertex_features, 9);
    let body: Vec<u16> = (0..5u16)
        .flat_map(|i| [3 + i, 30 + i, 60 + 2 * i])
        .collect();
    let sketch = request(0, false).sketch;
    // The same features for the three tokens of a vertex, as meshpad_sketch::vertex_features
    // gives them.
    let counts: Vec<VertexCounts> = (0..body.len())
        .map(|t| {
            let v = (t / 3) as u8;
            [
                v % 4,
                (v + 1) % 4,
                v,
                7 - v,
                2 * v,
                13 - v,
                6 * v,
                31 - v,
                v % 2,
            ]
        })
        .collect();
    let p = model
        .predict(&sketch, Some(view(0)), &body, Some(&counts))
        .unwrap();
    assert_eq!(p.len(), 5);
    assert!(p.iter().all(|x| (0.0..=1.0).contains(x)));
    // Both inputs reach the logits.
    let other_view = model
        .predict(&sketch, Some(view(3)), &body, Some(&counts))
        .unwrap();
    assert_ne!(p, other_view);
    let zeros = vec![[0u8; 9]; body.len()];
    let no_strokes = model
        .predict(&sketch, Some(view(0)), &body, Some(&zeros))
        .unwrap();
    assert_ne!(p, no_strokes);
    // The hidden flag alone reaches the logits too.
    let mut flipped = counts.clone();
    for row in &mut flipped {
        row[8] ^= 1;
    }
    let other_hidden = model
        .predict(&sketch, Some(view(0)), &body, Some(&flipped))
        .unwrap();
    assert_ne!(p, other_hidden);
    // Missing or misaligned conditioning is a typed error, never a panic.
    assert_eq!(
        model.predict(&sketch, None, &body, Some(&counts)),
        Err(DecodeError::MissingView)
    );
    assert_eq!(
        model.predict(&sketch, Some(view(0)), &body, None),
        Err(DecodeError::MissingVertexCounts)
    );
    assert!(matches!(
        model.predict(&sketch, Some(view(0)), &body, Some(&counts[1..])),
        Err(DecodeError::VertexCountsLength {
            expected: 15,
            found: 14
        })
    ));
    // A value above its maximum, in a window count and in the hidden flag.
    for (position, feature, value, max) in [(4, 0, 4, 3), (2, 8, 2, 1)] {
        let mut big = counts.clone();
        big[position][feature] = value;
        assert_eq!(
            model.predict(&sketch, Some(view(0)), &body, Some(&big)),
            Err(DecodeError::VertexCountRange {
                position,
                feature,
                count: value,
                max
            })
        );
    }
    let nan = ViewAngles {
        azimuth_deg: f32::NAN,
        elevation_deg: 30.0,
    };
    assert_eq!(
        model.predict(&sketch, Some(nan), &body, Some(&counts)),
        Err(DecodeError::ViewNotFinite)
    );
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

#[test]
fn schema_2_tensors_are_checked_by_name() {
    let add = |dir: &Path| AdditionModel::load(dir, Arc::new(CpuBackend::new(1))).map(|_| ());
    let del = |dir: &Path| DeletionModel::load(dir, Arc::new(CpuBackend::new(1))).map(|_| ());
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| t.retain(|x| x.0 != "sketch.view.bias"));
    match add(dir.path()) {
        Err(LoadError::MissingTensor { name }) => assert_eq!(name, "sketch.view.bias"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        let x = t.iter_mut().find(|x| x.0 == "sketch.view.weight").unwrap();
        x.2 = vec![x.2[1], x.2[0]];
    });
    match add(dir.path()) {
        Err(LoadError::TensorShape { name, .. }) => assert_eq!(name, "sketch.view.weight"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Deletion, WeightDtype::F32);
    rewrite(dir.path(), |t| t.retain(|x| x.0 != "embed.vertex.weight"));
    match del(dir.path()) {
        Err(LoadError::MissingTensor { name }) => assert_eq!(name, "embed.vertex.weight"),
        other => panic!("{other:?}"),
    }
    let dir = model_dir(ModelType::Deletion, WeightDtype::F32);
    rewrite(dir.path(), |t| {
        let x = t.iter_mut().find(|x| x.0 == "embed.vertex.weight").unwrap();
        x.1 = safetensors::Dtype::I32;
    });
    match del(dir.path()) {
        Err(LoadError::TensorDtype { name, .. }) => assert_eq!(name, "embed.vertex.weight"),
        other => panic!("{other:?}"),
    }
    // A file with the tensors of features the config does not enable.
    let mut raw = small(ModelType::Deletion);
    raw.vertex_features = 0;
    let dir = tempfile::tempdir().unwrap();
    write_random_model(dir.path(), &small(ModelType::Deletion), 7, WeightDtype::F32).unwrap();
    std::fs::write(
        dir.path().join("config.json"),
        serde_json::to_string(&raw).unwrap(),
    )
    .unwrap();
    match del(dir.path()) {
        Err(LoadError::UnexpectedTensor { name }) => assert_eq!(name, "embed.vertex.weight"),
        other => panic!("{other:?}"),
    }
    // Version 1 config files are refused with the schema error.
    let mut v = serde_json::to_value(small(ModelType::Addition)).unwrap();
    v["schema_version"] = serde_json::json!(1);
    let obj = v.as_object_mut().unwrap();
    obj.remove("view_features");
    obj.remove("vertex_features");
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    std::fs::write(dir.path().join("config.json"), v.to_string()).unwrap();
    match add(dir.path()) {
        Err(LoadError::Config { field, .. }) => assert_eq!(field, "schema_version"),
        other => panic!("{other:?}"),
    }
}

/// A body longer than the context is scored in windows of whole runs, a run longer than a
/// window in overlapping pieces: one logit per vertex occurrence, each the one its window gives.
#[test]
fn deletion_beyond_the_context_runs_in_windows() {
    let dir = model_dir(ModelType::Deletion, WeightDtype::F16);
    let model = DeletionModel::load(dir.path(), Arc::new(CpuBackend::new(1))).unwrap();
    let max = model.config().max_seq_len;
    let sketch = request(0, false).sketch;
    let run = |n: usize, k: usize| -> Vec<u16> {
        (0..n)
            .flat_map(|j| {
                let j = (j + k) as u16;
                [3 + j % 100, 30 + j % 50, 60 + (7 * j) % 60]
            })
            .collect()
    };
    let counts = |body: &[u16]| -> Vec<VertexCounts> {
        (0..body.len())
            .map(|t| match body[t] {
                // Features follow the tokens, so a window's rows are the body's.
                SPLIT => [0; 9],
                x => [(x % 4) as u8, 1, 2, 3, 4, 5, 6, 7, 0],
            })
            .collect()
    };
    let predict = |body: &[u16]| {
        model
            .predict(&sketch, Some(view(0)), body, Some(&counts(body)))
            .unwrap()
    };
    let join = |runs: &[Vec<u16>]| -> Vec<u16> {
        let mut out = Vec::new();
        for (i, r) in runs.iter().enumerate() {
            if i > 0 {
                out.push(SPLIT);
            }
            out.extend_from_slice(r);
        }
        out
    };
    // Three runs of 40 vertices: 362 tokens, windows [a & b] and [c].
    let (a, b, c) = (run(40, 0), run(40, 40), run(40, 80));
    let body = join(&[a.clone(), b.clone(), c.clone()]);
    assert!(body.len() + 2 > max);
    let p = predict(&body);
    assert_eq!(p.len(), 120);
    assert_eq!(p[..80], predict(&join(&[a, b]))[..]);
    assert_eq!(p[80..], predict(&c)[..]);
    // One run of 100 vertices (300 tokens): pieces of at most (max - 2) / 3 vertices that
    // overlap by two.
    let long = run(100, 0);
    let p = predict(&long);
    assert_eq!(p.len(), 100);
    let cap = (max - 2) / 3;
    assert_eq!(p[..cap], predict(&long[..3 * cap])[..]);
    assert_eq!(p[cap..], predict(&long[3 * (cap - 2)..])[2..]);
}

#[test]
fn a_group_ends_once_enough_members_finished_and_the_rest_are_dropped() {
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    let model = addition(dir.path());
    // Group 0: six seeds of which three must finish; group 1: two that must both finish.
    let groups = [
        Group {
            members: 6,
            enough: 3,
        },
        Group::every(2),
    ];
    let seeds: Vec<u64> = (20..28).collect();
    let alone: Vec<Vec<u16>> = seeds
        .iter()
        .map(|&s| {
            generate(&model, &request(s, true), &CancelToken::new(), |_| {})
                .unwrap()
                .tokens
        })
        .collect();
    let (out, stats) = decode_groups(
        &model,
        &groups,
        |i| request(seeds[i], true),
        8,
        &CancelToken::new(),
        |_, _| {},
    );
    // A member's tokens do not depend on its group: the finished ones decoded what they
    // decode alone, the dropped ones a beginning of it.
    for (i, d) in out.iter().enumerate() {
        assert!(d.error.is_none());
        assert_eq!(d.finish.is_some(), !d.dropped, "member {i}");
        if d.dropped {
            assert!(alone[i].starts_with(&d.tokens), "member {i}");
        } else {
            assert_eq!(d.tokens, alone[i], "member {i}");
        }
    }
    let first = &out[..6];
    let finished: Vec<&Decoded> = first.iter().filter(|d| !d.dropped).collect();
    assert!(finished.len() >= 3, "{} finished", finished.len());
    assert!(out[6..].iter().all(|d| !d.dropped));
    // Never more than `enough` of group 0 live in one step.
    for step in 0..stats.steps {
        let live = first.iter().filter(|d| d.steps.contains(&step)).count();
        assert!(live <= 3, "{live} live at step {step}");
    }
    // The group ended at the step its third member finished: the started members it dropped
    // were live until then, and no member finished later.
    let end = finished.iter().map(|d| d.steps.end).max().unwrap();
    let mut ends: Vec<usize> = finished.iter().map(|d| d.steps.end).collect();
    ends.sort_unstable();
    assert_eq!(ends[2], end);
    for d in first.iter().filter(|d| d.dropped && !d.steps.is_empty()) {
        assert_eq!(d.steps.end, end);
    }
    // With every member needed, groups change nothing.
    let (all, _) = decode_groups(
        &model,
        &[Group::every(8)],
        |i| request(seeds[i], true),
        8,
        &CancelToken::new(),
        |_, _| {},
    );
    for (d, a) in all.iter().zip(&alone) {
        assert!(!d.dropped);
        assert_eq!(&d.tokens, a);
    }
}

#[test]
fn sequences_moved_between_parts_decode_the_same_tokens() {
    let dir = model_dir(ModelType::Addition, WeightDtype::F32);
    // Two threads: two parts, joined in turn.
    let model = addition(dir.path());
    for spec in [true, false] {
        // The sequences of part 1 (odd) end after one face, those of part 0 run on: the
        // batch evens the parts out by moving part 0's sequences over.
        let reqs: Vec<AdditionRequest> = (0..6u64)
            .map(|i| {
                let mut r = request(40 + i, spec);
                if i % 2 == 1 {
                    r.max_faces = 1;
                } else {
                    r.min_new_tokens = 90;
                }
                r
            })
            .collect();
        let alone: Vec<Vec<u16>> = reqs
            .iter()
            .map(|r| {
                generate(&model, r, &CancelToken::new(), |_| {})
                    .unwrap()
                    .tokens
            })
            .collect();
        let mut batch = DecodeBatch::new(Arc::clone(&model), 6).unwrap();
        let ids: Vec<u64> = reqs.iter().map(|r| batch.add(r).unwrap()).collect();
        let mut tokens: HashMap<u64, Vec<u16>> = HashMap::new();
        while !batch.is_empty() {
            for ev in batch.step().unwrap() {
                tokens
                    .entry(ev.id)
                    .or_default()
                    .extend_from_slice(ev.tokens());
            }
        }
        assert!(batch.moves() > 0, "speculator {spec}: nothing moved");
        for (i, id) in ids.iter().enumerate() {
            assert_eq!(tokens[id], alone[i], "speculator {spec}, sequence {i}");
        }
    }
}
