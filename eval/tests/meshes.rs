//! `--meshes`: a directory of meshes written as OBJ, PLY and STL (one in a category folder),
//! a broken file and a file of no mesh format, evaluated with small random models. Checks
//! what is imported, what is listed as failed, the generation-only report and the errors for
//! a missing or empty directory. No quality thresholds.

use std::path::{Path, PathBuf};

use meshpad_data::shapes::{generate, seed_range, Category, Split};
use meshpad_eval::models::write_random_models;
use meshpad_eval::user_meshes::{load, UNGROUPED};
use meshpad_eval::{evaluate, EvalConfig, EvalError, GenerationSettings, Source};
use meshpad_mesh::io::export_path;

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Three meshes (two at the top, one under `mugs/`), a truncated PLY and a text file.
fn mesh_dir(root: &Path) -> PathBuf {
    let dir = root.join("meshes");
    std::fs::create_dir_all(dir.join("mugs")).unwrap();
    let seed = seed_range(Split::Train).start + 3;
    for (category, file) in [
        (Category::Chair, "chair.obj"),
        (Category::Lamp, "lamp.stl"),
        (Category::Mug, "mugs/mug.ply"),
    ] {
        let mesh = generate(category, seed, Split::Train).unwrap();
        export_path(&mesh, &dir.join(file)).unwrap();
    }
    std::fs::write(
        dir.join("broken.ply"),
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n0\n",
    )
    .unwrap();
    std::fs::write(dir.join("notes.txt"), "not a mesh").unwrap();
    dir
}

#[test]
fn user_meshes_are_evaluated_for_generation_only() {
    let root = tmp("eval-meshes");
    let dir = mesh_dir(&root);
    let models = root.join("models");
    write_random_models(&models, 13, true).unwrap();
    let mut cfg = EvalConfig::new(models);
    cfg.source = Source::Meshes(dir.clone());
    cfg.limit = 10;
    cfg.retrieval_size = 12;
    cfg.threads = 2;
    cfg.settings = GenerationSettings::shipped_default().with_candidates(2);
    cfg.settings.max_faces = 30;
    let ev = evaluate(&cfg, &mut |_| {}).unwrap();
    let r = &ev.report;

    // Three meshes, five views each; the broken file is listed, the text file ignored.
    assert_eq!(r.run.split, "meshes");
    assert_eq!(r.run.meshes_imported, Some(3));
    assert_eq!(r.samples, 15);
    assert_eq!(r.import_failures.len(), 1, "{:?}", r.import_failures);
    assert_eq!(r.import_failures[0].file, "broken.ply");
    assert!(!r.import_failures[0].error.is_empty());
    assert!(r.retrieval_cd_1e3.is_some());
    let files: std::collections::BTreeSet<_> =
        r.per_sample.iter().filter_map(|s| s.file.clone()).collect();
    assert_eq!(files.len(), 3, "{files:?}");

    // No edit ground truth: editing is said to be skipped, its figures are null.
    assert!(!r.editing_evaluated);
    assert!(r.editing_note.is_some());
    assert_eq!(r.addition_samples, 0);
    assert_eq!(r.deletion_vertex_f1, None);
    assert!(r.editing.is_empty());

    // The folder is a category; the top-level meshes are ungrouped.
    assert_eq!(r.per_category[UNGROUPED].samples, 10);
    assert_eq!(r.per_category["mugs"].samples, 5);

    let out = root.join("report");
    ev.write(&out).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "cd_1e3",
        "retrieval_cd_1e3",
        "valid_fraction",
        "cd_1e3_no_spec",
        "deletion_vertex_f1",
        "deletion_face_f1",
        "editing_evaluated",
        "editing_note",
        "per_category",
        "import_failures",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert!(json["deletion_vertex_f1"].is_null());
    assert_eq!(json["editing_evaluated"], false);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("broken.ply") && md.contains("Per category"),
        "{md}"
    );
}

#[test]
fn the_limit_counts_imported_meshes_in_path_order() {
    let root = tmp("eval-meshes-limit");
    let dir = mesh_dir(&root);
    let user = load(&dir, 2, 64).unwrap();
    assert_eq!(user.meshes, 2);
    assert_eq!(user.items.len(), 10);
    // broken.ply sorts first and is listed; chair.obj and lamp.stl are the two taken.
    assert_eq!(user.failures.len(), 1);
    assert!(user
        .items
        .iter()
        .all(|it| it.file.as_deref() != Some("mugs/mug.ply")));
}

#[test]
fn a_missing_empty_or_all_broken_directory_is_an_error() {
    let root = tmp("eval-meshes-errors");
    assert!(matches!(
        load(&root.join("absent"), 5, 64),
        Err(EvalError::MeshesDir { .. })
    ));
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("readme.txt"), "no meshes here").unwrap();
    assert!(matches!(
        load(&empty, 5, 64),
        Err(EvalError::NoMeshes { .. })
    ));
    let broken = root.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("a.stl"), "solid nothing\n").unwrap();
    let err = load(&broken, 5, 64).unwrap_err();
    assert!(matches!(err, EvalError::NoMeshes { .. }), "{err}");
    assert!(err.to_string().contains("a.stl"), "{err}");
}
