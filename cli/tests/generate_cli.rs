//! `meshpad generate` end to end with random-init models: a sketch PNG in, a mesh file out,
//! one summary line; and clear errors for bad views and missing models.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use meshpad_mesh::io::{import_path, Limits};
use meshpad_sketch::{edge_map, shapes, Camera, CpuRenderer, Renderer, StrokeSet, View};

fn setup(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&root);
    let models = root.join("models");
    meshpad_eval::models::write_random_models(&models, 9, true).unwrap();
    // A user-style sketch: black strokes, larger than the model's input.
    let (vertices, faces) = shapes::chair();
    let buffers = CpuRenderer
        .render(&vertices, &faces, &Camera::view(View::TopFront), 256)
        .unwrap();
    let png = root.join("chair.png");
    std::fs::write(&png, StrokeSet::keep_only(edge_map(&buffers)).to_png()).unwrap();
    (root, models, png)
}

fn generate(png: &Path, out: &Path, models: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .arg("generate")
        .arg(png)
        .arg("-o")
        .arg(out)
        .arg("--models")
        .arg(models)
        .args(["--candidates", "2", "--threads", "2"])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn generates_a_mesh_from_a_sketch() {
    let (root, models, png) = setup("generate-cli-ok");
    for (out, view) in [("out.obj", "top-front"), ("out.glb", "-30,20")] {
        let out = root.join(out);
        let o = generate(&png, &out, &models, &["--view", view, "--seed", "1"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let line = String::from_utf8_lossy(&o.stdout);
        assert_eq!(line.lines().count(), 1, "{line}");
        assert!(line.contains("faces"), "{line}");
        let mesh = import_path(&out, &Limits::default()).unwrap();
        assert!(!mesh.is_empty());
    }
}

#[test]
fn same_seed_same_mesh() {
    let (root, models, png) = setup("generate-cli-seed");
    let (a, b) = (root.join("a.obj"), root.join("b.obj"));
    for out in [&a, &b] {
        let o = generate(&png, out, &models, &["--view", "top-left", "--seed", "7"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
}

#[test]
fn bad_view_and_missing_models_fail_with_a_message() {
    let (root, models, png) = setup("generate-cli-errors");
    let out = root.join("x.obj");
    let o = generate(&png, &out, &models, &["--view", "sideways"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--view"));
    let o = generate(&png, &out, &models, &["--view", "0,95"]);
    assert_eq!(o.status.code(), Some(2));
    let o = generate(&png, &out, &root.join("none"), &["--view", "top-front"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no model in"));
    assert!(!out.exists());
}
