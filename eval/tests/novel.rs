//! The novel-structure test split through the whole evaluation, with small random models:
//! its report names the split, every category names its held-out variant, and editing is
//! measured as on the test split. No quality thresholds.

use meshpad_data::shapes::{Category, Split};
use meshpad_eval::models::write_random_models;
use meshpad_eval::{evaluate, EvalConfig, GenerationSettings, Source};

#[test]
fn test_novel_reports_per_category_with_held_out_variants() {
    let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval-novel");
    let _ = std::fs::remove_dir_all(&root);
    let models = root.join("models");
    write_random_models(&models, 17, true).unwrap();
    let mut cfg = EvalConfig::new(models);
    cfg.source = Source::Split(Split::TestNovel);
    cfg.limit = 2;
    cfg.addition_limit = Some(2);
    cfg.deletion_limit = 3;
    cfg.retrieval_size = 12;
    cfg.threads = 2;
    cfg.settings = GenerationSettings::shipped_default().with_candidates(2);
    cfg.settings.max_faces = 30;
    let r = evaluate(&cfg, &mut |_| {}).unwrap().report;
    assert_eq!(r.run.split, "test-novel");
    assert_eq!(r.samples, 2);
    assert!(r.editing_evaluated && r.editing_note.is_none());
    assert!(r.deletion_vertex_f1.is_some());
    let generated: usize = r.per_category.values().map(|c| c.samples).sum();
    assert_eq!(generated, r.samples);
    for (name, figures) in &r.per_category {
        assert!(name.parse::<Category>().is_ok(), "{name}");
        assert!(figures.held_out_variant.is_some(), "{name}");
    }
    let deletion: usize = r.per_category.values().map(|c| c.deletion_samples).sum();
    assert_eq!(deletion, r.deletion_samples);
}
