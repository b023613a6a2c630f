//! `meshpad dataset` end to end: shards and manifest on disk, the card, and exit code 2 with a
//! one-line message on bad input.

use std::path::PathBuf;
use std::process::Command;

fn meshpad() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshpad"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("meshpad-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn dataset_writes_shards_and_a_manifest() {
    let dir = temp_dir("dataset");
    let out = meshpad()
        .args(["dataset", "--split", "val", "--count", "12", "--seed", "3"])
        .args(["--shard-size", "5", "--threads", "2", "--out"])
        .arg(&dir)
        .output()
        .expect("run meshpad");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("manifest.json")).expect("manifest"),
    )
    .expect("json");
    assert_eq!(manifest["split"], "val");
    assert_eq!(manifest["count"], 12);
    assert_eq!(manifest["seed"], 3);
    let shards = manifest["shards"].as_array().expect("shards");
    assert_eq!(shards.len(), 3);
    for s in shards {
        let file = s["file"].as_str().expect("file name");
        assert!(dir.join(file).is_file(), "{file} missing");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("samples/s"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dataset_card_writes_markdown_and_picture() {
    let dir = temp_dir("card");
    let out = meshpad()
        .args(["dataset", "--card", "--count", "20", "--out"])
        .arg(&dir)
        .output()
        .expect("run meshpad");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(dir.join("CARD.md")).expect("card");
    assert!(md.contains("| chair |"), "{md}");
    assert!(md.contains("Face-count histogram"));
    let png = std::fs::read(dir.join("card.png")).expect("picture");
    assert_eq!(&png[1..4], b"PNG");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_exit_2_with_one_line() {
    let dir = temp_dir("bad");
    for args in [
        vec!["dataset", "--split", "holdout", "--count", "1"],
        vec!["dataset", "--count", "1", "--scratch-fraction", "2"],
        vec!["dataset", "--count", "1", "--shard-size", "0"],
    ] {
        let out = meshpad()
            .args(&args)
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("run meshpad");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.trim().is_empty(), "{args:?}: no message");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    assert!(!dir.join("manifest.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
