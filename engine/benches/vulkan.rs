//! Criterion benchmarks of the Vulkan backend's operations at the default model's sizes,
//! through the public `Backend` trait: each iteration records the operation and waits for it
//! (`finish`: one submit), so the figures include the submit and fence of a step with one
//! operation in it. `submit` alone times an empty submission, the floor under every figure.
//! Throughput is in FLOPs (criterion's "Gelem/s" = GFLOP/s).
//!
//! `cargo bench -p meshpad-engine --bench vulkan` (on the device `MESHPAD_VULKAN_DEVICE`
//! names, else the best there is; without one it prints why and measures nothing).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use meshpad_engine::backend::vulkan::VulkanBackend;
use meshpad_engine::backend::{Act, AttnSeq, Backend};
use meshpad_engine::weights::TensorData;

mod common;
use common::values;

fn bf16(v: &[f32]) -> Vec<u16> {
    v.iter()
        .map(|&x| half::bf16::from_f32(x).to_bits())
        .collect()
}

fn backend() -> Option<VulkanBackend> {
    match VulkanBackend::new() {
        Ok(b) => Some(b),
        Err(e) => {
            eprintln!("no Vulkan device: {e}");
            None
        }
    }
}

fn bench(c: &mut Criterion) {
    let Some(be) = backend() else { return };
    let mut g = c.benchmark_group(format!("vulkan {}", be.info().name));
    g.bench_function("submit", |b| b.iter(|| be.finish().unwrap()));

    for &(n, k) in &[(768usize, 256usize), (1024, 256), (256, 1024)] {
        let w = be
            .matrix(n, k, &TensorData::Bf16(bf16(&values(n * k, 1))))
            .unwrap();
        for &m in &[1usize, 3, 8, 24, 366] {
            let x = be.tensor_from(m, k, &values(m * k, 2)).unwrap();
            let mut out = be.tensor(m, n).unwrap();
            g.throughput(Throughput::Elements((2 * m * n * k) as u64));
            g.bench_function(BenchmarkId::new(format!("linear-bf16-{n}x{k}"), m), |b| {
                b.iter(|| {
                    be.linear(&x, &w, None, Act::Identity, &mut out).unwrap();
                    be.finish().unwrap();
                })
            });
        }
    }

    // Attention of the default model (4 heads of 64) over `keys` cached positions of one slot:
    // decode rows (1, 3) take the split-KV kernels, a prefill the flash kernel.
    let (heads, dh) = (4usize, 64usize);
    let d = heads * dh;
    for &(keys, rows) in &[(364usize, 1usize), (364, 3), (1100, 1), (366, 366)] {
        let mut cache = be.kv_cache(1, heads, dh, keys + rows, 1).unwrap();
        if keys > rows {
            // Fill the cache up to the measured rows' positions.
            let fill = keys + 1 - rows;
            let qkv = be
                .tensor_from(fill, 3 * d, &values(fill * 3 * d, 3))
                .unwrap();
            let mut out = be.tensor(fill, d).unwrap();
            let seq = AttnSeq {
                slot: 0,
                row0: 0,
                rows: fill,
                pos0: 0,
                prefix: 64,
            };
            be.attention(&qkv, &mut cache, 0, &[seq], &mut out).unwrap();
        }
        let qkv = be
            .tensor_from(rows, 3 * d, &values(rows * 3 * d, 4))
            .unwrap();
        let mut out = be.tensor(rows, d).unwrap();
        let pos0 = if keys > rows { keys + 1 - rows } else { 0 };
        let seq = AttnSeq {
            slot: 0,
            row0: 0,
            rows,
            pos0,
            prefix: 64.min(pos0.max(rows)),
        };
        g.throughput(Throughput::Elements((4 * rows * keys * d) as u64));
        g.bench_function(
            BenchmarkId::new(format!("attention-{heads}x{dh}-keys{keys}"), rows),
            |b| {
                b.iter(|| {
                    be.attention(&qkv, &mut cache, 0, &[seq], &mut out).unwrap();
                    be.finish().unwrap();
                })
            },
        );
    }

    // Residual add + LayerNorm over a step's rows.
    let wln = be.tensor_from(1, 256, &values(256, 5)).unwrap();
    let bln = be.tensor_from(1, 256, &values(256, 6)).unwrap();
    for &m in &[1usize, 24, 366] {
        let mut x = be.tensor_from(m, 256, &values(m * 256, 7)).unwrap();
        let delta = be.tensor_from(m, 256, &values(m * 256, 8)).unwrap();
        let mut out = be.tensor(m, 256).unwrap();
        g.throughput(Throughput::Elements((8 * m * 256) as u64));
        g.bench_function(BenchmarkId::new("add-layer-norm-256", m), |b| {
            b.iter(|| {
                be.add_layer_norm(&mut x, &delta, &wln, &bln, 1e-5, &mut out)
                    .unwrap();
                be.finish().unwrap();
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = vulkan;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(vulkan);
