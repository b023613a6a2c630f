//! Criterion benchmarks: tokenize + detokenize of an 800-face mesh, and the Chamfer distance
//! of two 800-face meshes (10,000 samples each, the CLI default).
//!
//! Run: `cargo bench -p meshpad-mesh --bench mesh`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use meshpad_mesh::metrics::{chamfer_1e3, chamfer_points_1e3};
use meshpad_mesh::tokenizer::{detokenize, tokenize};
use meshpad_mesh::{Mesh, QuantizedMesh, Vec3};

/// A 20 x 20 wavy grid: 441 vertices, 800 faces.
fn grid(phase: f32) -> Mesh {
    let n = 20u32;
    let mut v = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (i as f32 / n as f32, j as f32 / n as f32);
            v.push(Vec3::new(
                x,
                y,
                0.15 * (6.0 * x + phase).sin() * (4.0 * y).cos(),
            ));
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    let mut f = Vec::new();
    for j in 0..n {
        for i in 0..n {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    Mesh::new(v, f).expect("valid grid")
}

fn bench(c: &mut Criterion) {
    let q = QuantizedMesh::from_mesh(&grid(0.0));
    assert_eq!(q.faces().len(), 800);
    c.bench_function("tokenize+detokenize 800 faces", |b| {
        b.iter(|| {
            let t = tokenize(black_box(&q));
            detokenize(&t.tokens).expect("round trip")
        })
    });
    let (a, m) = (grid(0.0), grid(0.7));
    c.bench_function("chamfer 800 vs 800 faces, 10k samples", |b| {
        b.iter(|| chamfer_1e3(black_box(&a), black_box(&m), 10_000, 0).expect("surfaces"))
    });
    c.bench_function(
        "chamfer (sample-to-sample) 800 vs 800 faces, 10k samples",
        |b| {
            b.iter(|| {
                chamfer_points_1e3(black_box(&a), black_box(&m), 10_000, 0).expect("surfaces")
            })
        },
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
