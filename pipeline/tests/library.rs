//! The library: fitting an item to a sketch recovers a known placement, library files round
//! trip and refuse damage, and a folder of meshes builds into items with their provenance.

use meshpad_mesh::metrics::chamfer_1e3;
use meshpad_mesh::{Mesh, QuantizedMesh, Vec3};
use meshpad_pipeline::library::build::{build_dir, from_grids};
use meshpad_pipeline::library::file::{sha256_hex, FORMAT_VERSION};
use meshpad_pipeline::library::{fit, FitTarget, Placement, Provenance};
use meshpad_pipeline::{Library, PipelineError};
use meshpad_sketch::augment::Augmentation;
use meshpad_sketch::{edge_map, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

/// Appends an axis-aligned box.
fn push_box(v: &mut Vec<Vec3>, f: &mut Vec<[u32; 3]>, lo: Vec3, hi: Vec3) {
    let b = v.len() as u32;
    for i in 0..8u32 {
        v.push(Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        ));
    }
    for q in [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ] {
        f.push([b + q[0], b + q[1], b + q[2]]);
        f.push([b + q[0], b + q[2], b + q[3]]);
    }
}

/// A chair of boxes (seat, backrest, four legs), normalised to the unit cube.
fn chair() -> Mesh {
    let (mut v, mut f) = (Vec::new(), Vec::new());
    push_box(
        &mut v,
        &mut f,
        Vec3::new(-0.5, 0.0, -0.5),
        Vec3::new(0.5, 0.12, 0.5),
    );
    push_box(
        &mut v,
        &mut f,
        Vec3::new(-0.5, 0.12, -0.5),
        Vec3::new(0.5, 1.2, -0.38),
    );
    for (x, z) in [(-0.5, -0.5), (0.38, -0.5), (-0.5, 0.38), (0.38, 0.38)] {
        push_box(
            &mut v,
            &mut f,
            Vec3::new(x, -0.8, z),
            Vec3::new(x + 0.12, 0.0, z + 0.12),
        );
    }
    Mesh::new(v, f).unwrap().normalized()
}

fn sketch(mesh: &Mesh, camera: &Camera) -> Bitmap {
    edge_map(
        &CpuRenderer
            .render(mesh.vertices(), mesh.faces(), camera, 128)
            .unwrap(),
    )
}

/// A hand's wobble and uneven strokes, without moving the drawing as a whole.
fn freehand(b: &Bitmap, seed: u64) -> Bitmap {
    let a = Augmentation {
        elastic_amplitude: 0.01,
        ..Augmentation::none()
    };
    let a = Augmentation {
        jitter_px: 0.7,
        jitter_cells: 16,
        thicken_probability: 0.5,
        ..a
    };
    a.apply(&StrokeSet::keep_only(b.clone()), seed).all()
}

fn cd(a: &Mesh, b: &Mesh) -> f64 {
    chamfer_1e3(a, b, 4096, 0).unwrap()
}

#[test]
fn a_stretched_moved_and_turned_item_is_recovered_from_its_sketch() {
    let item = chair();
    let truth = Placement {
        scale: Vec3::new(1.3, 0.75, 0.9),
        offset: Vec3::new(0.06, -0.05, 0.03),
        yaw_deg: 20.0,
    };
    let target = truth.place(&item).unwrap();
    let camera = Camera::view(View::TopFrontLeft);
    let clean = sketch(&target, &camera);
    let unfitted = cd(&item, &target);
    for (name, strokes) in [("clean", clean.clone()), ("freehand", freehand(&clean, 3))] {
        let found = fit(&item, &FitTarget::new(&strokes, camera)).unwrap();
        let placed = found.placement.place(&item).unwrap();
        let fitted = cd(&placed, &target);
        let p = found.placement;
        // Tolerances: scale within 12% per axis, offset within 0.05 of the unit cube (about
        // 3 px), the turn within 10 degrees, the 3D Chamfer at most a third of the unfitted
        // item's and under 15.
        for (got, want) in [
            (p.scale.x, truth.scale.x),
            (p.scale.y, truth.scale.y),
            (p.scale.z, truth.scale.z),
        ] {
            assert!(
                (got / want - 1.0).abs() < 0.12,
                "{name}: {p:?} vs {truth:?}"
            );
        }
        assert!(
            (p.offset - truth.offset).length() < 0.05,
            "{name}: {p:?} vs {truth:?}"
        );
        assert!((p.yaw_deg - truth.yaw_deg).abs() < 10.0, "{name}: {p:?}");
        assert!(
            fitted < unfitted / 3.0 && fitted < 15.0,
            "{name}: CD {fitted:.1} fitted, {unfitted:.1} unfitted ({p:?})"
        );
        assert!(
            found.score.silhouette_iou > 0.8,
            "{name}: {:?}",
            found.score
        );
    }
}

#[test]
fn an_item_that_already_fits_stays_put() {
    let item = chair();
    let camera = Camera::view(View::TopFrontRight);
    let found = fit(&item, &FitTarget::new(&sketch(&item, &camera), camera)).unwrap();
    assert_eq!(found.score.chamfer_1e3, 0.0, "{found:?}");
    assert_eq!(found.placement, Placement::IDENTITY);
}

fn provenance(i: usize) -> Provenance {
    Provenance {
        path: format!("shapes/{i}.obj"),
        sha256: sha256_hex(&[i as u8]),
        licence: i.is_multiple_of(2).then(|| "CC-BY-4.0".to_owned()),
    }
}

fn small_library() -> Library {
    let item = chair();
    let stretched = Placement {
        scale: Vec3::new(1.0, 0.5, 1.0),
        ..Placement::IDENTITY
    }
    .place(&item)
    .unwrap();
    let meshes = [item, stretched];
    let grids = meshes.iter().map(QuantizedMesh::from_normalized).collect();
    Library::new(
        grids,
        meshes
            .into_iter()
            .enumerate()
            .map(|(i, m)| (m, provenance(i)))
            .collect(),
    )
    .unwrap()
}

#[test]
fn a_library_file_round_trips_and_finds_its_items() {
    let lib = small_library();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lib.safetensors");
    lib.save(&path).unwrap();
    let back = Library::load(&path).unwrap();
    assert_eq!(back.items(), lib.items());
    assert_eq!(back.prior().shapes(), lib.prior().shapes());
    assert_eq!(back.items()[0].parts.count, 6);
    // Item 1 drawn is item 1 found, fitted as it is.
    let camera = Camera::view(View::TopFront);
    let strokes = sketch(&back.items()[1].mesh, &camera);
    let found = back.fitted(&strokes, &camera, 2).unwrap();
    assert_eq!(found.len(), 2);
    assert_eq!(found[0].index, 1);
    assert_eq!(found[0].fitted.score.chamfer_1e3, 0.0);
    assert_eq!(found[0].mesh, back.items()[1].mesh);
    // Corpus items are their grids.
    let grid = QuantizedMesh::from_normalized(&chair());
    let corpus = from_grids(vec![grid.clone()], vec![provenance(0)]).unwrap();
    assert_eq!(corpus.items()[0].mesh, grid.to_mesh());
    assert!(from_grids(vec![grid], vec![]).is_err());
}

fn refused(path: &std::path::Path) -> String {
    match Library::load(path) {
        Err(e @ PipelineError::Library { .. }) => e.to_string(),
        other => panic!("{}: {other:?}", path.display()),
    }
}

#[test]
fn a_truncated_corrupt_or_foreign_library_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lib.safetensors");
    small_library().save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();

    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    assert!(refused(&cut).contains("truncated"), "{}", refused(&cut));

    let flipped = dir.path().join("flipped.safetensors");
    let mut b = bytes.clone();
    let last = b.len() - 1;
    b[last] ^= 0x40;
    std::fs::write(&flipped, &b).unwrap();
    assert!(
        refused(&flipped).contains("checksum"),
        "{}",
        refused(&flipped)
    );

    let newer = dir.path().join("newer.safetensors");
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let from = format!("\"format_version\":\"{FORMAT_VERSION}\"");
    assert!(text.contains(&from));
    // Same length, so the header stays valid.
    let to = format!("\"format_version\":\"{}\"", FORMAT_VERSION + 1);
    let mut b = bytes.clone();
    let at = text.find(&from).unwrap();
    b[at..at + to.len()].copy_from_slice(to.as_bytes());
    std::fs::write(&newer, &b).unwrap();
    assert!(
        refused(&newer).contains("format version"),
        "{}",
        refused(&newer)
    );

    let other = dir.path().join("weights.safetensors");
    safetensors::serialize_to_file(
        [(
            "w",
            safetensors::tensor::TensorView::new(safetensors::Dtype::U8, vec![1], &[0u8]).unwrap(),
        )],
        None,
        &other,
    )
    .unwrap();
    assert!(
        refused(&other).contains("not a meshpad-library"),
        "{}",
        refused(&other)
    );
    assert!(refused(&dir.path().join("missing")).contains("missing"));
    std::fs::write(dir.path().join("empty"), b"").unwrap();
    refused(&dir.path().join("empty"));
}

#[test]
fn a_folder_builds_into_items_with_provenance_and_bad_files_are_listed() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::create_dir_all(root.join("chairs")).unwrap();
    let obj = meshpad_mesh::io::export_bytes(&chair(), "obj").unwrap();
    std::fs::write(root.join("chairs/a.obj"), &obj).unwrap();
    std::fs::write(
        root.join("chairs/a.obj.licence"),
        "CC0: drawn for the test\n",
    )
    .unwrap();
    std::fs::write(root.join("b.stl"), b"solid nothing\nendsolid\n").unwrap();
    std::fs::write(root.join("c.ply"), b"not a ply").unwrap();
    std::fs::write(root.join("notes.txt"), b"not a mesh").unwrap();
    let built = build_dir(root).unwrap();
    assert_eq!(built.library.len(), 1);
    let p = &built.library.items()[0].provenance;
    assert_eq!(p.path, "chairs/a.obj");
    assert_eq!(p.sha256, sha256_hex(&obj));
    assert_eq!(p.licence.as_deref(), Some("CC0: drawn for the test"));
    let skipped: Vec<&str> = built.skipped.iter().map(|s| s.path.as_str()).collect();
    assert_eq!(skipped, ["b.stl", "c.ply"]);
    assert!(built.skipped.iter().all(|s| !s.reason.is_empty()));
    // Full precision kept: the item is the file's mesh normalised, not its grid copy.
    let kept = &built.library.items()[0].mesh;
    assert_eq!(kept.faces().len(), chair().faces().len());
    assert!(cd(kept, &chair()) < 1e-3);
    let grid = built.library.grid(0).unwrap().to_mesh();
    assert!(kept.vertices().iter().any(|v| !grid.vertices().contains(v)));

    let none = tempfile::tempdir().unwrap();
    std::fs::write(none.path().join("x.obj"), b"garbage").unwrap();
    assert!(build_dir(none.path()).is_err());
    assert!(build_dir(&root.join("absent")).is_err());
}

/// A table of boxes (top and four legs), normalised: the library's other item.
fn table() -> Mesh {
    let (mut v, mut f) = (Vec::new(), Vec::new());
    push_box(
        &mut v,
        &mut f,
        Vec3::new(-0.8, 0.4, -0.5),
        Vec3::new(0.8, 0.5, 0.5),
    );
    for (x, z) in [(-0.8, -0.5), (0.7, -0.5), (-0.8, 0.4), (0.7, 0.4)] {
        push_box(
            &mut v,
            &mut f,
            Vec3::new(x, -0.5, z),
            Vec3::new(x + 0.1, 0.4, z + 0.1),
        );
    }
    Mesh::new(v, f).unwrap().normalized()
}

#[test]
fn a_generation_returns_the_library_item_fitted_to_a_stretched_sketch_of_it() {
    use meshpad_engine::{CancelToken, CpuBackend};
    use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion};
    use meshpad_pipeline::{LocalAdder, LocalDeleter, Options, Pipeline, Source, Sources};
    use std::sync::Arc;

    let dir = tempfile::tempdir().unwrap();
    for (name, m) in [("chair.obj", chair()), ("table.obj", table())] {
        std::fs::write(
            dir.path().join(name),
            meshpad_mesh::io::export_bytes(&m, "obj").unwrap(),
        )
        .unwrap();
    }
    std::fs::write(dir.path().join("LICENCE"), "CC0\n").unwrap();
    let library = Arc::new(build_dir(dir.path()).unwrap().library);
    let models = default_models_dir();
    let be = Arc::new(CpuBackend::new(0));
    let pipeline = Pipeline::new(
        Arc::new(LocalDeleter::new(
            load_deletion(&models, be.clone()).unwrap(),
        )),
        Arc::new(LocalAdder::new(load_addition(&models, be).unwrap(), 32)),
    )
    .unwrap()
    .with_library(Some(library));
    // The chair stretched along x and moved, as a user might draw it.
    let stretched = Placement {
        scale: Vec3::new(1.0, 1.0, 1.0),
        offset: Vec3::new(0.05, 0.0, 0.02),
        yaw_deg: 0.0,
    }
    .place(
        &Placement {
            scale: Vec3::new(1.5, 1.0, 1.0),
            ..Placement::IDENTITY
        }
        .place(&chair())
        .unwrap()
        .normalized(),
    )
    .unwrap();
    let camera = Camera::view(View::TopFrontLeft);
    let strokes = StrokeSet::keep_only(sketch(&stretched, &camera));
    let generate = |sources| {
        let options = Options {
            sources: Some(sources),
            candidates: Some(2),
            ..Options::default()
        };
        pipeline
            .generate(&strokes, camera, &options, &CancelToken::new(), &mut |_| {})
            .unwrap()
    };
    let out = generate(Sources::Library);
    assert_eq!(out.source, Some(Source::Library));
    let item = out.library_item.as_ref().unwrap();
    assert_eq!(item.provenance.path, "chair.obj");
    assert_eq!(item.provenance.licence.as_deref(), Some("CC0"));
    assert_eq!(out.stats.tokens, 0, "the library alone decodes nothing");
    let fitted = cd(&out.mesh, &stretched);
    let unfitted = cd(&chair(), &stretched);
    assert!(
        fitted <= unfitted / 2.0,
        "CD {fitted:.1} fitted, {unfitted:.1} unfitted: {item:?}"
    );
    // Full precision: the item's own vertices, placed, not its grid copy.
    assert_eq!(out.mesh.faces().len(), chair().faces().len());

    let model = generate(Sources::Model);
    assert_eq!(model.source, Some(Source::Model));
    assert!(model.library_item.is_none() && model.stats.tokens > 0);
    let both = generate(Sources::Both);
    match both.source {
        Some(Source::Library) => assert_eq!(both.mesh, out.mesh),
        Some(Source::Model) => assert_eq!(both.mesh, model.mesh),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        both.library_item.is_some(),
        both.source == Some(Source::Library)
    );
}
