//! Every glTF file the `meshpad` command and the services write passes the Khronos
//! glTF-Validator (the npm package `gltf-validator`, run by `tests/gltf-validator/validate.mjs`)
//! with no error, warning or info: files from generate, edit and import, with and without
//! `--uv`, GLB and glTF, the orchestrator's GLB bytes, and the empty mesh's file. Each carries
//! normals and a material, and texture coordinates exactly when asked for.
//!
//! `.ci/run` installs the validator (`npm ci --prefix tests/gltf-validator`). Without it (or
//! without node) the tests say so and pass, unless `MESHPAD_REQUIRE_GLTF_VALIDATOR=1`, which
//! `.ci/run` sets.

use std::path::{Path, PathBuf};
use std::process::Command;

use meshpad_api::{convert, pb};
use meshpad_e2e::{binary, orchestrator, repo, runtime, Cluster, Flags};
use meshpad_mesh::io::export_bytes;
use meshpad_mesh::Mesh;
use meshpad_sketch::{Camera, View};

/// The validator's folder, or `None` (after saying why) where it is not installed and not
/// required.
fn validator() -> Option<PathBuf> {
    let dir = repo().join("tests/gltf-validator");
    let installed = dir
        .join("node_modules/gltf-validator/package.json")
        .is_file();
    let node = Command::new("node").arg("--version").output();
    let why = match (&node, installed) {
        (Ok(o), true) if o.status.success() => return Some(dir),
        (Err(e), _) => format!("node does not run ({e})"),
        (Ok(o), _) if !o.status.success() => "node --version failed".to_owned(),
        _ => "gltf-validator is not installed (npm ci --prefix tests/gltf-validator)".to_owned(),
    };
    if std::env::var("MESHPAD_REQUIRE_GLTF_VALIDATOR").as_deref() == Ok("1") {
        panic!("MESHPAD_REQUIRE_GLTF_VALIDATOR=1 but {why}");
    }
    eprintln!("skipping the glTF validation: {why}");
    None
}

/// What the validator said about one file: its JSON line.
fn validate(dir: &Path, files: &[PathBuf]) -> Vec<serde_json::Value> {
    let out = Command::new("node")
        .arg(dir.join("validate.mjs"))
        .args(files)
        .output()
        .expect("node runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reports: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(reports.len(), files.len(), "{stdout}");
    reports
}

/// No error, warning or info, and the attributes and material a game engine needs: position
/// and normal, plus texture coordinates when `uv`.
fn assert_clean(report: &serde_json::Value, uv: bool) {
    for count in ["errors", "warnings", "infos"] {
        assert_eq!(report[count], 0, "{count}: {report:#}");
    }
    let info = &report["info"];
    assert_eq!(info["materialCount"], 1, "{report:#}");
    assert_eq!(info["drawCallCount"], 1, "{report:#}");
    assert_eq!(info["maxAttributes"], if uv { 3 } else { 2 }, "{report:#}");
}

fn meshpad(args: &[&str]) {
    let o = Command::new(binary("meshpad").unwrap())
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "meshpad {args:?}: exit {:?}: {}{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn strs(a: &[String]) -> Vec<&str> {
    a.iter().map(String::as_str).collect()
}

fn scratch(name: &str) -> PathBuf {
    let dir = repo().join("target/tmp/e2e").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn the_commands_files_pass_the_khronos_validator() {
    let Some(validator) = validator() else {
        return;
    };
    let dir = scratch("gltf-cli");
    let p = |name: &str| dir.join(name).display().to_string();
    let run = [
        "--view",
        "top-front-left",
        "--seed",
        "1",
        "--candidates",
        "1",
        "--max-faces",
        "200",
        "--threads",
        "1",
    ];
    let with = |mut a: Vec<String>, more: &[&str]| {
        a.extend(more.iter().map(|s| s.to_string()));
        a
    };
    let mut files = Vec::new();
    for (name, uv) in [
        ("gen.glb", false),
        ("gen-uv.glb", true),
        ("gen.gltf", false),
    ] {
        let mut a = vec!["generate".to_owned(), "examples/sketches/chair.png".into()];
        a.extend(["-o".into(), p(name), "--sketch-out".into(), p("gen.png")]);
        a = with(a, &run);
        if uv {
            a.push("--uv".into());
        }
        meshpad(&strs(&a));
        files.push((name, uv));
    }
    // Edits of the generated GLB (read back welded), erasing and drawing at once.
    for (name, uv) in [("edit.glb", false), ("edit-uv.glb", true)] {
        let mut a: Vec<String> = ["edit", &p("gen.glb"), "--old", &p("gen.png")]
            .map(str::to_owned)
            .into();
        a.extend(["--new".into(), "examples/sketches/table.png".into()]);
        a.extend(["-o".into(), p(name)]);
        a = with(a, &run);
        if uv {
            a.push("--uv".into());
        }
        meshpad(&strs(&a));
        files.push((name, uv));
    }
    let assimp = Path::new("/usr/share/assimp/models");
    for (input, name, uv) in [
        ("PLY/cube.ply", "cube.glb", false),
        ("PLY/cube.ply", "cube-uv.glb", true),
        ("OBJ/spider.obj", "spider.glb", false),
        ("OBJ/spider.obj", "spider-uv.gltf", true),
    ] {
        let input = assimp.join(input).display().to_string();
        let mut a = vec!["import", &input, "-o"];
        let out = p(name);
        a.push(&out);
        if uv {
            a.push("--uv");
        }
        meshpad(&a);
        files.push((name, uv));
    }
    let paths: Vec<PathBuf> = files.iter().map(|(n, _)| dir.join(n)).collect();
    for ((name, uv), report) in files.iter().zip(validate(&validator, &paths)) {
        assert!(report["file"].as_str().unwrap().ends_with(name));
        assert_clean(&report, *uv);
    }

    // The file of an empty mesh (an edit may delete every face): an asset and nothing else.
    let empty = dir.join("empty.glb");
    std::fs::write(&empty, export_bytes(&Mesh::default(), "glb").unwrap()).unwrap();
    let report = &validate(&validator, &[empty])[0];
    for count in ["errors", "warnings", "infos"] {
        assert_eq!(report[count], 0, "{count}: {report:#}");
    }
}

#[test]
fn the_orchestrators_glb_passes_the_khronos_validator() {
    let Some(validator) = validator() else {
        return;
    };
    let dir = scratch("gltf-services");
    let cluster = Cluster::start("gltf-services", Flags::default()).unwrap();
    let rt = runtime();
    let (generated, edited) = rt.block_on(async {
        let mut c = orchestrator(&cluster.orchestrator.url).await.unwrap();
        let view = Some(convert::view(&Camera::view(View::TopFrontLeft)));
        let output = Some(pb::OutputOptions {
            frame: pb::Frame::Client as i32,
            glb: true,
        });
        let sampling = Some(pb::Sampling {
            seed: 2,
            candidates: Some(1),
            max_faces: Some(200),
            ..Default::default()
        });
        let g = c
            .generate(pb::GenerateRequest {
                sketch: Some(pb::Sketch {
                    png: std::fs::read(repo().join("examples/sketches/chair.png")).unwrap(),
                    view,
                    kind: pb::SketchKind::Drawing as i32,
                }),
                sampling,
                output,
            })
            .await
            .unwrap()
            .into_inner();
        let e = c
            .edit(pb::EditRequest {
                mesh: g.mesh.clone(),
                view,
                old_sketch: g.sketch.clone().unwrap().png,
                new_sketch: std::fs::read(repo().join("examples/sketches/table.png")).unwrap(),
                sampling,
                output,
                deletion_rule: None,
            })
            .await
            .unwrap()
            .into_inner();
        (g, e)
    });
    let mut paths = Vec::new();
    for (name, r) in [("generate.glb", &generated), ("edit.glb", &edited)] {
        assert!(r.mesh.as_ref().is_some_and(|m| !m.indices.is_empty()));
        let path = dir.join(name);
        std::fs::write(&path, &r.glb).unwrap();
        paths.push(path);
    }
    for report in validate(&validator, &paths) {
        assert_clean(&report, false);
    }
}
