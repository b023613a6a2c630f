//! The whole evaluation on a handful of samples with small random models: every phase runs,
//! the report is complete and consistent, and every output written is a valid mesh.

use meshpad_eval::models::write_random_models;
use meshpad_eval::{evaluate, EvalConfig, GenerationSettings};
use meshpad_mesh::io::{import_path, Limits};

#[test]
fn evaluates_random_models_end_to_end() {
    let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval-suite");
    let _ = std::fs::remove_dir_all(&root);
    let models = root.join("models");
    write_random_models(&models, 11, true).unwrap();
    let mut cfg = EvalConfig::new(models);
    cfg.limit = 3;
    cfg.addition_limit = Some(4);
    cfg.deletion_limit = 5;
    cfg.retrieval_size = 24;
    cfg.threads = 2;
    cfg.settings = GenerationSettings::shipped_default().with_candidates(2);
    cfg.settings.max_faces = 40;
    let mut lines = Vec::new();
    let ev = evaluate(&cfg, &mut |l| lines.push(l.to_owned())).unwrap();
    assert!(lines.len() >= 6, "{lines:?}");
    let r = &ev.report;
    assert_eq!(r.samples, 3);
    assert_eq!(r.per_sample.len(), 3);
    assert_eq!(r.retrieval_size, 24);
    // Addition decodes its own sample count, independent of the generation limit.
    assert_eq!(r.addition_samples, 4);
    assert_eq!(r.editing.len(), 4);
    // Deletion pools more editing samples than addition decodes.
    assert_eq!(r.deletion_samples, 5);
    // Retrieval always answers.
    assert!(r.retrieval_cd_1e3.is_some());
    assert!((0.0..=1.0).contains(&r.valid_fraction));
    for s in &r.per_sample {
        assert_eq!(s.valid, s.cd_1e3.is_some());
        assert!(s.faces <= 40);
    }
    // Figures per category add up to the whole; only test-novel names held-out variants.
    let generated: usize = r.per_category.values().map(|c| c.samples).sum();
    assert_eq!(generated, r.samples);
    assert!(r
        .per_category
        .values()
        .all(|c| c.held_out_variant.is_none()));
    assert!(r.editing_evaluated && r.import_failures.is_empty());
    let out = root.join("report");
    ev.write(&out).unwrap();
    for f in ["report.json", "report.md", "gallery.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for key in [
        "samples",
        "cd_1e3",
        "cd_1e3_single",
        "retrieval_cd_1e3",
        "cd_1e3_no_spec",
        "valid_fraction",
        "sketch_cd_1e3",
        "addition_cd_1e3",
        "kept_faces_preserved_fraction",
        "deletion_vertex_precision",
        "deletion_vertex_recall",
        "deletion_vertex_f1",
        "deletion_face_f1",
        "tokens_per_s",
        "tokens_per_s_no_spec",
        "topology",
        "per_category",
        "editing_evaluated",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    for (name, _) in &ev.meshes {
        let mesh = import_path(&out.join(name), &Limits::default()).unwrap();
        assert!(!mesh.is_empty(), "{name}");
    }
}
