//! Spare seeds with the shipped addition model: a request sampling more seeds than it
//! reranks ends once enough candidates have finished, no later than without spares, and
//! every candidate it scores is what that seed decodes without spares.

use std::sync::Arc;

use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_pipeline::local::{default_models_dir, load_addition};
use meshpad_pipeline::{generate_jobs, Adder, GenerationSettings, Job, LocalAdder};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

fn chair_job(size: u32, seed: u64) -> Job {
    let camera = Camera::view(View::TopFrontLeft);
    let (v, f) = shapes::chair();
    let mesh = meshpad_mesh::Mesh::new(v, f).unwrap().normalized();
    let buffers = CpuRenderer
        .render(mesh.vertices(), mesh.faces(), &camera, size)
        .unwrap();
    let strokes = StrokeSet {
        keep: Bitmap::new(size, size),
        edit: edge_map(&buffers),
    };
    Job::scratch(&strokes, camera, seed)
}

#[test]
fn spare_seeds_end_the_request_when_enough_candidates_are_ready() {
    let be = Arc::new(CpuBackend::new(0));
    let adder = LocalAdder::new(load_addition(&default_models_dir(), be).unwrap(), 8);
    let jobs: Vec<Job> = (0..2).map(|s| chair_job(adder.image_size(), s)).collect();
    let base = GenerationSettings::shipped_default()
        .with_candidates(4)
        .with_max_faces(60);
    let spares = base.with_spare_candidates(4);
    let cancel = CancelToken::new();
    let (without, _) = generate_jobs(&adder, &jobs, &base, &cancel, &mut |_| {}).unwrap();
    let (with, _) = generate_jobs(&adder, &jobs, &spares, &cancel, &mut |_| {}).unwrap();
    for (w, o) in with.iter().zip(&without) {
        assert_eq!(w.candidates.len(), 8);
        assert_eq!(o.candidates.len(), 4);
        let kept: Vec<usize> = (0..8).filter(|&i| !w.candidates[i].dropped).collect();
        assert!(kept.len() >= 4, "{} finished", kept.len());
        for &i in &kept {
            assert!(w.candidates[i].finish.is_some());
            if let Some(c) = o.candidates.get(i) {
                assert_eq!(w.candidates[i].tokens, c.tokens, "candidate {i}");
            }
        }
        for c in w.candidates.iter().filter(|c| c.dropped) {
            assert!(c.finish.is_none() && !c.is_valid() && c.sketch.is_none());
        }
        let chosen = w.chosen.expect("a valid candidate");
        assert!(!w.candidates[chosen].dropped);
        // Without spares the request waits for its four seeds; with them it is done when any
        // four are, which is never later.
        assert!(
            w.steps > 0 && w.steps <= o.steps,
            "{} > {}",
            w.steps,
            o.steps
        );
    }
}
