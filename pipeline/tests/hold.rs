//! Decoding held to the sketch, with the shipped addition model: every vertex a held request
//! generates lies in the request's silhouette mask, for the head's and the speculator's
//! coordinates alike, and a sketch whose outline does not close is decoded as if unheld.

use std::sync::Arc;

use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::constraint::{silhouette_mask, SketchHold};
use meshpad_pipeline::local::{default_models_dir, load_addition};
use meshpad_pipeline::{AddRequest, Adder, GenerationSettings, LocalAdder};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

fn adder() -> LocalAdder<CpuBackend> {
    let be = Arc::new(CpuBackend::new(0));
    LocalAdder::new(load_addition(&default_models_dir(), be).unwrap(), 8)
}

fn request(strokes: StrokeSet, camera: Camera, hold: SketchHold, speculator: bool) -> AddRequest {
    let settings = GenerationSettings::shipped_default();
    AddRequest {
        kept: QuantizedMesh::empty(),
        strokes,
        camera,
        candidates: (0..3).map(|c| settings.sampling(11, c)).collect(),
        use_speculator: speculator,
        max_faces: 120,
        min_new_tokens: 9,
        hold,
        enough: 3,
    }
}

fn vertices(tokens: &[u16]) -> Vec<[u8; 3]> {
    let coords: Vec<u8> = tokens
        .iter()
        .filter(|&&t| (3..131).contains(&t))
        .map(|&t| (t - 3) as u8)
        .collect();
    coords.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn chair_sketch(camera: &Camera, size: u32) -> StrokeSet {
    let (v, f) = shapes::chair();
    let mesh = meshpad_mesh::Mesh::new(v, f).unwrap().normalized();
    let buffers = CpuRenderer
        .render(mesh.vertices(), mesh.faces(), camera, size)
        .unwrap();
    StrokeSet {
        keep: Bitmap::new(size, size),
        edit: edge_map(&buffers),
    }
}

#[test]
fn held_requests_generate_only_allowed_vertices() {
    let adder = adder();
    let camera = Camera::view(View::TopFrontLeft);
    let strokes = chair_sketch(&camera, adder.image_size());
    for hold in [
        SketchHold::Silhouette { margin_px: 2 },
        SketchHold::Faces { margin_px: 2 },
    ] {
        let mask = silhouette_mask(&strokes, &camera, hold).expect("the chair's outline closes");
        for speculator in [true, false] {
            let req = request(strokes.clone(), camera, hold, speculator);
            let added = adder.add(&req, &CancelToken::new(), &mut |_| {}).unwrap();
            let mut n = 0;
            for c in &added.candidates {
                for v in vertices(&c.tokens) {
                    assert!(mask.allows(v), "{hold} speculator {speculator}: {v:?}");
                    n += 1;
                }
            }
            assert!(n > 9, "{hold}: only {n} vertices");
        }
    }
}

#[test]
fn an_open_outline_is_decoded_unheld() {
    let adder = adder();
    let camera = Camera::view(View::TopFront);
    let size = adder.image_size();
    // Three sides of a square: nothing is enclosed.
    let mut edit = Bitmap::new(size, size);
    for t in 30..90 {
        edit.set(30, t, true);
        edit.set(90, t, true);
        edit.set(t, 90, true);
    }
    let strokes = StrokeSet {
        keep: Bitmap::new(size, size),
        edit,
    };
    let hold = SketchHold::Silhouette { margin_px: 2 };
    assert!(silhouette_mask(&strokes, &camera, hold).is_none());
    let held = adder
        .add(
            &request(strokes.clone(), camera, hold, true),
            &CancelToken::new(),
            &mut |_| {},
        )
        .unwrap();
    let free = adder
        .add(
            &request(strokes, camera, SketchHold::Off, true),
            &CancelToken::new(),
            &mut |_| {},
        )
        .unwrap();
    assert_eq!(held.candidates, free.candidates);
}
