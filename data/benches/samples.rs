//! Sample generation throughput: one sample end to end (shape, crop, render, edges, strokes,
//! augmentation, three tokenizations, labels), and a 64-sample batch on the rayon pool.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use meshpad_data::dataset::build_samples;
use meshpad_data::sample::{build_sample, SampleConfig};
use meshpad_data::shapes::Split;

fn bench(c: &mut Criterion) {
    let config = SampleConfig::default();
    let mut g = c.benchmark_group("samples");
    g.throughput(Throughput::Elements(1));
    let mut i = 0u64;
    g.bench_function("build_sample (1 thread)", |b| {
        b.iter(|| {
            i += 1;
            black_box(build_sample(Split::Train, 0, i, &config))
        })
    });
    g.throughput(Throughput::Elements(64));
    let mut start = 0u64;
    g.bench_function("build_samples x64 (2 threads)", |b| {
        b.iter(|| {
            start += 64;
            black_box(build_samples(
                Split::Train,
                0,
                start..start + 64,
                &config,
                2,
                &|_| {},
            ))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
