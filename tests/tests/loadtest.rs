//! `meshpad-loadtest` against the three services as processes: a closed-loop run bounded by
//! count and an open-loop run bounded by rate and duration, each through its JSON report.
//! Nothing here asserts a time: only counts and the order of the percentiles.

use std::process::Command;

use meshpad_e2e::{binary, Cluster, Flags};
use serde_json::Value as Json;

/// The last `n` lines of `log`.
fn tail(log: &str, n: usize) -> String {
    let lines: Vec<&str> = log.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs the load generator with `args` against the cluster; its JSON report.
fn loadtest(c: &Cluster, args: &[&str]) -> Json {
    let out = Command::new(binary("meshpad-loadtest").unwrap())
        .args([
            "--target",
            &c.orchestrator.url,
            "--max-faces",
            "60",
            "--json",
        ])
        // Generous: a busy test machine should slow the requests, not fail them.
        .args(["--deadline-ms", "120000"])
        .args(args)
        .output()
        .expect("meshpad-loadtest runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{args:?}: {}\n{stderr}\norchestrator log:\n{}\naddition log:\n{}",
        out.status,
        tail(&c.orchestrator.log(), 20),
        tail(&c.addition.log(), 20)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON ({e}):\n{stdout}\n{stderr}"))
}

/// A number in the report.
fn num(j: &Json, key: &str) -> f64 {
    j[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {j}"))
}

/// `requests == ok + sum(errors)` for the whole report or one operation; the request count.
fn assert_counts_add_up(j: &Json, what: &str) -> f64 {
    let requests = num(j, "requests");
    let errors: f64 = j["errors"]
        .as_object()
        .expect("errors is an object")
        .values()
        .map(|v| v.as_f64().expect("a count"))
        .sum();
    assert_eq!(requests, num(j, "ok") + errors, "{what}: {j}");
    requests
}

/// p50 <= p95 <= p99 <= max.
fn assert_percentiles_ordered(j: &Json, what: &str) {
    let q: Vec<f64> = ["p50_ms", "p95_ms", "p99_ms", "max_ms"]
        .iter()
        .map(|k| num(j, k))
        .collect();
    assert!(q.windows(2).all(|w| w[0] <= w[1]), "{what}: {q:?}");
    assert!(q[0] > 0.0, "{what}: {q:?}");
}

#[test]
fn closed_and_open_loop_runs_report_every_request() {
    let c = Cluster::start("loadtest", Flags::default()).unwrap();

    let j = loadtest(
        &c,
        &[
            "--requests",
            "6",
            "--concurrency",
            "2",
            "--mix",
            "generate=1,edit=1,render=1",
        ],
    );
    assert_eq!(j["mode"], "closed-loop");
    assert_eq!(num(&j, "concurrency"), 2.0);
    assert_eq!(assert_counts_add_up(&j, "closed-loop"), 6.0);
    assert!(num(&j, "ok") > 0.0, "{j}");
    assert!(num(&j, "throughput_rps") > 0.0 && num(&j, "duration_s") > 0.0);
    assert_percentiles_ordered(&j, "closed-loop");
    let ops = j["operations"].as_object().expect("operations");
    assert_eq!(
        ops.keys().map(String::as_str).collect::<Vec<_>>(),
        ["edit", "generate", "render"]
    );
    let mut total = 0.0;
    for (name, op) in ops {
        total += assert_counts_add_up(op, name);
        // The mix is interleaved evenly: 6 requests at 1:1:1 are 2 of each.
        assert_eq!(num(op, "requests"), 2.0, "{name}: {op}");
        assert_percentiles_ordered(op, name);
    }
    assert_eq!(total, 6.0);

    // Open-loop: 4 requests a second for 1.5 s are 6 requests, whenever they are answered.
    let j = loadtest(
        &c,
        &[
            "--rate",
            "4",
            "--duration",
            "1.5",
            "--mix",
            "render=2,edit=1",
        ],
    );
    assert_eq!(j["mode"], "open-loop");
    assert_eq!(assert_counts_add_up(&j, "open-loop"), 6.0);
    assert!(num(&j, "ok") > 0.0, "{j}");
    assert_percentiles_ordered(&j, "open-loop");
    let ops = j["operations"].as_object().expect("operations");
    assert_eq!(
        ops.keys().map(String::as_str).collect::<Vec<_>>(),
        ["edit", "render"]
    );
    assert_eq!(num(&ops["render"], "requests"), 4.0);
    assert_eq!(num(&ops["edit"], "requests"), 2.0);
    for (name, op) in ops {
        assert_counts_add_up(op, name);
        assert_percentiles_ordered(op, name);
    }
}
