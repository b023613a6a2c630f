//! `meshpad edit`, `add`, `delete` and `sequence` end to end with the shipped models: files
//! in, files out, the kept faces exactly as written; and exit 2 with one line for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use meshpad_mesh::io::{export_path, import_path, Limits};
use meshpad_mesh::{Mesh, Vec3};
use meshpad_sketch::{
    edge_map, shapes, Camera, CpuRenderer, ImageLimits, Renderer, StrokeSet, View,
};

const VIEW: &str = "top-front-left";

fn dir(name: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    root
}

fn meshpad(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The box chair scaled by 7 and moved by 100, written as OBJ.
fn far_chair(root: &Path) -> (PathBuf, Mesh) {
    let (v, f) = shapes::chair();
    let mesh = Mesh::new(
        v.into_iter()
            .map(|x| x * 7.0 + Vec3::splat(100.0))
            .collect(),
        f,
    )
    .unwrap();
    let path = root.join("chair.obj");
    export_path(&mesh, &path).unwrap();
    let read = import_path(&path, &Limits::default()).unwrap();
    (path, read)
}

/// `meshpad sketch` of `mesh` in [`VIEW`], as `old.png` in `root`.
fn sketch_of(root: &Path, mesh: &Path) -> PathBuf {
    let old = root.join("old.png");
    ok(&meshpad(&[
        "sketch",
        p(mesh),
        "--view",
        VIEW,
        "-o",
        p(&old),
    ]));
    old
}

fn read_strokes(path: &Path) -> StrokeSet {
    StrokeSet::from_png(&std::fs::read(path).unwrap(), 128, &ImageLimits::default()).unwrap()
}

fn write_strokes(path: &Path, s: &StrokeSet) {
    std::fs::write(path, s.to_png()).unwrap();
}

/// Clears every stroke above row `rows`.
fn erase_top(s: &StrokeSet, rows: u32) -> StrokeSet {
    let mut b = s.all();
    for y in 0..rows {
        for x in 0..b.width() {
            b.set(i64::from(x), i64::from(y), false);
        }
    }
    StrokeSet::keep_only(b)
}

fn armrest() -> meshpad_sketch::Bitmap {
    let mut shape = (Vec::new(), Vec::new());
    shapes::push_box(
        &mut shape,
        Vec3::new(0.25, 0.05, -0.3),
        Vec3::new(0.3, 0.25, 0.3),
    );
    let cam = Camera::view(View::TopFrontLeft);
    edge_map(&CpuRenderer.render(&shape.0, &shape.1, &cam, 128).unwrap())
}

/// Faces of `out` that are faces of `input` with bit-identical corners, in order.
fn kept_prefix(input: &Mesh, out: &Mesh, kept: usize, removed: &[u64]) {
    let kept_in: Vec<_> = input
        .faces()
        .iter()
        .enumerate()
        .filter(|(i, _)| !removed.contains(&(*i as u64)))
        .map(|(_, f)| *f)
        .collect();
    assert_eq!(kept_in.len(), kept);
    for (a, b) in kept_in.iter().zip(out.faces()) {
        for k in 0..3 {
            assert_eq!(
                input.vertices()[a[k] as usize].to_array().map(f32::to_bits),
                out.vertices()[b[k] as usize].to_array().map(f32::to_bits)
            );
        }
    }
}

#[test]
fn edit_add_delete_and_sequence_on_files() {
    let root = dir("edit-cli");
    let (chair, mesh) = far_chair(&root);
    let old = sketch_of(&root, &chair);
    let erased = root.join("erased.png");
    write_strokes(&erased, &erase_top(&read_strokes(&old), 50));

    // Erase: faces removed, none added, the rest exactly as in the file: each kept face's
    // corners keep their positions through the GLB (split per face for flat normals, welded
    // again on reading).
    let out = root.join("out.glb");
    let s1 = root.join("s1.png");
    let json = ok(&meshpad(&[
        "edit",
        p(&chair),
        "--view",
        VIEW,
        "--old",
        p(&old),
        "--new",
        p(&erased),
        "-o",
        p(&out),
        "--sketch-out",
        p(&s1),
        "--candidates",
        "2",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let removed: Vec<u64> = v["removed_faces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert!(!removed.is_empty(), "{json}");
    assert_eq!(v["stats"]["faces_added"], 0);
    assert!(v["timings_ms"]
        .as_array()
        .unwrap()
        .iter()
        .any(|s| s["name"] == "deletion"));
    let edited = import_path(&out, &Limits::default()).unwrap();
    assert_eq!(edited.faces().len(), mesh.faces().len() - removed.len());
    kept_prefix(&mesh, &edited, edited.faces().len(), &removed);
    assert!(s1.is_file());

    // Add with an explicit split: black kept, red new.
    let split = root.join("split.png");
    let keep = read_strokes(&s1).all();
    write_strokes(
        &split,
        &StrokeSet {
            edit: armrest().and_not(&keep).unwrap(),
            keep,
        },
    );
    let added = root.join("added.glb");
    let line = ok(&meshpad(&[
        "add",
        p(&out),
        p(&split),
        "--view",
        VIEW,
        "-o",
        p(&added),
        "--candidates",
        "2",
    ]));
    assert_eq!(line.lines().count(), 1, "{line}");
    let after = import_path(&added, &Limits::default()).unwrap();
    assert!(after.faces().len() > edited.faces().len());
    kept_prefix(&edited, &after, edited.faces().len(), &[]);

    // Delete with an explicit split: everything red.
    let all_red = root.join("red.png");
    write_strokes(
        &all_red,
        &StrokeSet {
            keep: meshpad_sketch::Bitmap::new(128, 128),
            edit: read_strokes(&old).all(),
        },
    );
    let deleted = root.join("deleted.stl");
    ok(&meshpad(&[
        "delete",
        p(&chair),
        p(&all_red),
        "--view",
        VIEW,
        "-o",
        p(&deleted),
    ]));

    // A sequence of the erase and the addition gives the same meshes as the single edits.
    let drawn = root.join("drawn.png");
    write_strokes(
        &drawn,
        &StrokeSet::keep_only(keep_strokes_plus_armrest(&s1)),
    );
    let single2 = root.join("single2.glb");
    ok(&meshpad(&[
        "edit",
        p(&out),
        "--view",
        VIEW,
        "--old",
        p(&s1),
        "--new",
        p(&drawn),
        "-o",
        p(&single2),
        "--candidates",
        "2",
        "--seed",
        "1",
    ]));
    let manifest = root.join("seq.json");
    std::fs::write(
        &manifest,
        serde_json::json!({
            "mesh": "chair.obj",
            "view": VIEW,
            "steps": [
                { "op": "edit", "old": "old.png", "new": "erased.png", "candidates": 2, "seed": 0 },
                { "op": "edit", "new": "drawn.png", "candidates": 2, "seed": 1 }
            ]
        })
        .to_string(),
    )
    .unwrap();
    let seq = root.join("seq");
    ok(&meshpad(&[
        "sequence",
        p(&manifest),
        "--out",
        p(&seq),
        "--format",
        "glb",
    ]));
    assert_eq!(
        std::fs::read(seq.join("step-00.glb")).unwrap(),
        std::fs::read(&out).unwrap()
    );
    assert_eq!(
        std::fs::read(seq.join("step-01.glb")).unwrap(),
        std::fs::read(&single2).unwrap()
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seq.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"].as_array().unwrap().len(), 2);
}

fn keep_strokes_plus_armrest(sketch: &Path) -> meshpad_sketch::Bitmap {
    read_strokes(sketch).all().or(&armrest()).unwrap()
}

fn fails(o: &Output, needle: &str) {
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(needle), "{needle:?} not in {err}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let root = dir("edit-cli-errors");
    let (chair, _) = far_chair(&root);
    let old = sketch_of(&root, &chair);
    let out = root.join("out.obj");
    let edit = |mesh: &Path, old: &Path, new: &Path, view: &str| {
        meshpad(&[
            "edit",
            p(mesh),
            "--view",
            view,
            "--old",
            p(old),
            "--new",
            p(new),
            "-o",
            p(&out),
        ])
    };
    let write = |name: &str, text: &[u8]| {
        let f = root.join(name);
        std::fs::write(&f, text).unwrap();
        f
    };
    let nan = write("nan.obj", b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n");
    fails(&edit(&nan, &old, &old, VIEW), "nan.obj");
    let range = write("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n");
    fails(&edit(&range, &old, &old, VIEW), "range.obj");
    let flat = write("flat.obj", b"v 0 0 0\nv 1 0 0\nv 0.5 0 0\nf 1 2 3\n");
    fails(&edit(&flat, &old, &old, VIEW), "degenerate");
    fails(
        &meshpad(&["import", p(&flat), "-o", p(&root.join("x.glb"))]),
        "degenerate",
    );
    let broken = write("broken.png", b"\x89PNG\r\n\x1a\nnot really");
    fails(&edit(&chair, &old, &broken, VIEW), "broken.png");
    // A PNG header declaring 100000 x 100000 pixels: refused before decoding.
    let mut bomb = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR".to_vec();
    bomb.extend_from_slice(&100_000u32.to_be_bytes());
    bomb.extend_from_slice(&100_000u32.to_be_bytes());
    bomb.extend_from_slice(&[8, 2, 0, 0, 0, 0, 0, 0, 0]);
    let bomb = write("bomb.png", &bomb);
    fails(&edit(&chair, &old, &bomb, VIEW), "bomb.png");
    fails(&edit(&chair, &old, &old, "120,10"), "--view");
    fails(&edit(&chair, &old, &old, "0,75"), "--view");
    let blank = root.join("blank.png");
    write_strokes(
        &blank,
        &StrokeSet::keep_only(meshpad_sketch::Bitmap::new(64, 64)),
    );
    fails(
        &meshpad(&["generate", p(&blank), "--view", VIEW, "-o", p(&out)]),
        "no strokes",
    );
    assert!(!out.exists());
}

/// The seat and backrest (moved off the unit cube) as GLB, which keeps vertex and face order,
/// with the sketch of its backrest erased: the backrest's strokes red, the seat's black, split
/// by the faces they come from as the training data splits them.
fn seat_and_backrest(root: &Path) -> (PathBuf, Mesh, PathBuf) {
    let (v, f) = shapes::seat_and_backrest();
    let mesh = Mesh::new(
        v.into_iter()
            .map(|x| x * 3.0 + Vec3::splat(-20.0))
            .collect(),
        f,
    )
    .unwrap();
    let path = root.join("seat-back.glb");
    export_path(&mesh, &path).unwrap();
    let read = import_path(&path, &Limits::default()).unwrap();
    let norm = read.normalized();
    let cam = Camera::view(View::TopFrontLeft);
    let buffers = CpuRenderer
        .render(norm.vertices(), norm.faces(), &cam, 128)
        .unwrap();
    let backrest: Vec<bool> = (0..read.faces().len()).map(|i| i >= 12).collect();
    let split = meshpad_sketch::split_strokes(&edge_map(&buffers), &buffers, &backrest);
    assert!(split.edit.count() > 0 && split.keep.count() > 0);
    let png = root.join("erase-backrest.png");
    write_strokes(&png, &split);
    (path, read, png)
}

#[test]
fn erasing_the_backrest_removes_it_and_keeps_the_seat_bit_for_bit() {
    let root = dir("erase-backrest-cli");
    let (mesh_path, mesh, png) = seat_and_backrest(&root);
    let delete = |rule: &str, out: &Path| -> Vec<u64> {
        let json = ok(&meshpad(&[
            "delete",
            p(&mesh_path),
            p(&png),
            "--view",
            VIEW,
            "-o",
            p(out),
            "--deletion-rule",
            rule,
            "--json",
        ]));
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        let mut removed: Vec<u64> = v["removed_faces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect();
        removed.sort_unstable();
        removed
    };
    let out = root.join("part.glb");
    let removed = delete("part", &out);
    assert_eq!(
        removed,
        (12..24).collect::<Vec<u64>>(),
        "the backrest, nothing else"
    );
    let kept = import_path(&out, &Limits::default()).unwrap();
    assert_eq!(kept.faces().len(), 12);
    kept_prefix(&mesh, &kept, 12, &removed);

    // Eq. 1 runs too, and takes the backrest with it.
    let removed = delete("vertex", &root.join("vertex.glb"));
    assert!((12..24).all(|f| removed.contains(&f)), "{removed:?}");

    let o = meshpad(&[
        "delete",
        p(&mesh_path),
        p(&png),
        "--view",
        VIEW,
        "-o",
        p(&root.join("x.glb")),
        "--deletion-rule",
        "edge",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("deletion-rule"));
}
