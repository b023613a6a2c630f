//! `meshpad eval` end to end: a few test samples with random-init models in a temporary
//! directory (and with the shipped models when `models/` has them), checking the report's
//! structure, the files and that every output mesh written is valid. No quality thresholds.

use std::path::{Path, PathBuf};
use std::process::Command;

use meshpad_mesh::io::{import_path, Limits};

const KEYS: &[&str] = &[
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
    "settings",
    "topology",
    "per_sample",
    "editing",
];

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs `meshpad eval --limit 3` on `models`, checks everything but quality, returns the JSON.
fn run_eval(models: &Path, out: &Path) -> serde_json::Value {
    let output = Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args([
            "eval",
            "--split",
            "test",
            "--json",
            "--limit",
            "3",
            "--candidates",
            "2",
        ])
        .args(["--retrieval-size", "24", "--threads", "2", "--quiet"])
        .arg("--models")
        .arg(models)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    for key in KEYS {
        assert!(json.get(key).is_some(), "report lacks {key}");
    }
    assert_eq!(json["samples"], 3);
    for file in ["report.json", "report.md", "gallery.png"] {
        assert!(out.join(file).is_file(), "{file} not written");
    }
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(on_disk, json);
    for topo in ["test_data", "outputs", "retrieval"] {
        for stat in [
            "faces",
            "components",
            "non_manifold_edges_pct",
            "self_intersections",
        ] {
            assert!(
                json["topology"][topo].get(stat).is_some(),
                "topology.{topo}.{stat}"
            );
        }
    }
    let records = json["per_sample"].as_array().unwrap();
    assert_eq!(records.len(), 3);
    for r in records.iter().chain(json["editing"].as_array().unwrap()) {
        let valid = r["valid"].as_bool().unwrap();
        assert_eq!(valid, r["mesh_file"].is_string(), "{r}");
        if let Some(file) = r["mesh_file"].as_str() {
            let mesh = import_path(&out.join(file), &Limits::default()).unwrap();
            assert!(
                !mesh.is_empty() && mesh.area() > 0.0,
                "{file} is not a valid mesh"
            );
        }
    }
    json
}

#[test]
fn eval_with_random_models_writes_a_complete_report() {
    let root = tmp("eval-cli-random");
    let models = root.join("models");
    meshpad_eval::models::write_random_models(&models, 5, true).unwrap();
    let json = run_eval(&models, &root.join("report"));
    assert_eq!(json["retrieval_size"], 24);
    assert_eq!(json["settings"]["candidates"], 2);
}

#[test]
fn eval_with_the_shipped_models() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    if !meshpad_eval::models::models_present(&models) {
        eprintln!("no shipped models in {}; skipped", models.display());
        return;
    }
    let json = run_eval(&models, &tmp("eval-cli-shipped").join("report"));
    // A shipped model must decode every one of these samples to a mesh.
    for r in json["per_sample"].as_array().unwrap() {
        assert_eq!(r["valid"], true, "{r}");
    }
}

#[test]
fn eval_without_models_fails_clearly() {
    let root = tmp("eval-cli-missing");
    let output = Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args(["eval", "--limit", "1", "--quiet", "--models"])
        .arg(root.join("nothing-here"))
        .arg("--out")
        .arg(root.join("report"))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("no model in"), "{err}");
}
