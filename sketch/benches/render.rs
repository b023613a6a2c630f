//! Render + edge extraction of an 800-face mesh (`shapes::bench_mesh`), the sketch hot path.
//!
//! `cargo bench -p meshpad-sketch --bench render`. The wgpu group runs only when an adapter
//! is found (lavapipe in CI: a CPU rasteriser, so its figure is not a GPU's).

use criterion::{criterion_group, criterion_main, Criterion};
use meshpad_sketch::{edge_map, shapes, Camera, CpuRenderer, Renderer, View, WgpuRenderer};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let (v, f) = shapes::bench_mesh();
    assert_eq!(f.len(), 800);
    let cam = Camera::view(View::TopFrontLeft);
    for size in [128u32, 256] {
        c.bench_function(&format!("cpu render+edges 800 faces {size}px"), |b| {
            b.iter(|| {
                let buffers = CpuRenderer.render(black_box(&v), &f, &cam, size).unwrap();
                black_box(edge_map(&buffers))
            })
        });
    }
    c.bench_function("cpu render only 800 faces 256px", |b| {
        b.iter(|| black_box(CpuRenderer.render(black_box(&v), &f, &cam, 256).unwrap()))
    });
    let buffers = CpuRenderer.render(&v, &f, &cam, 256).unwrap();
    c.bench_function("edges only 256px", |b| {
        b.iter(|| black_box(edge_map(black_box(&buffers))))
    });
    match WgpuRenderer::new() {
        Ok(gpu) => {
            eprintln!("wgpu adapter: {}", gpu.adapter());
            c.bench_function("wgpu render+edges 800 faces 256px", |b| {
                b.iter(|| {
                    let buffers = gpu.render(black_box(&v), &f, &cam, 256).unwrap();
                    black_box(edge_map(&buffers))
                })
            });
            c.bench_function("wgpu render only 800 faces 256px", |b| {
                b.iter(|| black_box(gpu.render(black_box(&v), &f, &cam, 256).unwrap()))
            });
        }
        Err(e) => eprintln!("skipping wgpu benchmarks: {e}"),
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
