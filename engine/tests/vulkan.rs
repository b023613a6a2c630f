//! The Vulkan backend against the CPU backend, kernel by kernel through the `Backend` trait
//! (normalised MSE `sum((a - b)^2) / sum(b^2)`: 1e-7 for GEMM-like and row kernels, 5e-4 for
//! attention), the parity fixtures on Vulkan, and a generation with the shipped addition model.
//!
//! Without a Vulkan device each test says why and passes, unless `MESHPAD_REQUIRE_VULKAN=1`.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::backend::vulkan::VulkanBackend;
use meshpad_engine::backend::{Act, AttnSeq, BackendError};
use meshpad_engine::weights::TensorData;
use meshpad_engine::{
    generate, AdditionModel, AdditionRequest, Backend, CancelToken, Constraint, CoordinateMask,
    CpuBackend, DeletionModel, FinishReason, SamplingParams, ViewAngles,
};
use meshpad_mesh::tokenizer::detokenize;
use safetensors::SafeTensors;

mod fixture;
use fixture::{counts, dir, f32s, fixture, max_err, tokens, view};

const NMSE_DENSE: f64 = 1e-7;
const NMSE_ATTN: f64 = 5e-4;

fn require() -> bool {
    std::env::var("MESHPAD_REQUIRE_VULKAN").is_ok_and(|v| v == "1")
}

/// The shared backend (pipelines are built once per process), or `None` with the reason
/// printed.
fn vk() -> Option<&'static VulkanBackend> {
    static BE: OnceLock<Result<VulkanBackend, BackendError>> = OnceLock::new();
    match BE.get_or_init(|| {
        let be = VulkanBackend::new();
        if let Ok(b) = &be {
            eprintln!("vulkan: {} ({:?})", b.name(), b.info());
        }
        be
    }) {
        Ok(b) => Some(b),
        Err(e) => {
            assert!(
                !require(),
                "MESHPAD_REQUIRE_VULKAN=1 but no Vulkan backend: {e}"
            );
            eprintln!("skipping: no Vulkan backend: {e}");
            None
        }
    }
}

/// The reference: the best ISA with f32 GEMM inputs (the bf16-input GEMMs of
/// `Isa::Avx512Bf16` keep a looser contract than the Vulkan kernels are held to).
fn cpu() -> CpuBackend {
    let isa = Isa::available()
        .into_iter()
        .find(|i| !i.rounds_activations())
        .expect("the portable code keeps f32 inputs");
    CpuBackend::with_isa(isa, 1).with_kv_precision(KvPrecision::F32)
}

fn rnd(seed: &mut u64, n: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|_| {
            *seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((*seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

fn nmse(got: &[f32], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len());
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (a, b) in got.iter().zip(want) {
        num += (f64::from(*a) - f64::from(*b)).powi(2);
        den += f64::from(*b).powi(2);
    }
    if den == 0.0 {
        num
    } else {
        num / den
    }
}

fn read_vk(be: &VulkanBackend, t: &<VulkanBackend as Backend>::Tensor, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; be.rows(t) * cols];
    be.read(t, 0, &mut out).unwrap();
    out
}

fn read_cpu(be: &CpuBackend, t: &<CpuBackend as Backend>::Tensor, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; be.rows(t) * cols];
    be.read(t, 0, &mut out).unwrap();
    out
}

fn check(what: &str, got: &[f32], want: &[f32], tol: f64) -> f64 {
    let e = nmse(got, want);
    assert!(e <= tol, "{what}: nmse {e:e} > {tol:e}");
    assert!(
        got.iter().all(|v| v.is_finite()),
        "{what}: non-finite output"
    );
    e
}

fn bf16(v: &[f32]) -> Vec<u16> {
    v.iter()
        .map(|&x| half::bf16::from_f32(x).to_bits())
        .collect()
}

#[test]
fn linear_matches_cpu_on_both_paths_with_bias_and_gelu() {
    let Some(be) = vk() else { return };
    let c = cpu();
    let mut seed = 1u64;
    let mut worst = 0.0f64;
    // (rows, in, out): rows <= 8 take the matrix-vector kernel, more the tiled one.
    let shapes = [
        (1, 17, 5),
        (3, 257, 515),
        (7, 64, 33),
        (8, 256, 1024),
        (33, 257, 515),
        (130, 17, 5),
        (130, 256, 257),
    ];
    for (i, &(m, k, n)) in shapes.iter().enumerate() {
        let x = rnd(&mut seed, m * k, 1.0);
        let w = rnd(&mut seed, n * k, 0.5);
        let b = rnd(&mut seed, n, 0.5);
        for dtype in 0..2 {
            let data = if dtype == 0 {
                TensorData::F32(w.clone())
            } else {
                TensorData::Bf16(bf16(&w))
            };
            let (wv, wc) = (
                be.matrix(n, k, &data).unwrap(),
                c.matrix(n, k, &data).unwrap(),
            );
            let (xv, xc) = (
                be.tensor_from(m, k, &x).unwrap(),
                c.tensor_from(m, k, &x).unwrap(),
            );
            let (bv, bc) = (
                be.tensor_from(1, n, &b).unwrap(),
                c.tensor_from(1, n, &b).unwrap(),
            );
            for variant in 0..2 {
                let with_bias = (i + variant) % 2 == 0;
                let act = if variant == 1 {
                    Act::Gelu
                } else {
                    Act::Identity
                };
                // Start with fewer rows than needed: linear grows its output.
                let mut ov = be.tensor(1, n).unwrap();
                let mut oc = c.tensor(1, n).unwrap();
                be.linear(&xv, &wv, with_bias.then_some(&bv), act, &mut ov)
                    .unwrap();
                c.linear(&xc, &wc, with_bias.then_some(&bc), act, &mut oc)
                    .unwrap();
                let what = format!("linear {m}x{k}->{n} dtype {dtype} bias {with_bias} {act:?}");
                worst = worst.max(check(
                    &what,
                    &read_vk(be, &ov, n),
                    &read_cpu(&c, &oc, n),
                    NMSE_DENSE,
                ));
            }
        }
    }
    eprintln!("linear: worst nmse {worst:e}");
}

#[test]
fn row_kernels_match_cpu() {
    let Some(be) = vk() else { return };
    let c = cpu();
    let mut seed = 2u64;
    let mut worst = 0.0f64;
    for &(rows, d) in &[(1usize, 256usize), (3, 17), (7, 257), (33, 64), (130, 256)] {
        let x = rnd(&mut seed, rows * d, 2.0);
        let delta = rnd(&mut seed, rows * d, 1.0);
        let w = rnd(&mut seed, d, 1.0);
        let b = rnd(&mut seed, d, 1.0);
        let table = rnd(&mut seed, 11 * d, 1.0);
        let ids: Vec<u32> = (0..rows as u32).map(|i| (i * 7 + 3) % 11).collect();
        let (wv, wc) = (
            be.tensor_from(1, d, &w).unwrap(),
            c.tensor_from(1, d, &w).unwrap(),
        );
        let (bv, bc) = (
            be.tensor_from(1, d, &b).unwrap(),
            c.tensor_from(1, d, &b).unwrap(),
        );
        let (tv, tc) = (
            be.tensor_from(11, d, &table).unwrap(),
            c.tensor_from(11, d, &table).unwrap(),
        );
        let mut xv = be.tensor_from(rows, d, &x).unwrap();
        let mut xc = c.tensor_from(rows, d, &x).unwrap();
        let (dv, dc) = (
            be.tensor_from(rows, d, &delta).unwrap(),
            c.tensor_from(rows, d, &delta).unwrap(),
        );
        let mut ov = be.tensor(rows, d).unwrap();
        let mut oc = c.tensor(rows, d).unwrap();

        be.layer_norm(&xv, &wv, &bv, 1e-5, &mut ov).unwrap();
        c.layer_norm(&xc, &wc, &bc, 1e-5, &mut oc).unwrap();
        worst = worst.max(check(
            &format!("layer_norm {rows}x{d}"),
            &read_vk(be, &ov, d),
            &read_cpu(&c, &oc, d),
            NMSE_DENSE,
        ));

        be.spec_mix(&xv, &tv, &ids, 1.7, &wv, &bv, 1e-5, &mut ov)
            .unwrap();
        c.spec_mix(&xc, &tc, &ids, 1.7, &wc, &bc, 1e-5, &mut oc)
            .unwrap();
        worst = worst.max(check(
            &format!("spec_mix {rows}x{d}"),
            &read_vk(be, &ov, d),
            &read_cpu(&c, &oc, d),
            NMSE_DENSE,
        ));

        be.add_layer_norm(&mut xv, &dv, &wv, &bv, 1e-5, &mut ov)
            .unwrap();
        c.add_layer_norm(&mut xc, &dc, &wc, &bc, 1e-5, &mut oc)
            .unwrap();
        worst = worst.max(check(
            &format!("add_layer_norm out {rows}x{d}"),
            &read_vk(be, &ov, d),
            &read_cpu(&c, &oc, d),
            NMSE_DENSE,
        ));
        worst = worst.max(check(
            &format!("add_layer_norm x {rows}x{d}"),
            &read_vk(be, &xv, d),
            &read_cpu(&c, &xc, d),
            NMSE_DENSE,
        ));

        be.add(&mut xv, &dv).unwrap();
        c.add(&mut xc, &dc).unwrap();
        worst = worst.max(check(
            &format!("add {rows}x{d}"),
            &read_vk(be, &xv, d),
            &read_cpu(&c, &xc, d),
            NMSE_DENSE,
        ));
    }
    eprintln!("row kernels: worst nmse {worst:e}");
}

#[test]
fn embed_gather_copy_and_growth_match_cpu() {
    let Some(be) = vk() else { return };
    let c = cpu();
    let mut seed = 3u64;
    for &(rows, d) in &[(1usize, 17usize), (7, 64), (130, 257)] {
        let sizes = [132usize, 10, 2];
        let tabs: Vec<Vec<f32>> = sizes.iter().map(|&n| rnd(&mut seed, n * d, 1.0)).collect();
        let tv: Vec<_> = tabs
            .iter()
            .zip(sizes)
            .map(|(t, n)| be.tensor_from(n, d, t).unwrap())
            .collect();
        let tc: Vec<_> = tabs
            .iter()
            .zip(sizes)
            .map(|(t, n)| c.tensor_from(n, d, t).unwrap())
            .collect();
        let ids: Vec<u32> = (0..rows)
            .flat_map(|r| {
                sizes
                    .iter()
                    .enumerate()
                    .map(move |(j, &n)| ((r * 31 + j * 5) % n) as u32)
            })
            .collect();
        let mut ev = be.tensor(rows, d).unwrap();
        let mut ec = c.tensor(rows, d).unwrap();
        be.embed(&tv.iter().collect::<Vec<_>>(), &ids, &mut ev)
            .unwrap();
        c.embed(&tc.iter().collect::<Vec<_>>(), &ids, &mut ec)
            .unwrap();
        let (gv, gc) = (read_vk(be, &ev, d), read_cpu(&c, &ec, d));
        check(&format!("embed {rows}x{d}"), &gv, &gc, NMSE_DENSE);

        // gather_rows: windows of 3 rows at arbitrary starts.
        if rows >= 3 {
            let starts: Vec<usize> = (0..5).map(|i| (i * 13) % (rows - 2)).collect();
            let mut ov = be.tensor(1, 3 * d).unwrap();
            let mut oc = c.tensor(1, 3 * d).unwrap();
            be.gather_rows(&ev, &starts, 3, &mut ov).unwrap();
            c.gather_rows(&ec, &starts, 3, &mut oc).unwrap();
            check(
                &format!("gather_rows {rows}x{d}"),
                &read_vk(be, &ov, 3 * d),
                &read_cpu(&c, &oc, 3 * d),
                NMSE_DENSE,
            );
        }

        // copy_rows, then growing the destination past its capacity keeps its rows.
        let mut dv = be.tensor(rows + 2, d).unwrap();
        let mut dc = c.tensor(rows + 2, d).unwrap();
        be.copy_rows(&ev, 0, rows, &mut dv, 1).unwrap();
        c.copy_rows(&ec, 0, rows, &mut dc, 1).unwrap();
        check(
            "copy_rows",
            &read_vk(be, &dv, d),
            &read_cpu(&c, &dc, d),
            NMSE_DENSE,
        );
        be.set_rows(&mut dv, 3 * rows + 5).unwrap();
        c.set_rows(&mut dc, 3 * rows + 5).unwrap();
        let tail = rnd(&mut seed, d, 1.0);
        be.write(&mut dv, 3 * rows + 4, &tail).unwrap();
        c.write(&mut dc, 3 * rows + 4, &tail).unwrap();
        check(
            "set_rows growth",
            &read_vk(be, &dv, d),
            &read_cpu(&c, &dc, d),
            NMSE_DENSE,
        );
        // Shrinking and partial reads.
        be.set_rows(&mut dv, 2).unwrap();
        c.set_rows(&mut dc, 2).unwrap();
        let mut one_v = vec![0.0; d];
        let mut one_c = vec![0.0; d];
        be.read(&dv, 1, &mut one_v).unwrap();
        c.read(&dc, 1, &mut one_c).unwrap();
        assert_eq!(one_v, one_c, "read of row 1");
    }
}

/// Runs the same attention calls on both backends (same caches, same random `qkv`) and
/// compares every output.
struct AttnCase {
    heads: usize,
    dh: usize,
    layers: usize,
    cap: usize,
    slots: usize,
}

fn run_attention(case: &AttnCase, calls: &[(usize, Vec<AttnSeq>)], seed: u64) -> f64 {
    let Some(be) = vk() else { return 0.0 };
    let c = cpu();
    let d = case.heads * case.dh;
    let mut seed = seed;
    let mut kv_v = be
        .kv_cache(case.layers, case.heads, case.dh, case.cap, case.slots)
        .unwrap();
    let mut kv_c = c
        .kv_cache(case.layers, case.heads, case.dh, case.cap, case.slots)
        .unwrap();
    let mut ov = be.tensor(1, d).unwrap();
    let mut oc = c.tensor(1, d).unwrap();
    let mut worst = 0.0f64;
    for (layer, seqs) in calls {
        let need = seqs.iter().map(|s| s.slot + 1).max().unwrap_or(0);
        be.kv_ensure_slots(&mut kv_v, need).unwrap();
        c.kv_ensure_slots(&mut kv_c, need).unwrap();
        let rows: usize = seqs.iter().map(|s| s.row0 + s.rows).max().unwrap_or(0);
        let qkv = rnd(&mut seed, rows * 3 * d, 2.0);
        let qv = be.tensor_from(rows, 3 * d, &qkv).unwrap();
        let qc = c.tensor_from(rows, 3 * d, &qkv).unwrap();
        be.attention(&qv, &mut kv_v, *layer, seqs, &mut ov).unwrap();
        c.attention(&qc, &mut kv_c, *layer, seqs, &mut oc).unwrap();
        let (gv, gc) = (read_vk(be, &ov, d), read_cpu(&c, &oc, d));
        // Only rows of the call's sequences are defined.
        let mut a = Vec::new();
        let mut b = Vec::new();
        for s in seqs {
            a.extend_from_slice(&gv[s.row0 * d..(s.row0 + s.rows) * d]);
            b.extend_from_slice(&gc[s.row0 * d..(s.row0 + s.rows) * d]);
        }
        let what = format!(
            "attention h{} dh{} layer {layer} {seqs:?}",
            case.heads, case.dh
        );
        worst = worst.max(check(&what, &a, &b, NMSE_ATTN));
    }
    worst
}

fn seq(slot: usize, row0: usize, rows: usize, pos0: usize, prefix: usize) -> AttnSeq {
    AttnSeq {
        slot,
        row0,
        rows,
        pos0,
        prefix,
    }
}

#[test]
fn attention_prefill_and_decode_match_cpu_for_every_head_size() {
    if vk().is_none() {
        return;
    }
    let mut worst = 0.0f64;
    for &(heads, dh) in &[(2usize, 16usize), (3, 32), (4, 64), (1, 128), (2, 24)] {
        let case = AttnCase {
            heads,
            dh,
            layers: 2,
            cap: 96,
            slots: 1,
        };
        let calls = vec![
            // Two sequences in two slots (the second grows the cache): a bidirectional
            // prefix of 20 with causal rows after it, and a purely causal one.
            (1, vec![seq(0, 0, 33, 0, 20), seq(1, 33, 7, 0, 0)]),
            // Decode: one row each (split-KV), then a 3-row step.
            (1, vec![seq(0, 0, 1, 33, 20), seq(1, 1, 1, 7, 0)]),
            (1, vec![seq(1, 0, 3, 8, 0)]),
            // A second slot's continuation as a prefill-sized block on the other layer.
            (0, vec![seq(2, 0, 40, 0, 40)]),
            (0, vec![seq(2, 0, 19, 40, 40)]),
        ];
        worst = worst.max(run_attention(&case, &calls, 40 + dh as u64));
    }
    eprintln!("attention: worst nmse {worst:e}");
}

#[test]
fn attention_over_a_long_cache_matches_cpu() {
    if vk().is_none() {
        return;
    }
    let case = AttnCase {
        heads: 2,
        dh: 64,
        layers: 1,
        cap: 1200,
        slots: 2,
    };
    let calls = vec![
        (0, vec![seq(0, 0, 1100, 0, 130)]),
        (0, vec![seq(0, 0, 1, 1100, 130), seq(1, 1, 1, 0, 0)]),
        (0, vec![seq(0, 0, 1, 1101, 130)]),
        (0, vec![seq(0, 0, 3, 1102, 130)]),
    ];
    let worst = run_attention(&case, &calls, 77);
    eprintln!("long attention: worst nmse {worst:e}");
}

#[test]
fn a_device_selector_that_matches_nothing_is_unavailable_naming_the_devices() {
    if vk().is_none() {
        return;
    }
    match VulkanBackend::with_device(Some("no-such-device")) {
        Err(BackendError::Unavailable(msg)) => {
            assert!(
                msg.contains("no-such-device") && msg.contains("0: "),
                "{msg}"
            );
        }
        other => panic!("expected Unavailable, got {other:?}"),
    }
}

/// Max abs error bound of `tests/parity.rs` for the f32 KV cache.
const PARITY_TOL: f32 = 1e-4;

#[test]
fn addition_fixture_matches_the_reference_on_vulkan() {
    let Some(be) = vk() else { return };
    let bytes = fixture("addition");
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let sketch = f32s(&st, "sketch");
    let view = Some(view(&st));
    let (kept, gen) = (tokens(&st, "kept"), tokens(&st, "gen"));
    let want = f32s(&st, "logits");
    let model =
        AdditionModel::load(&dir("addition"), Arc::new(be.clone())).expect("fixture model loads");
    let d = model.config().d_model;
    let full = model
        .forward_full(&sketch, view, &kept, &gen)
        .expect("forward");
    let e = max_err(&full.logits, &want);
    eprintln!("vulkan addition fixture: head logits max abs error {e}");
    assert!(e < PARITY_TOL, "head logits max abs error {e}");

    let mut s0 = Vec::new();
    for &p in &tokens(&st, "spec_pos") {
        let p = usize::from(p);
        s0.extend_from_slice(&full.hidden[p * d..(p + 1) * d]);
    }
    let (ly, lz) = model
        .speculator_logits(&s0, &tokens(&st, "spec_x"), &tokens(&st, "spec_y"))
        .expect("speculator");
    let (ey, ez) = (
        max_err(&ly, &f32s(&st, "spec_logits_y")),
        max_err(&lz, &f32s(&st, "spec_logits_z")),
    );
    eprintln!("vulkan addition fixture: speculator max abs errors {ey}, {ez}");
    assert!(
        ey < PARITY_TOL && ez < PARITY_TOL,
        "speculator max abs errors {ey}, {ez}"
    );

    for rows in [1, 3] {
        let inc = model
            .forward_incremental(&sketch, view, &kept, &gen, rows)
            .expect("incremental");
        let e = max_err(&inc, &full.logits);
        eprintln!("vulkan addition fixture: decode {rows} rows/step vs full forward {e}");
        assert!(
            e < PARITY_TOL,
            "KV-cache decode ({rows} rows/step) differs from full forward by {e}"
        );
    }
}

#[test]
fn deletion_fixture_matches_the_reference_on_vulkan() {
    let Some(be) = vk() else { return };
    let bytes = fixture("deletion");
    let st = SafeTensors::deserialize(&bytes).expect("fixture is safetensors");
    let sketch = f32s(&st, "sketch");
    let seq = tokens(&st, "tokens");
    let body = &seq[1..seq.len() - 1];
    let model =
        DeletionModel::load(&dir("deletion"), Arc::new(be.clone())).expect("fixture model loads");
    let got = model
        .predict_logits(&sketch, Some(view(&st)), body, Some(&counts(&st)))
        .expect("predict");
    let e = max_err(&got, &f32s(&st, "vertex_logits"));
    eprintln!("vulkan deletion fixture: max abs error {e}");
    assert!(e < PARITY_TOL, "deletion logits max abs error {e}");
}

/// A `[2, n, n]` sketch with a square outline in `channel` (0: kept strokes, 1: new ones).
fn square_outline(n: usize, channel: usize) -> Vec<f32> {
    let mut sketch = vec![0.0; 2 * n * n];
    for i in n / 4..3 * n / 4 {
        for (y, x) in [(n / 4, i), (3 * n / 4, i), (i, n / 4), (i, 3 * n / 4)] {
            sketch[channel * n * n + y * n + x] = 1.0;
        }
    }
    sketch
}

#[test]
fn the_shipped_addition_model_generates_a_valid_mesh_on_vulkan() {
    let Some(be) = vk() else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/addition");
    let model =
        Arc::new(AdditionModel::load(&dir, Arc::new(be.clone())).expect("shipped model loads"));
    let req = AdditionRequest {
        sketch: square_outline(model.config().image_size, 0),
        view: Some(ViewAngles {
            azimuth_deg: 30.0,
            elevation_deg: 20.0,
        }),
        kept: Vec::new(),
        sampling: SamplingParams {
            temperature: 1.0,
            top_k: 20,
            top_p: 0.95,
            seed: 5,
        },
        use_speculator: true,
        max_faces: 40,
        min_new_tokens: 0,
        constraint: None,
    };
    let t = std::time::Instant::now();
    let out = generate(&model, &req, &CancelToken::new(), |_| {}).expect("generation");
    let mesh = detokenize(&out.tokens).expect("generated tokens decode to a mesh");
    eprintln!(
        "vulkan generation: {} tokens, {} faces, {:?} in {:.1} s",
        out.tokens.len(),
        out.faces,
        out.finish,
        t.elapsed().as_secs_f64()
    );
    assert!(out.faces <= req.max_faces && mesh.faces().len() <= out.faces);
    assert!(matches!(
        out.finish,
        FinishReason::Eos | FinishReason::FaceLimit | FinishReason::MaxLength
    ));
}

#[test]
fn a_held_generation_on_vulkan_emits_only_allowed_vertices() {
    let Some(be) = vk() else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/addition");
    let model =
        Arc::new(AdditionModel::load(&dir, Arc::new(be.clone())).expect("shipped model loads"));
    let sketch = square_outline(model.config().image_size, 1);
    // The constraint is applied on the host, after the logits come back: a slab of the grid.
    let mask = CoordinateMask::from_fn(|[x, y, z]| (40..90).contains(&x) && y < 70 && z > 30)
        .expect("a non-empty mask");
    let mask = Arc::new(mask);
    let req = AdditionRequest {
        sketch,
        view: Some(ViewAngles {
            azimuth_deg: -45.0,
            elevation_deg: 30.0,
        }),
        kept: Vec::new(),
        sampling: SamplingParams {
            temperature: 0.8,
            top_k: 8,
            top_p: 1.0,
            seed: 3,
        },
        use_speculator: true,
        max_faces: 30,
        min_new_tokens: 9,
        constraint: Some(Constraint(mask.clone())),
    };
    let out = generate(&model, &req, &CancelToken::new(), |_| {}).expect("generation");
    let coords: Vec<u8> = out
        .tokens
        .iter()
        .filter(|&&t| (3..131).contains(&t))
        .map(|&t| (t - 3) as u8)
        .collect();
    assert!(coords.len() >= 9);
    for v in coords.chunks_exact(3) {
        assert!(mask.allows([v[0], v[1], v[2]]), "{v:?} outside the mask");
    }
}

/// A valid kept body of `vertices` distinct vertices in one run.
fn kept_body(vertices: usize) -> Vec<u16> {
    (0..vertices)
        .flat_map(|i| {
            [
                (i % 128) as u16 + 3,
                ((i * 7 + i / 128) % 128) as u16 + 3,
                (i / 128) as u16 + 3,
            ]
        })
        .collect()
}

#[test]
fn candidates_sharing_a_prefix_on_vulkan_prefill_once_and_sample_the_same_tokens() {
    use meshpad_engine::config::Config;
    use meshpad_engine::random::write_random_model;
    use meshpad_engine::weights::WeightDtype;
    use meshpad_engine::{decode_all, BatchOptions, ModelType};

    let Some(be) = vk() else { return };
    // A small random model: lavapipe runs the shaders on the CPU.
    let mut c = Config::default_raw(ModelType::Addition);
    c.image_size = 32;
    c.patch_size = 8;
    c.d_model = 64;
    c.n_heads = 2;
    c.d_ff = 128;
    c.sketch_layers = 1;
    c.layers = 2;
    c.max_seq_len = 256;
    let tmp = tempfile::tempdir().unwrap();
    write_random_model(tmp.path(), &c, 7, WeightDtype::Bf16).unwrap();
    let model = Arc::new(AdditionModel::load(tmp.path(), Arc::new(be.clone())).unwrap());
    let req = |i: usize| AdditionRequest {
        sketch: square_outline(32, 1),
        view: Some(ViewAngles {
            azimuth_deg: -45.0,
            elevation_deg: 30.0,
        }),
        kept: kept_body(15),
        sampling: SamplingParams {
            temperature: 1.0,
            top_k: 20,
            top_p: 0.95,
            seed: 40 + i as u64,
        },
        use_speculator: true,
        max_faces: 3 + i,
        min_new_tokens: 6 * i,
        constraint: None,
    };
    let decode = |share: bool| {
        let opts = BatchOptions {
            max_batch: 3,
            share_prefixes: share,
        };
        let (out, stats) = decode_all(&model, 5, req, opts, &CancelToken::new(), |_, _| {});
        let tokens: Vec<Vec<u16>> = out
            .into_iter()
            .map(|d| {
                assert!(d.error.is_none(), "{:?}", d.error);
                d.tokens
            })
            .collect();
        (tokens, stats.prefills)
    };
    let (shared, shared_prefills) = decode(true);
    let (own, own_prefills) = decode(false);
    assert_eq!((shared_prefills, own_prefills), (1, 5));
    assert!(shared.iter().all(|t| !t.is_empty()));
    assert_eq!(shared, own);
}
