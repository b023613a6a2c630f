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

#[test]
fn bench_compares_isas_side_by_side_and_names_the_one_it_ran() {
    let cwd = std::env::temp_dir().join(format!("meshpad-bench-isa-{}", std::process::id()));
    std::fs::create_dir_all(&cwd).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_meshpad"))
        .args([
            "bench",
            "--json",
            "--threads",
            "1",
            "--tokens",
            "12",
            "--repeat",
            "1",
            "--contexts",
            "64",
            "--compare-isa",
            "scalar",
            "--compare-kv",
            "f32",
        ])
        .env("MESHPAD_CPU_ISA", "")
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
    let isa = v["isa"].as_str().expect("isa");
    assert!(v["backend"].as_str().unwrap().contains(isa), "{v}");
    assert_eq!(v["compare_backend"], "cpu-scalar x1 kv-f32");
    for key in [
        "batch8_vs_compare",
        "tokens_per_s_batch8_compare",
        "gemm_gflops_batch8",
    ] {
        assert!(v[key].as_f64().is_some_and(|x| x > 0.0), "{key}: {v}");
    }
    let ctx = &v["batch8_at_contexts"][0];
    assert_eq!(ctx["mean_position"], 64);
    assert!(ctx["vs_compare"].as_f64().is_some_and(|x| x > 0.0), "{v}");
}

#[test]
fn an_unknown_or_missing_cpu_isa_is_refused() {
    for (isa, says) in [("avx9000", "unknown CPU ISA"), ("sse2", "unknown CPU ISA")] {
        let out = Command::new(env!("CARGO_BIN_EXE_meshpad"))
            .args(["bench", "--json", "--tokens", "3"])
            .env("MESHPAD_CPU_ISA", isa)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{isa}: {err}");
        assert!(err.contains(says), "{isa}: {err}");
    }
}
