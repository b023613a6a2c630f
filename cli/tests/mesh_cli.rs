//! End-to-end tests of the mesh subcommands: import, stats, tokenize, detokenize, chamfer,
//! render.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const CUBE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

/// A fresh scratch folder per test (no tempfile dependency in this crate).
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("meshpad-cli-{}-{name}", std::process::id()));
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

fn ok(args: &[&str]) -> String {
    let out = meshpad(args);
    assert!(
        out.status.success(),
        "meshpad {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Asserts exit code 2 with exactly one line on stderr.
fn fails(args: &[&str]) -> String {
    let out = meshpad(args);
    assert_eq!(out.status.code(), Some(2), "meshpad {args:?}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn cube(dir: &Path) -> PathBuf {
    let p = dir.join("cube.obj");
    std::fs::write(&p, CUBE_OBJ).unwrap();
    p
}

#[test]
fn help_for_every_mesh_subcommand() {
    for cmd in [
        "import",
        "stats",
        "tokenize",
        "detokenize",
        "chamfer",
        "render",
    ] {
        let out = ok(&[cmd, "--help"]);
        assert!(out.contains("Usage"), "{cmd}: {out}");
    }
}

#[test]
fn stats_json_of_a_cube() {
    let dir = scratch("stats");
    let out = ok(&["stats", s(&cube(&dir)), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["faces"], 12);
    assert_eq!(v["vertices"], 8);
    assert_eq!(v["components"], 1);
    assert_eq!(v["non_manifold_edges_pct"], 0.0);
    assert_eq!(v["self_intersections"], 0);
}

#[test]
fn import_tokenize_detokenize_chamfer_round_trip() {
    let dir = scratch("roundtrip");
    let input = cube(&dir);
    let glb = dir.join("cube.glb");
    ok(&["import", s(&input), "-o", s(&glb)]);
    // The imported file is normalised: its stats are unchanged.
    let v: serde_json::Value = serde_json::from_str(&ok(&["stats", s(&glb), "--json"])).unwrap();
    assert_eq!(v["faces"], 12);

    let tok = ok(&["tokenize", s(&glb), "--json"]);
    let t: serde_json::Value = serde_json::from_str(&tok).unwrap();
    assert_eq!(t["layout"], "amt-v1");
    assert_eq!(t["faces"], 12);
    let tokens_path = dir.join("tokens.json");
    std::fs::write(&tokens_path, &tok).unwrap();
    let back = dir.join("back.obj");
    ok(&["detokenize", s(&tokens_path), "-o", s(&back)]);

    let c = ok(&[
        "chamfer",
        s(&input),
        s(&back),
        "--json",
        "--samples",
        "2000",
    ]);
    let c: serde_json::Value = serde_json::from_str(&c).unwrap();
    let d = c["chamfer_1e3"].as_f64().unwrap();
    // A unit cube survives quantization exactly (after renormalisation): distance ~0.
    assert!((0.0..0.5).contains(&d), "{d}");
    let p = ok(&[
        "chamfer",
        s(&input),
        s(&back),
        "--points",
        "--samples",
        "2000",
    ]);
    let p: f64 = p.trim().parse().unwrap();
    // The sample-to-sample estimator has a floor of about 0.5 / sqrt(2000 / 6) * 1000.
    assert!(p > d, "{p} vs {d}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let dir = scratch("bad");
    let missing = dir.join("missing.obj");
    fails(&["stats", s(&missing), "--json"]);
    let cloud = dir.join("cloud.obj");
    std::fs::write(&cloud, "v 0 0 0\nv 1 0 0\n").unwrap();
    let err = fails(&["stats", s(&cloud)]);
    assert!(err.contains("point cloud"), "{err}");
    fails(&["import", s(&cube(&dir)), "-o", s(&dir.join("out.fbx"))]);
    let tokens = dir.join("t.json");
    std::fs::write(&tokens, "[3, 3, 3, 131]").unwrap();
    fails(&["detokenize", s(&tokens), "-o", s(&dir.join("o.obj"))]);
    std::fs::write(&tokens, r#"{"layout": "other", "tokens": []}"#).unwrap();
    fails(&["detokenize", s(&tokens), "-o", s(&dir.join("o.obj"))]);
    fails(&["chamfer", s(&cloud), s(&cloud), "--json"]);
}

#[test]
fn import_writes_gltf_and_obj_with_uvs_that_read_back_as_the_cube() {
    let dir = scratch("uv");
    let input = cube(&dir);
    for name in ["cube.gltf", "cube-uv.gltf", "cube-uv.glb", "cube-uv.obj"] {
        let out = dir.join(name);
        let mut args = vec!["import", s(&input), "-o", s(&out)];
        if name.contains("-uv") {
            args.push("--uv");
        }
        ok(&args);
        let v: serde_json::Value =
            serde_json::from_str(&ok(&["stats", s(&out), "--json"])).unwrap();
        // Split per face for flat normals in the file, welded again on reading: still a
        // closed cube.
        assert_eq!(v["faces"], 12, "{name}");
        assert_eq!(v["vertices"], 8, "{name}");
        assert_eq!(v["components"], 1, "{name}");
        assert_eq!(v["non_manifold_edges_pct"], 0.0, "{name}");
    }
    let obj = std::fs::read_to_string(dir.join("cube-uv.obj")).unwrap();
    assert_eq!(obj.lines().filter(|l| l.starts_with("vn ")).count(), 12);
    assert_eq!(obj.lines().filter(|l| l.starts_with("vt ")).count(), 36);
    // Texture coordinates need a format that carries them.
    let err = fails(&["import", s(&input), "-o", s(&dir.join("x.ply")), "--uv"]);
    assert!(err.contains(".glb, .gltf or .obj"), "{err}");
}

#[test]
fn render_writes_a_shaded_preview() {
    let dir = scratch("render");
    let input = cube(&dir);
    let png = dir.join("preview.png");
    let out = ok(&[
        "render",
        s(&input),
        "--view",
        "top-front-left",
        "--size",
        "96",
        "-o",
        s(&png),
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["faces"], 12);
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (96, 96));
    // Seen from above, the front and the left, the cube shows three faces, each one colour
    // (its normal), on white.
    let mut colours = std::collections::BTreeMap::new();
    for p in img.pixels().filter(|p| p.0 != [255, 255, 255]) {
        *colours.entry(p.0).or_insert(0usize) += 1;
    }
    let big: Vec<_> = colours.values().filter(|&&n| n > 200).collect();
    assert_eq!(big.len(), 3, "{colours:?}");
    // The corner pixels are background.
    assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);

    // An azimuth,elevation view works too; bad input is one line and exit 2.
    ok(&["render", s(&input), "--view", "-30,20", "-o", s(&png)]);
    fails(&["render", s(&input), "--view", "sideways", "-o", s(&png)]);
    fails(&[
        "render",
        s(&input),
        "--view",
        "top-left",
        "-o",
        s(&dir.join("p.jpg")),
    ]);
    fails(&[
        "render",
        s(&input),
        "--view",
        "top-left",
        "--size",
        "0",
        "-o",
        s(&png),
    ]);
    fails(&[
        "render",
        s(&dir.join("missing.obj")),
        "--view",
        "top-left",
        "-o",
        s(&png),
    ]);
}
