//! Criterion benchmarks of the hot CPU kernels at the default model's sizes: GEMM/GEMV
//! (decode rows 1, 3, 12, 24 and a 366-row prefill; bf16 weights on AMX and on AVX512_BF16
//! where available, bf16 on the FMA kernel, f32), attention over the KV
//! cache, and LayerNorm. Throughput is reported in elements = FLOPs (GEMM, attention) or bytes
//! (LayerNorm), so criterion prints GFLOP/s or GB/s directly ("Gelem/s" = GFLOP/s).
//!
//! `cargo bench -p meshpad-engine --bench kernels`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use meshpad_engine::backend::cpu::kernels::{
    attention, gemm, row_norm, GemmArgs, KvStore, NormArgs, NormOp, PackedMatrix, ThreadPool,
};
use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::backend::{Act, AttnSeq};

mod common;
use common::values;

fn bench_gemm(c: &mut Criterion) {
    let pool = ThreadPool::new(2);
    let isa = Isa::detect();
    let mut g = c.benchmark_group(format!("gemm-{}", isa.name()));
    for &(n, k) in &[(768usize, 256usize), (1024, 256), (256, 1024)] {
        let wf = values(n * k, 1);
        let wb: Vec<u16> = wf.iter().map(|v| (v.to_bits() >> 16) as u16).collect();
        let mut mats = vec![
            ("bf16", PackedMatrix::from_bf16(&wb, n, k)),
            ("f32", PackedMatrix::from_f32(&wf, n, k)),
        ];
        // What the backend packs bf16 weights as where AMX-BF16 is available.
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = meshpad_engine::backend::cpu::kernels::Amx::detect() {
            mats.insert(0, ("bf16-amx", PackedMatrix::from_bf16_amx(t, &wb, n, k)));
        }
        // Where AVX512_BF16 is available: vdpbf16ps over bf16-rounded inputs.
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = meshpad_engine::backend::cpu::kernels::Avx512Bf16::detect() {
            mats.insert(0, ("bf16-dp", PackedMatrix::from_bf16_dp(t, &wb, n, k)));
        }
        for (dt, w) in mats {
            for &m in &[1usize, 3, 12, 24, 366] {
                let x = values(m * k, 2);
                let mut out = vec![0.0; m * n];
                g.throughput(Throughput::Elements((2 * m * n * k) as u64));
                g.bench_function(BenchmarkId::new(format!("{dt}-{n}x{k}"), m), |b| {
                    b.iter(|| {
                        let args = GemmArgs {
                            x: &x,
                            m,
                            w: &w,
                            bias: None,
                            act: Act::Identity,
                        };
                        gemm(isa, &pool, &args, &mut out);
                    })
                });
            }
        }
    }
    g.finish();
}

/// Decode as the model runs it: each call passes over 6 MiB of distinct bf16 weights (twelve
/// 1024x256 matrices, more than L2 holds), so the weights stream from L3 as they do in a decode
/// step, on one thread and on two.
fn bench_gemm_stream(c: &mut Criterion) {
    let isa = Isa::detect();
    let (n, k, count) = (1024usize, 256usize, 12usize);
    let mats: Vec<PackedMatrix> = (0..count)
        .map(|i| {
            let wb: Vec<u16> = values(n * k, 10 + i as u64)
                .iter()
                .map(|v| (v.to_bits() >> 16) as u16)
                .collect();
            #[cfg(target_arch = "x86_64")]
            if let Some(t) = meshpad_engine::backend::cpu::kernels::Amx::detect() {
                return PackedMatrix::from_bf16_amx(t, &wb, n, k);
            }
            // As the backend packs them for the ISA it runs (MESHPAD_CPU_ISA picks it).
            #[cfg(target_arch = "x86_64")]
            if let Isa::Avx512Bf16(t) = isa {
                return PackedMatrix::from_bf16_dp(t, &wb, n, k);
            }
            PackedMatrix::from_bf16(&wb, n, k)
        })
        .collect();
    let mut g = c.benchmark_group(format!("gemm-stream-{}", isa.name()));
    for threads in [1usize, 2] {
        let pool = ThreadPool::new(threads);
        for &m in &[3usize, 12, 24] {
            let x = values(m * k, 2);
            let mut out = vec![0.0; m * n];
            g.throughput(Throughput::Elements((2 * m * n * k * count) as u64));
            g.bench_function(
                BenchmarkId::new(format!("{count}x{n}x{k}-t{threads}"), m),
                |b| {
                    b.iter(|| {
                        for w in &mats {
                            let args = GemmArgs {
                                x: &x,
                                m,
                                w,
                                bias: None,
                                act: Act::Identity,
                            };
                            gemm(isa, &pool, &args, &mut out);
                        }
                    })
                },
            );
        }
    }
    g.finish();
}

fn bench_attention(c: &mut Criterion) {
    let pool = ThreadPool::new(2);
    let isa = Isa::detect();
    // The shipped model's heads, with its four layers' tiles interleaved as in a real cache.
    let (layers, h, dh) = (4usize, 4usize, 64usize);
    let d = h * dh;
    let mut g = c.benchmark_group(format!("attention-{}", isa.name()));
    for precision in KvPrecision::ALL.into_iter().filter(|p| p.runs_on(isa, dh)) {
        for &(rows, ctx) in &[(1usize, 364usize), (3, 364), (24, 364)] {
            let mut kv = KvStore::new(precision, layers, h, dh, 2112, 8);
            // Fill the caches up to ctx positions.
            let fill = values(ctx * 3 * d, 3);
            for slot in 0..8 {
                let seq = AttnSeq {
                    slot,
                    row0: 0,
                    rows: ctx,
                    pos0: 0,
                    prefix: 64,
                };
                let mut o = vec![0.0; ctx * d];
                attention(isa, &pool, &mut kv, 0, &fill, &[seq], &mut o);
            }
            let per = rows.min(3);
            let nseq = rows / per;
            let qkv = values(rows * 3 * d, 4);
            let seqs: Vec<AttnSeq> = (0..nseq)
                .map(|s| AttnSeq {
                    slot: s,
                    row0: s * per,
                    rows: per,
                    pos0: ctx,
                    prefix: 64,
                })
                .collect();
            let mut out = vec![0.0; rows * d];
            // Scores and weighted sum: 2 * 2 * ctx * d FLOPs per row.
            g.throughput(Throughput::Elements((4 * rows * ctx * d) as u64));
            let name = format!("ctx364-kv-{precision:?}").to_lowercase();
            g.bench_function(BenchmarkId::new(name, rows), |b| {
                b.iter(|| attention(isa, &pool, &mut kv, 0, &qkv, &seqs, &mut out))
            });
        }
    }
    g.finish();
}

/// A draw's decode step at the shipped shape: 8 candidates of 3 rows each over a 1,129-position
/// prefix (sketch and a 1,064-token kept mesh) and 280 positions of their own, with the prefix
/// copied from one prefill (as `DecodeBatch` does: the candidates attend over it together) or
/// prefilled into each slot on its own (each candidate reads its own copy). Same numbers.
fn bench_attention_shared_prefix(c: &mut Criterion) {
    let pool = ThreadPool::new(2);
    let isa = Isa::detect();
    let (layers, h, dh) = (4usize, 4usize, 64usize);
    let d = h * dh;
    let (prefix, own, cands, per) = (1_129usize, 280usize, 8usize, 3usize);
    let mut g = c.benchmark_group(format!("attention-{}", isa.name()));
    let fill = values(prefix * 3 * d, 3);
    let tail = values(own * 3 * d, 5);
    let qkv = values(cands * per * 3 * d, 4);
    for (shared, precision) in [KvPrecision::F16, KvPrecision::I8, KvPrecision::Bf16]
        .into_iter()
        .filter(|p| p.runs_on(isa, dh))
        .flat_map(|p| [(true, p), (false, p)])
    {
        let mut kv = KvStore::new(precision, layers, h, dh, 2112, cands);
        let mut o = vec![0.0; prefix * d];
        let seq = |slot, rows, pos0| AttnSeq {
            slot,
            row0: 0,
            rows,
            pos0,
            prefix: 65,
        };
        for slot in 0..cands {
            if shared && slot > 0 {
                kv.copy_prefix(None, 0, slot, prefix);
            } else {
                attention(
                    isa,
                    &pool,
                    &mut kv,
                    0,
                    &fill,
                    &[seq(slot, prefix, 0)],
                    &mut o,
                );
            }
            attention(
                isa,
                &pool,
                &mut kv,
                0,
                &tail,
                &[seq(slot, own, prefix)],
                &mut o,
            );
        }
        let seqs: Vec<AttnSeq> = (0..cands)
            .map(|s| AttnSeq {
                slot: s,
                row0: s * per,
                rows: per,
                pos0: prefix + own,
                prefix: 65,
            })
            .collect();
        let mut out = vec![0.0; cands * per * d];
        let ctx = prefix + own;
        g.throughput(Throughput::Elements((4 * cands * per * ctx * d) as u64));
        let name = format!(
            "draw-step-{}-prefix-kv-{}",
            if shared { "shared" } else { "own" },
            precision.name()
        );
        g.bench_function(BenchmarkId::new(name, cands * per), |b| {
            b.iter(|| attention(isa, &pool, &mut kv, 0, &qkv, &seqs, &mut out))
        });
    }
    g.finish();
}

fn bench_norm(c: &mut Criterion) {
    let isa = Isa::detect();
    let d = 256;
    let mut g = c.benchmark_group(format!("layernorm-{}", isa.name()));
    for &rows in &[1usize, 24, 366] {
        let x = values(rows * d, 5);
        let delta = values(rows * d, 6);
        let w = values(d, 7);
        let bias = values(d, 8);
        let mut out = vec![0.0; rows * d];
        let mut xs = x.clone();
        // Bytes read and written: x, delta, x (updated), out.
        g.throughput(Throughput::Bytes((4 * 4 * rows * d) as u64));
        g.bench_function(BenchmarkId::new("add_layer_norm", rows), |b| {
            b.iter(|| {
                let a = NormArgs {
                    d,
                    weight: &w,
                    bias: &bias,
                    eps: 1e-5,
                };
                row_norm(
                    isa,
                    rows,
                    &a,
                    NormOp::AddLayerNorm {
                        x: &mut xs,
                        delta: &delta,
                    },
                    &mut out,
                );
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = kernels;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(1));
    targets = bench_gemm, bench_gemm_stream, bench_attention, bench_attention_shared_prefix, bench_norm
}
criterion_main!(kernels);
