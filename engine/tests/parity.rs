//! Parity of the CPU backend (every ISA of this CPU) with the PyTorch reference on the
//! committed fixtures of `tests/data/parity/` (MODEL_SPEC.md section 6): head logits,
//! speculator logits and deletion logits within 1e-4 max abs error, and the KV-cache decode
//! path equal to the full forward pass, all with the f32 KV cache (`KvPrecision::F32`). The
//! default f16 cache and the i8 cache are held to looser bounds measured below (`F16_TOL`,
//! `I8_TOL`). Schema version 2: both fixtures carry the sketch's view, the deletion fixture
//! the vertex features. The fixture models' weights are f32, so the bf16-input GEMMs of
//! `Isa::Avx512Bf16` (bf16 weights only) are not exercised here, nor is the bf16 KV cache
//! (heads of 24 here; it needs multiples of 32): `generation_parity.rs` holds both to the
//! reference on the shipped bf16 model.

use std::sync::Arc;

use meshpad_engine::backend::cpu::Isa;
use meshpad_engine::backend::cpu::KvPrecision;
use meshpad_engine::{AdditionModel, CpuBackend, DeletionModel, ViewAngles};
use safetensors::SafeTensors;

mod fixture;
use fixture::{counts, dir, f32s, fixture, max_err, tokens, view};

const TOL: f32 = 1e-4;

/// Rounding the cached keys and values to f16 (2^-11 relative) moves the fixture's logits by
/// about 3e-4 at most; this bound leaves a 3x margin and stays far below the 1e-2 that the
/// view test shows any real input change to cause.
const F16_TOL: f32 = 1e-3;

/// Keys and values in 8 bits (half a step of 1/127 of each vector's largest magnitude) move
/// the fixture's logits by about 9.6e-3 at most (deletion 2.2e-3); three times that.
const I8_TOL: f32 = 3e-2;

fn backends_with(kv: KvPrecision) -> Vec<Arc<CpuBackend>> {
    Isa::available()
        .into_iter()
        .map(|isa| Arc::new(CpuBackend::with_isa(isa, 2).with_kv_precision(kv)))
        .collect()
}

fn backends() -> Vec<Arc<CpuBackend>> {
    backends_with(KvPrecision::F32)
}

#[test]
fn addition_logits_speculator_and_kv_cache_match_the_reference() {
    let bytes = fixture("addition");
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let sketch = f32s(&st, "sketch");
    let view = Some(view(&st));
    let kept = tokens(&st, "kept");
    let gen = tokens(&st, "gen");
    let want = f32s(&st, "logits");
    let spec_pos = tokens(&st, "spec_pos");
    let spec_x = tokens(&st, "spec_x");
    let spec_y = tokens(&st, "spec_y");
    let want_y = f32s(&st, "spec_logits_y");
    let want_z = f32s(&st, "spec_logits_z");
    for be in backends() {
        let name = meshpad_engine::Backend::name(&*be);
        let model = AdditionModel::load(&dir("addition"), be).expect("fixture model loads");
        let d = model.config().d_model;
        assert_eq!(
            model.config().view_features,
            8,
            "the fixture is camera-conditioned"
        );
        let full = model
            .forward_full(&sketch, view, &kept, &gen)
            .expect("forward");
        let e = max_err(&full.logits, &want);
        assert!(e < TOL, "{name}: head logits max abs error {e}");
        // The fixture exercises the view path: another view moves the logits far more.
        let mirrored = view.map(|v| ViewAngles {
            azimuth_deg: -v.azimuth_deg,
            ..v
        });
        let other = model
            .forward_full(&sketch, mirrored, &kept, &gen)
            .expect("forward");
        let moved = max_err(&other.logits, &want);
        assert!(
            moved > 100.0 * TOL,
            "{name}: the view moves logits by {moved}"
        );

        let mut s0 = Vec::new();
        for &p in &spec_pos {
            let p = usize::from(p);
            s0.extend_from_slice(&full.hidden[p * d..(p + 1) * d]);
        }
        let (ly, lz) = model
            .speculator_logits(&s0, &spec_x, &spec_y)
            .expect("speculator");
        let (ey, ez) = (max_err(&ly, &want_y), max_err(&lz, &want_z));
        assert!(
            ey < TOL && ez < TOL,
            "{name}: speculator max abs errors {ey}, {ez}"
        );

        for rows in [1, 3] {
            let inc = model
                .forward_incremental(&sketch, view, &kept, &gen, rows)
                .expect("incremental");
            let e = max_err(&inc, &full.logits);
            assert!(
                e < TOL,
                "{name}: KV-cache decode ({rows} rows/step) differs from full forward by {e}"
            );
        }
    }
}

#[test]
fn deletion_logits_match_the_reference() {
    let bytes = fixture("deletion");
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let sketch = f32s(&st, "sketch");
    let view = Some(view(&st));
    let seq = tokens(&st, "tokens");
    let counts = counts(&st);
    let want = f32s(&st, "vertex_logits");
    assert!(
        seq.len() >= 2 && seq[0] == 0 && seq[seq.len() - 1] == 1,
        "tokens are bos .. eos"
    );
    let body = &seq[1..seq.len() - 1];
    assert_eq!(counts.len(), body.len(), "counts are aligned with S");
    for be in backends() {
        let name = meshpad_engine::Backend::name(&*be);
        let model = DeletionModel::load(&dir("deletion"), be).expect("fixture model loads");
        let cfg = model.config();
        assert_eq!((cfg.view_features, cfg.vertex_features), (8, 9));
        let got = model
            .predict_logits(&sketch, view, body, Some(&counts))
            .expect("predict");
        let e = max_err(&got, &want);
        assert!(e < TOL, "{name}: deletion logits max abs error {e}");
        // Both conditioning inputs reach the logits by far more than the tolerance.
        let zeros = vec![[0u8; 9]; body.len()];
        let no_counts = model
            .predict_logits(&sketch, view, body, Some(&zeros))
            .expect("predict");
        let mirrored = view.map(|v| ViewAngles {
            azimuth_deg: -v.azimuth_deg,
            ..v
        });
        let other_view = model
            .predict_logits(&sketch, mirrored, body, Some(&counts))
            .expect("predict");
        let (mc, mv) = (max_err(&no_counts, &want), max_err(&other_view, &want));
        assert!(
            mc > 100.0 * TOL && mv > 100.0 * TOL,
            "{name}: counts move logits by {mc}, the view by {mv}"
        );
        let probs = model
            .predict(&sketch, view, body, Some(&counts))
            .expect("predict");
        assert!(probs.iter().all(|p| (0.0..=1.0).contains(p)));
    }
}

#[test]
fn the_default_f16_kv_cache_stays_within_its_bound_of_the_reference() {
    kv_cache_stays_within(KvPrecision::F16, F16_TOL);
}

#[test]
fn the_i8_kv_cache_stays_within_its_bound_of_the_reference() {
    kv_cache_stays_within(KvPrecision::I8, I8_TOL);
}

/// Head logits (full pass and decode path) and deletion logits with the cache of `kv`, on
/// every ISA, within `tol` of the fixtures, and not all unchanged.
fn kv_cache_stays_within(kv: KvPrecision, tol: f32) {
    let bytes = fixture("addition");
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let sketch = f32s(&st, "sketch");
    let v = Some(view(&st));
    let (kept, gen) = (tokens(&st, "kept"), tokens(&st, "gen"));
    let want = f32s(&st, "logits");
    let dbytes = fixture("deletion");
    let dst = SafeTensors::deserialize(&dbytes).expect("fixture is safetensors");
    let dseq = tokens(&dst, "tokens");
    let dcounts = counts(&dst);
    let dwant = f32s(&dst, "vertex_logits");
    let dview = Some(view(&dst));
    let dsketch = f32s(&dst, "sketch");
    for be in backends_with(kv) {
        let name = meshpad_engine::Backend::name(&*be);
        let model =
            AdditionModel::load(&dir("addition"), Arc::clone(&be)).expect("fixture model loads");
        let full = model
            .forward_full(&sketch, v, &kept, &gen)
            .expect("forward");
        let e_full = max_err(&full.logits, &want);
        let inc = model
            .forward_incremental(&sketch, v, &kept, &gen, 3)
            .expect("incremental");
        let e_inc = max_err(&inc, &want);
        let del = DeletionModel::load(&dir("deletion"), be).expect("fixture model loads");
        let got = del
            .predict_logits(&dsketch, dview, &dseq[1..dseq.len() - 1], Some(&dcounts))
            .expect("predict");
        let e_del = max_err(&got, &dwant);
        eprintln!(
            "{name}: {kv} KV max abs errors: full {e_full}, decode {e_inc}, deletion {e_del}"
        );
        assert!(
            e_full < tol && e_inc < tol && e_del < tol,
            "{name}: {kv} KV errors {e_full}, {e_inc}, {e_del} exceed {tol}"
        );
        // The rounding is not a no-op: some logit moves (else this test would check nothing).
        assert!(
            e_full > 0.0 || e_inc > 0.0,
            "{name}: {kv} rounding left every logit unchanged"
        );
    }
}
