//! The pipeline's promises, with the shipped models: erasing deletes and adds nothing,
//! drawing adds and keeps every input face bit for bit (in a frame far from the unit cube),
//! no difference is the identity, a sequence equals its single edits, a seed fixes the result,
//! and a real third-party file goes through import, sketch and edits.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_mesh::io::Format;
use meshpad_mesh::{Mesh, Vec3};
use meshpad_pipeline::input::{self, SketchKind};
use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion};
use meshpad_pipeline::render::mesh_sketch;
use meshpad_pipeline::{
    EditOutcome, LocalAdder, LocalDeleter, Options, OutputFrame, Pipeline, PipelineError,
    SequenceStep, Step,
};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

fn pipeline() -> &'static Pipeline {
    static P: OnceLock<Pipeline> = OnceLock::new();
    P.get_or_init(|| {
        let models = default_models_dir();
        let be = Arc::new(CpuBackend::new(0));
        Pipeline::new(
            Arc::new(LocalDeleter::new(
                load_deletion(&models, be.clone()).unwrap(),
            )),
            Arc::new(LocalAdder::new(load_addition(&models, be).unwrap(), 32)),
        )
        .unwrap()
    })
}

fn opts(seed: u64) -> Options {
    Options {
        seed,
        // Fewer candidates than shipped keep the suite quick; the promises do not depend on it.
        candidates: Some(2),
        ..Options::default()
    }
}

/// The box chair, scaled by 7 and moved by 100: a client frame far from the unit cube.
fn far_chair() -> Mesh {
    let (v, f) = shapes::chair();
    Mesh::new(
        v.into_iter()
            .map(|p| p * 7.0 + Vec3::splat(100.0))
            .collect(),
        f,
    )
    .unwrap()
}

fn camera() -> Camera {
    Camera::view(View::TopFrontLeft)
}

/// `bitmap` with every stroke pixel above row `rows` cleared (an eraser over the top).
fn erase_top(bitmap: &Bitmap, rows: u32) -> Bitmap {
    let mut b = bitmap.clone();
    for y in 0..rows {
        for x in 0..b.width() {
            b.set(i64::from(x), i64::from(y), false);
        }
    }
    b
}

/// The strokes of a box given in the sketch frame (the unit cube the mesh's sketch is drawn
/// in), as a user would draw them.
fn box_strokes(cam: &Camera, size: u32, min: Vec3, max: Vec3) -> Bitmap {
    let mut shape = (Vec::new(), Vec::new());
    shapes::push_box(&mut shape, min, max);
    edge_map(&CpuRenderer.render(&shape.0, &shape.1, cam, size).unwrap())
}

/// The old sketch plus an armrest drawn on it.
fn draw_armrest(old: &Bitmap, cam: &Camera) -> Bitmap {
    let arm = box_strokes(
        cam,
        old.width(),
        Vec3::new(0.25, 0.05, -0.3),
        Vec3::new(0.3, 0.25, 0.3),
    );
    old.or(&arm).unwrap()
}

/// One edit with a fresh cancellation token, which must succeed.
fn edit(
    p: &Pipeline,
    mesh: &Mesh,
    cam: Camera,
    old: &Bitmap,
    new: &Bitmap,
    options: &Options,
) -> EditOutcome {
    p.edit(
        mesh,
        cam,
        old,
        new,
        options,
        &CancelToken::new(),
        &mut |_| {},
    )
    .unwrap()
}

/// Every one of the first `kept_faces` output faces is the input face it came from: same
/// corner positions, bit for bit, in the same order and winding.
fn assert_kept_exactly(input: &Mesh, out: &EditOutcome) {
    let removed: std::collections::HashSet<u32> = out.removed_faces.iter().copied().collect();
    let kept_in: Vec<&[u32; 3]> = input
        .faces()
        .iter()
        .enumerate()
        .filter(|(i, _)| !removed.contains(&(*i as u32)))
        .map(|(_, f)| f)
        .collect();
    assert_eq!(kept_in.len(), out.kept_faces);
    for (fin, fout) in kept_in.iter().zip(&out.mesh.faces()[..out.kept_faces]) {
        for k in 0..3 {
            let a = input.vertices()[fin[k] as usize];
            let b = out.mesh.vertices()[fout[k] as usize];
            assert_eq!(
                a.to_array().map(f32::to_bits),
                b.to_array().map(f32::to_bits)
            );
            assert_eq!(out.vertex_map[fin[k] as usize], Some(fout[k]));
        }
    }
}

#[test]
fn erasing_strokes_removes_faces_and_adds_none() {
    let p = pipeline();
    let mesh = far_chair();
    let cam = camera();
    let old = mesh_sketch(&mesh, &cam, p.image_size()).unwrap();
    // The backrest is the top of the drawing.
    let new = erase_top(&old, 50);
    assert!(new.count() < old.count());
    let out = edit(p, &mesh, cam, &old, &new, &opts(0));
    assert!(out.stats.erased_px > 0 && out.stats.added_px == 0);
    assert!(out.stats.faces_removed > 0, "{:?}", out.stats);
    assert_eq!(out.stats.faces_added, 0);
    assert_eq!(
        out.mesh.faces().len(),
        mesh.faces().len() - out.removed_faces.len()
    );
    assert_eq!(out.vertex_delete_prob.len(), mesh.vertices().len());
    assert_kept_exactly(&mesh, &out);
    // The regenerated sketch is the new mesh's, in the same view.
    assert_eq!(
        out.sketch,
        mesh_sketch(&out.mesh, &cam, p.image_size()).unwrap()
    );
}

#[test]
fn drawing_strokes_keeps_every_input_face_bit_for_bit() {
    let p = pipeline();
    let mesh = far_chair();
    let cam = camera();
    let old = mesh_sketch(&mesh, &cam, p.image_size()).unwrap();
    let new = draw_armrest(&old, &cam);
    let out = edit(p, &mesh, cam, &old, &new, &opts(1));
    assert!(out.stats.added_px > 0 && out.stats.erased_px == 0);
    assert!(out.removed_faces.is_empty());
    assert!(out.stats.faces_added > 0, "{:?}", out.stats);
    // Nothing removed: the vertex and face arrays start with the input's, exactly.
    let n = mesh.vertices().len();
    assert_eq!(&out.mesh.vertices()[..n], mesh.vertices());
    assert_eq!(&out.mesh.faces()[..mesh.faces().len()], mesh.faces());
    assert_kept_exactly(&mesh, &out);
    // New vertices are in the client frame too: near the chair, not in the unit cube.
    let (lo, hi) = out.mesh.bounds().unwrap();
    assert!(
        lo.min_element() > 90.0 && hi.max_element() < 110.0,
        "{lo} {hi}"
    );

    // The normalised frame, on request: the same mesh mapped into the unit cube.
    let norm = edit(
        p,
        &mesh,
        cam,
        &old,
        &new,
        &Options {
            frame: OutputFrame::Normalized,
            ..opts(1)
        },
    );
    assert_eq!(norm.mesh.faces(), out.mesh.faces());
    let (lo, hi) = norm.mesh.bounds().unwrap();
    assert!(
        lo.min_element() >= -0.51 && hi.max_element() <= 0.51,
        "{lo} {hi}"
    );
}

#[test]
fn an_edit_with_no_difference_is_the_identity() {
    let p = pipeline();
    let mesh = far_chair();
    let cam = camera();
    let old = mesh_sketch(&mesh, &cam, p.image_size()).unwrap();
    let out = edit(p, &mesh, cam, &old, &old, &opts(0));
    assert_eq!(out.mesh, mesh);
    assert!(out.removed_faces.is_empty());
    assert_eq!(out.stats.faces_added, 0);
    assert_eq!(out.sketch, old);
}

#[test]
fn a_sequence_equals_its_single_edits_and_seeds_fix_results() {
    let p = pipeline();
    let mesh = far_chair();
    let cam = camera();
    let size = p.image_size();
    let cancel = CancelToken::new();
    // Single edits, each from the previous result and its regenerated sketch.
    let s0 = mesh_sketch(&mesh, &cam, size).unwrap();
    let e1 = edit(p, &mesh, cam, &s0, &erase_top(&s0, 50), &opts(5));
    let new2 = draw_armrest(&e1.sketch, &cam);
    let e2 = edit(p, &e1.mesh, cam, &e1.sketch, &new2, &opts(6));
    // Step 3: the other armrest, split explicitly (black kept, red new).
    let arm = box_strokes(
        &cam,
        size,
        Vec3::new(-0.3, 0.05, -0.3),
        Vec3::new(-0.25, 0.25, 0.3),
    );
    let strokes3 = StrokeSet {
        keep: e2.sketch.clone(),
        edit: arm.and_not(&e2.sketch).unwrap(),
    };
    let e3 = if strokes3.edit.is_empty() {
        None
    } else {
        Some(
            p.add(&e2.mesh, cam, &strokes3, &opts(7), &cancel, &mut |_| {})
                .unwrap(),
        )
    };

    let mut steps = vec![
        SequenceStep {
            step: Step::Edit {
                old: None,
                new: erase_top(&s0, 50),
            },
            camera: cam,
            options: opts(5),
        },
        SequenceStep {
            step: Step::Edit {
                old: None,
                new: new2.clone(),
            },
            camera: cam,
            options: opts(6),
        },
    ];
    if e3.is_some() {
        steps.push(SequenceStep {
            step: Step::Add {
                strokes: strokes3.clone(),
            },
            camera: cam,
            options: opts(7),
        });
    }
    let mut seen = 0;
    let seq = p
        .sequence(&mesh, &steps, &cancel, &mut |i, _| seen = i + 1)
        .unwrap();
    assert_eq!(seen, steps.len());
    assert_eq!(seq[0].mesh, e1.mesh);
    assert_eq!(seq[1].mesh, e2.mesh);
    assert_eq!(seq[1].sketch, e2.sketch);
    if let Some(e3) = &e3 {
        assert_eq!(&seq[2].mesh, &e3.mesh);
    }

    // The same seed gives the same mesh; generation included.
    let again = edit(p, &e1.mesh, cam, &e1.sketch, &new2, &opts(6));
    assert_eq!(again.mesh, e2.mesh);
    let sketch = StrokeSet::keep_only(s0.clone());
    let g1 = p
        .generate(&sketch, cam, &opts(11), &cancel, &mut |_| {})
        .unwrap();
    let g2 = p
        .generate(&sketch, cam, &opts(11), &cancel, &mut |_| {})
        .unwrap();
    assert_eq!(g1.mesh, g2.mesh);
    assert!(g1.stats.faces_added > 0 && g1.kept_faces == 0);
}

#[test]
fn bad_inputs_are_named_errors() {
    let p = pipeline();
    let cam = camera();
    let cancel = CancelToken::new();
    let empty = Bitmap::new(p.image_size(), p.image_size());
    let err = p
        .generate(
            &StrokeSet::keep_only(empty.clone()),
            cam,
            &opts(0),
            &cancel,
            &mut |_| {},
        )
        .unwrap_err();
    assert!(
        matches!(
            err,
            PipelineError::InvalidArgument {
                field: "sketch",
                ..
            }
        ),
        "{err}"
    );
    let small = Bitmap::new(64, 64);
    let err = p
        .edit(
            &far_chair(),
            cam,
            &small,
            &small,
            &opts(0),
            &cancel,
            &mut |_| {},
        )
        .unwrap_err();
    assert!(matches!(
        err,
        PipelineError::InvalidArgument {
            field: "old_sketch",
            ..
        }
    ));
    assert!(input::parse_view("120,10").is_err());
    assert!(input::parse_view("10,75").is_err());
    assert!(input::parse_view("nowhere").is_err());
    assert!(input::parse_view("-30,20").is_ok());
    // Faces that all collapse on the grid leave nothing for the models.
    let sliver = Mesh::new(
        vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.5, 1e-9, 0.0),
        ],
        vec![[0, 1, 2]],
    )
    .unwrap();
    assert!(matches!(
        input::check_mesh(&sliver, "mesh"),
        Err(PipelineError::InvalidArgument { field: "mesh", .. })
    ));
    assert!(input::mesh_from_buffers(&[0.0, f32::NAN, 0.0], &[], "mesh").is_err());
    assert!(input::mesh_from_buffers(&[0.0; 9], &[0, 1, 3], "mesh").is_err());
    assert!(input::read_sketch(b"not a png", SketchKind::Drawing, 128, "sketch").is_err());
    let err = p
        .delete(
            &Mesh::default(),
            cam,
            &StrokeSet::keep_only(empty),
            &opts(0),
            &cancel,
        )
        .unwrap_err();
    assert!(err.is_invalid_argument());
}

#[test]
fn meshes_past_the_limits_are_refused() {
    let p = pipeline();
    let cam = camera();
    // Past the input limit: refused before any mesh is built.
    let indices = vec![0u32; 3 * (input::MAX_INPUT_FACES + 1)];
    let err = input::mesh_from_buffers(&[0.0; 9], &indices, "mesh").unwrap_err();
    assert!(
        matches!(err, PipelineError::InvalidArgument { field: "mesh", .. }),
        "{err}"
    );
    // Longer on the grid than the deletion model's context: deletion runs in windows of it,
    // and an erase removes faces.
    let (v, f) = shapes::uv_sphere(64, 32);
    let long = Mesh::new(v, f).unwrap();
    let old = mesh_sketch(&long, &cam, p.image_size()).unwrap();
    let out = p
        .edit(
            &long,
            cam,
            &old,
            &erase_top(&old, 64),
            &opts(0),
            &CancelToken::new(),
            &mut |_| {},
        )
        .unwrap();
    assert!(!out.removed_faces.is_empty());
    // Within the input limit, but longer than the deletion windows reach
    // (meshpad_engine::MAX_DELETION_WINDOWS): the model refuses it, a fault of the request,
    // not of the service.
    let (v, f) = shapes::uv_sphere(256, 128);
    let big = Mesh::new(v, f).unwrap();
    let old = mesh_sketch(&big, &cam, p.image_size()).unwrap();
    let err = p
        .edit(
            &big,
            cam,
            &old,
            &erase_top(&old, 64),
            &opts(0),
            &CancelToken::new(),
            &mut |_| {},
        )
        .unwrap_err();
    assert!(err.is_invalid_argument(), "{err}");
    assert!(err.to_string().contains("deletion"), "{err}");
}

fn assimp_file(rel: &str) -> Option<PathBuf> {
    let root = std::env::var_os("MESHPAD_ASSIMP_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/share/assimp/models"));
    let p = root.join(rel);
    if p.is_file() {
        Some(p)
    } else {
        println!(
            "SKIPPED: {} not found (apt-get install assimp-testmodels, or set MESHPAD_ASSIMP_MODELS)",
            p.display()
        );
        None
    }
}

#[test]
fn a_real_file_is_imported_sketched_and_edited() {
    let Some(path) = assimp_file("STL/sphereWithHole.stl") else {
        return;
    };
    let p = pipeline();
    let cam = Camera::view(View::TopFront);
    let mesh = input::mesh_from_file(&std::fs::read(&path).unwrap(), Format::Stl, "mesh").unwrap();
    let imported = p.import(mesh.clone(), cam, OutputFrame::Client).unwrap();
    // Import keeps the file's own coordinates and order.
    assert_eq!(imported.mesh, mesh);
    assert!(imported.sketch.count() > 0 && imported.grid_faces > 0);
    let old = imported.sketch.clone();
    let erased = edit(p, &mesh, cam, &old, &erase_top(&old, 64), &opts(2));
    assert!(erased.stats.faces_removed > 0, "{:?}", erased.stats);
    assert_eq!(erased.stats.faces_added, 0);
    assert_kept_exactly(&mesh, &erased);
    let drawn = draw_armrest(&erased.sketch, &cam);
    let added = edit(p, &erased.mesh, cam, &erased.sketch, &drawn, &opts(3));
    assert!(added.removed_faces.is_empty() && added.stats.faces_added > 0);
    assert_kept_exactly(&erased.mesh, &added);
}
