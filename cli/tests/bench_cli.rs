//! `meshpad bench --json` end to end on a random-init default-config model (run from an empty
//! directory, so no shipped model is found), with a short token count.

use std::process::Command;

#[test]
fn bench_json_has_the_issue_keys() {
    let cwd = std::env::temp_dir().join(format!("meshpad-bench-cli-{}", std::process::id()));
    std::fs::create_dir_all(&cwd).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args(["bench", "--json", "--threads", "1", "--tokens", "12"])
        .current_dir(&cwd)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&cwd);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert!(v["backend"].as_str().is_some_and(|b| b.starts_with("cpu-")));
    for key in [
        "tokens_per_s",
        "tokens_per_s_no_spec",
        "tokens_per_s_batch8",
        "prefill_ms",
        "deletion_ms",
    ] {
        let x = v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} missing: {v}"));
        assert!(x > 0.0, "{key} = {x}");
    }
    assert!(v.get("reference_tokens_per_s").is_none());
}

#[test]
fn bench_rejects_a_missing_model_with_exit_code_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args([
            "bench",
            "--json",
            "--model",
            "/nonexistent/model",
            "--tokens",
            "3",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("meshpad:"));
}
