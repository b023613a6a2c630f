//! End-to-end tests of `meshpad sketch`.

use std::path::PathBuf;
use std::process::{Command, Output};

use meshpad_sketch::{ImageLimits, StrokeSet};

/// A unit cube, quads (the importer triangulates: 12 faces).
const CUBE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("meshpad-sketch-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn meshpad(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args(args)
        .output()
        .unwrap()
}

fn cube(dir: &std::path::Path) -> String {
    let path = dir.join("cube.obj");
    std::fs::write(&path, CUBE_OBJ).unwrap();
    path.display().to_string()
}

fn read(path: &std::path::Path, size: u32) -> StrokeSet {
    StrokeSet::from_png(&std::fs::read(path).unwrap(), size, &ImageLimits::default()).unwrap()
}

fn fails(args: &[&str]) -> String {
    let out = meshpad(args);
    assert_eq!(out.status.code(), Some(2), "meshpad {args:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn named_view_writes_a_sketch() {
    let dir = scratch("view");
    let mesh = cube(&dir);
    let png = dir.join("s.png");
    let out = meshpad(&[
        "sketch",
        &mesh,
        "--view",
        "top-front",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let info: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(info["size"], 128);
    assert_eq!(info["elevation"], 30.0);
    let s = read(&png, 128);
    // A cube from above the front: outline plus the front/top crease, all black.
    assert!(s.keep.count() > 150, "{}", s.keep.count());
    assert!(s.edit.is_empty());
}

#[test]
fn azimuth_elevation_size_and_edit_faces() {
    let dir = scratch("angles");
    let mesh = cube(&dir);
    let png = dir.join("s.png");
    let p = png.to_str().unwrap();
    let out = meshpad(&[
        "sketch",
        &mesh,
        "--azimuth",
        "-30",
        "--elevation",
        "20",
        "--size",
        "200",
        "--edit-faces",
        "0-1",
        "-o",
        p,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = read(&png, 200);
    assert!(s.keep.count() > 200);
    // Faces 0-1 (the -z side) are hidden from the front: red only where their outline
    // touches the visible silhouette, if at all; the +z side (faces 2-3) is visible.
    let out = meshpad(&[
        "sketch",
        &mesh,
        "--azimuth",
        "-30",
        "--elevation",
        "20",
        "--size",
        "200",
        "--edit-faces",
        "2,3",
        "-o",
        p,
    ]);
    assert!(out.status.success());
    assert!(read(&png, 200).edit.count() > 100);
}

#[test]
fn auto_renderer_always_produces_a_sketch() {
    let dir = scratch("auto");
    let mesh = cube(&dir);
    let png = dir.join("s.png");
    let out = meshpad(&[
        "sketch",
        &mesh,
        "--view",
        "top-right",
        "--renderer",
        "auto",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(read(&png, 128).keep.count() > 100);
}

#[test]
fn bad_arguments_exit_2() {
    let dir = scratch("bad");
    let mesh = cube(&dir);
    let png = dir.join("s.png");
    let p = png.to_str().unwrap();
    fails(&["sketch", &mesh, "-o", p]);
    fails(&["sketch", &mesh, "--view", "bottom", "-o", p]);
    fails(&["sketch", &mesh, "--azimuth", "0", "-o", p]);
    let err = fails(&[
        "sketch",
        &mesh,
        "--azimuth",
        "0",
        "--elevation",
        "95",
        "-o",
        p,
    ]);
    assert!(err.contains("elevation"), "{err}");
    fails(&[
        "sketch",
        &mesh,
        "--view",
        "top-front",
        "--size",
        "0",
        "-o",
        p,
    ]);
    fails(&[
        "sketch",
        &mesh,
        "--view",
        "top-front",
        "--edit-faces",
        "5-99",
        "-o",
        p,
    ]);
    fails(&[
        "sketch",
        dir.join("missing.obj").to_str().unwrap(),
        "--view",
        "top-front",
        "-o",
        p,
    ]);
}
