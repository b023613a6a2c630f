//! Generation-level parity with the PyTorch reference on the SHIPPED addition model
//! (`models/addition`, BF16 weights): greedy decoding (temperature 0, grammar, face limit 40)
//! of six validation sketches, four from scratch and two edits with a kept mesh, with and
//! without the speculator, must give PyTorch's token sequences (`AdditionModel.generate` in
//! float32; the fixture is `tests/data/generation/fixture.safetensors`, written by
//! `python3 training/make_generation_fixture.py`).
//!
//! Greedy decoding may legitimately branch where two logits are within rounding of each
//! other. A sequence that differs from the reference therefore passes only if everything
//! before the first difference is equal and, at that token, the reference's top-1 minus top-2
//! allowed logit (stored in the fixture for every token) is below [`NEAR_TIE_F32_KV`]
//! ([`NEAR_TIE_F16_KV`] with the default f16 KV cache).
//!
//! The one ignored test prints sampled statistics for `training/one_token_check.py`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::{
    decode_all, AdditionModel, AdditionRequest, Backend, CancelToken, CpuBackend, FinishReason,
    SamplingParams, ViewAngles,
};
use safetensors::{Dtype, SafeTensors};

// The parity tests' fixture readers; this test uses two of them.
#[allow(dead_code)]
mod fixture;
use fixture::{f32s, tokens};

const BOS: u16 = 0;
const EOS: u16 = 1;

/// A divergence is accepted only where the reference's two best logits are closer than this:
/// ten times the bound `tests/parity.rs` holds the engine's logits to, 1e-4 with the f32 KV
/// cache and 1e-3 with the default f16 one. (The fixture's smallest gap is 2.6e-3; at the
/// commit that added this test no sequence diverged at all.)
const NEAR_TIE_F32_KV: f32 = 1e-3;
const NEAR_TIE_F16_KV: f32 = 1e-2;
/// With the activations of the bf16-weight GEMMs rounded to bf16 (`Isa::Avx512Bf16`, 2^-9
/// relative per input) the logits move by up to ~0.1 (measured by the test below, 0.04-0.10
/// per sequence), but the divergences from the reference come at the closest calls: 6e-3 and
/// 9e-3 on this fixture. A divergence is accepted below half the largest measured move.
const NEAR_TIE_BF16_INPUTS: f32 = 0.05;
/// Bound on the bf16-input path's head logits against the f32-input path: twice the
/// largest measured difference (0.0997, sample 3).
const BF16_INPUTS_LOGIT_TOL: f32 = 0.2;
/// The same bound with the bf16 KV cache too: about twice the largest measured difference
/// (0.086, sample 2).
const BF16_KV_LOGIT_TOL: f32 = 0.2;

fn shipped_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/addition")
}

fn fixture_bytes() -> Vec<u8> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/generation/fixture.safetensors");
    std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "generation fixture {} is missing ({e}); write it with \
             `python3 training/make_generation_fixture.py`",
            path.display()
        )
    })
}

fn u8_as_f32(st: &SafeTensors<'_>, name: &str) -> Vec<f32> {
    let t = st
        .tensor(name)
        .unwrap_or_else(|_| panic!("fixture lacks {name}"));
    assert_eq!(t.dtype(), Dtype::U8, "{name}");
    t.data().iter().map(|&b| f32::from(b)).collect()
}

fn view_of(st: &SafeTensors<'_>, name: &str) -> ViewAngles {
    let v = f32s(st, name);
    assert_eq!(v.len(), 2, "{name} is [azimuth, elevation]");
    ViewAngles {
        azimuth_deg: v[0],
        elevation_deg: v[1],
    }
}

fn meta(st_bytes: &[u8], key: &str) -> usize {
    let (_, m) = SafeTensors::read_metadata(st_bytes).expect("fixture header");
    m.metadata()
        .as_ref()
        .and_then(|m| m.get(key))
        .unwrap_or_else(|| panic!("fixture metadata lacks {key}"))
        .parse()
        .expect("a count")
}

/// One reference generation: its request and PyTorch's tokens (ending with eos) and gaps.
struct Case {
    name: String,
    request: AdditionRequest,
    want: Vec<u16>,
    gap: Vec<f32>,
}

fn cases() -> Vec<Case> {
    let bytes = fixture_bytes();
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let samples = meta(&bytes, "samples");
    let face_limit = meta(&bytes, "face_limit");
    let mut out = Vec::new();
    for i in 0..samples {
        for (mode, spec) in [("spec", true), ("token", false)] {
            let want = tokens(&st, &format!("gen_{mode}_{i}"));
            let gap = f32s(&st, &format!("gap_{mode}_{i}"));
            assert_eq!(want.len(), gap.len(), "gen/gap {mode} {i}");
            out.push(Case {
                name: format!("sample {i} {mode}"),
                request: AdditionRequest {
                    sketch: u8_as_f32(&st, &format!("sketch_{i}")),
                    view: Some(view_of(&st, &format!("view_{i}"))),
                    kept: tokens(&st, &format!("kept_{i}")),
                    sampling: SamplingParams::default(),
                    use_speculator: spec,
                    max_faces: face_limit,
                    min_new_tokens: 0,
                    constraint: None,
                },
                want,
                gap,
            });
        }
    }
    out
}

/// The engine's tokens as the reference writes them: the body, then eos where it chose one.
fn with_eos(tokens: &[u16], finish: Option<FinishReason>) -> Vec<u16> {
    let mut t = tokens.to_vec();
    if matches!(
        finish,
        Some(FinishReason::Eos | FinishReason::FaceLimit | FinishReason::MaxLength)
    ) {
        t.push(EOS);
    }
    t
}

/// Equal, or diverging only at a near-tie after an equal prefix. Returns the divergence point.
fn check(case: &Case, got: &[u16], near_tie: f32, what: &str) -> Option<usize> {
    let want = &case.want;
    let first = (0..want.len().max(got.len())).find(|&j| want.get(j) != got.get(j));
    if let Some(j) = first {
        let gap = case.gap.get(j).copied().unwrap_or(f32::INFINITY);
        assert!(
            gap < near_tie,
            "{what}, {}: token {j} is {:?}, the reference's {:?} (top-2 logit gap {gap}, \
             not a near-tie); engine {} tokens, reference {}",
            case.name,
            got.get(j),
            want.get(j),
            got.len(),
            want.len(),
        );
    }
    first
}

fn run_all(
    model: &Arc<AdditionModel<CpuBackend>>,
    cases: &[Case],
    max_batch: usize,
) -> Vec<Vec<u16>> {
    let (out, _) = decode_all(
        model,
        cases.len(),
        |i| cases[i].request.clone(),
        max_batch,
        &CancelToken::new(),
        |_, _| {},
    );
    out.into_iter()
        .zip(cases)
        .map(|(d, c)| {
            assert!(d.error.is_none(), "{}: {:?}", c.name, d.error);
            with_eos(&d.tokens, d.finish)
        })
        .collect()
}

fn assert_parity(be: Arc<CpuBackend>, near_tie: f32, what: &str) -> usize {
    let model = Arc::new(AdditionModel::load(&shipped_model_dir(), be).expect("shipped model"));
    let cases = cases();
    let mut diverged = 0;
    // One request at a time, then all of them in one batch (speculator and one-token
    // sequences stepping together).
    for (max_batch, how) in [(1, "alone"), (cases.len(), "batched")] {
        let got = run_all(&model, &cases, max_batch);
        for (c, g) in cases.iter().zip(&got) {
            if let Some(j) = check(c, g, near_tie, &format!("{what} {how}")) {
                eprintln!(
                    "{what} {how} {}: diverges at near-tie token {j} (gap {})",
                    c.name, c.gap[j]
                );
                diverged += 1;
            }
        }
    }
    diverged
}

#[test]
fn greedy_generation_matches_pytorch_with_and_without_the_speculator() {
    for isa in Isa::available() {
        let be = Arc::new(CpuBackend::with_isa(isa, 2).with_kv_precision(KvPrecision::F32));
        let name = be.name();
        let near_tie = if isa.rounds_activations() {
            NEAR_TIE_BF16_INPUTS
        } else {
            NEAR_TIE_F32_KV
        };
        let diverged = assert_parity(be, near_tie, &format!("{name} f32 kv"));
        eprintln!("{name} f32 kv: {diverged} near-tie divergences");
    }
}

/// The head logits of the bf16-input GEMMs (`Isa::Avx512Bf16`) against the f32-input path
/// of the same CPU, along every reference sequence of the fixture (teacher-forced, so the
/// comparison is position by position): within [`BF16_INPUTS_LOGIT_TOL`].
#[test]
fn bf16_input_logits_stay_within_their_bound_of_the_f32_path() {
    bf16_logits_within(KvPrecision::F32, BF16_INPUTS_LOGIT_TOL);
}

/// The same with the bf16 KV cache as well (bf16 dot products in attention).
#[test]
fn bf16_kv_cache_logits_stay_within_their_bound_of_the_f32_path() {
    bf16_logits_within(KvPrecision::Bf16, BF16_KV_LOGIT_TOL);
}

/// Greedy decoding with the bf16 KV cache gives PyTorch's tokens but at near-ties.
#[test]
fn greedy_generation_matches_pytorch_with_the_bf16_kv_cache() {
    let Some(isa) = Isa::available().into_iter().find(|i| i.has_bf16_dot()) else {
        eprintln!("this CPU has no bf16 dot products; nothing to check");
        return;
    };
    let be = Arc::new(CpuBackend::with_isa(isa, 2).with_kv_precision(KvPrecision::Bf16));
    let name = be.name();
    let diverged = assert_parity(be, NEAR_TIE_BF16_INPUTS, &name);
    eprintln!("{name}: {diverged} near-tie divergences");
}

fn bf16_logits_within(kv: KvPrecision, tol: f32) {
    let isas = Isa::available();
    let Some(&rounded) = isas.iter().find(|i| i.rounds_activations()) else {
        eprintln!("this CPU has no bf16-input path; nothing to compare");
        return;
    };
    let exact = *isas
        .iter()
        .find(|i| !i.rounds_activations())
        .expect("scalar is always available");
    let load = |isa: Isa, kv: KvPrecision| {
        let be = Arc::new(CpuBackend::with_isa(isa, 2).with_kv_precision(kv));
        AdditionModel::load(&shipped_model_dir(), be).expect("shipped model")
    };
    let (a, b) = (load(rounded, kv), load(exact, KvPrecision::F32));
    let mut worst = 0.0f32;
    for case in cases().iter().filter(|c| c.name.ends_with("spec")) {
        let r = &case.request;
        // bos, then the reference's tokens before its eos.
        let gen: Vec<u16> = std::iter::once(BOS)
            .chain(case.want[..case.want.len() - 1].iter().copied())
            .collect();
        let la = a
            .forward_full(&r.sketch, r.view, &r.kept, &gen)
            .expect("forward");
        let lb = b
            .forward_full(&r.sketch, r.view, &r.kept, &gen)
            .expect("forward");
        let e = la
            .logits
            .iter()
            .zip(&lb.logits)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        eprintln!("{}: max abs logit difference {e}", case.name);
        worst = worst.max(e);
    }
    assert!(
        worst < tol,
        "{} {kv} kv vs {}: max abs logit difference {worst}",
        rounded.name(),
        exact.name()
    );
}

#[test]
fn greedy_generation_matches_pytorch_with_the_default_f16_kv_cache() {
    let be = Arc::new(CpuBackend::new(2));
    let name = be.name();
    let diverged = assert_parity(be, NEAR_TIE_F16_KV, &format!("{name} default kv"));
    eprintln!("{name} default kv: {diverged} near-tie divergences");
}

/// Sampled statistics for `training/one_token_check.py`: reads the sketches and views of
/// `MESHPAD_STATS_INPUT` (`sketch_i` U8 `[2, S, S]`, `view_i` F32 `[2]`, metadata `samples`,
/// `seeds`), decodes each with the shipped sampling settings (temperature 0.8, top-k 8, top-p 1,
/// 768 faces) and seeds `0..seeds`, with and without the speculator, and prints one JSON line
/// per generation.
#[test]
#[ignore = "a measurement for training/one_token_check.py"]
fn sampled_statistics() {
    let path = std::env::var("MESHPAD_STATS_INPUT").expect("MESHPAD_STATS_INPUT");
    let bytes = std::fs::read(&path).expect("stats input");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let samples = meta(&bytes, "samples");
    let seeds = meta(&bytes, "seeds");
    let be = Arc::new(CpuBackend::new(2));
    let model = Arc::new(AdditionModel::load(&shipped_model_dir(), be).expect("shipped model"));
    for spec in [true, false] {
        let reqs: Vec<(usize, u64, AdditionRequest)> = (0..samples)
            .flat_map(|i| (0..seeds as u64).map(move |s| (i, s)))
            .map(|(i, seed)| {
                let req = AdditionRequest {
                    sketch: u8_as_f32(&st, &format!("sketch_{i}")),
                    view: Some(view_of(&st, &format!("view_{i}"))),
                    kept: Vec::new(),
                    sampling: SamplingParams {
                        temperature: 0.8,
                        top_k: 8,
                        top_p: 1.0,
                        seed,
                    },
                    use_speculator: spec,
                    max_faces: 768,
                    min_new_tokens: 0,
                    constraint: None,
                };
                (i, seed, req)
            })
            .collect();
        let (out, _) = decode_all(
            &model,
            reqs.len(),
            |k| reqs[k].2.clone(),
            8,
            &CancelToken::new(),
            |_, _| {},
        );
        for ((i, seed, _), d) in reqs.iter().zip(out) {
            println!(
                "{{\"engine\": true, \"sample\": {i}, \"seed\": {seed}, \"speculator\": {spec}, \
                 \"faces\": {}, \"tokens\": {}, \"finish\": \"{:?}\"}}",
                d.faces,
                d.tokens.len(),
                d.finish
            );
        }
    }
}
