//! Server reflection as third-party tools speak it: Python's `grpcio-reflection` (v1alpha, the
//! version older grpcurl releases and several GUI clients use too) and v1, against each of the
//! three service processes.

use std::process::Command;

use meshpad_e2e::{repo, Cluster, Flags};

/// What `tests/python/reflection_check.py` printed for `target`.
fn reflect(target: &str, service: Option<&str>) -> serde_json::Value {
    let mut cmd = Command::new("python3");
    cmd.arg(repo().join("tests/python/reflection_check.py"))
        .args(["--target", target.trim_start_matches("http://")]);
    if let Some(s) = service {
        cmd.args(["--service", s]);
    }
    let out = cmd.output().expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    // Exit 3: grpcio-reflection is missing (`pip install -r tests/requirements.txt`, which
    // .ci/run does): a failure here, not a skip.
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn names(v: &serde_json::Value) -> Vec<&str> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list: {v}"))
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect()
}

#[test]
fn grpcio_reflection_lists_every_service_and_the_orchestrators_methods() {
    let cluster = Cluster::start("reflection", Flags::default()).unwrap();
    for (url, own) in [
        (&cluster.orchestrator.url, "meshpad.v1.Orchestrator"),
        (&cluster.addition.url, "meshpad.v1.Addition"),
        (&cluster.deletion.url, "meshpad.v1.Deletion"),
    ] {
        let r = reflect(url, None);
        for version in ["v1alpha", "v1"] {
            let listed = names(&r[format!("{version}_services")]);
            for s in [own, "grpc.health.v1.Health"] {
                assert!(listed.contains(&s), "{version} on {url}: {listed:?}");
            }
            let reflection = format!("grpc.reflection.{version}.ServerReflection");
            assert!(
                listed.contains(&reflection.as_str()),
                "{version} on {url}: {listed:?}"
            );
        }
    }

    let r = reflect(&cluster.orchestrator.url, Some("meshpad.v1.Orchestrator"));
    let methods = r["methods"].as_array().unwrap();
    let method = |name: &str| {
        methods
            .iter()
            .find(|m| m["name"] == name)
            .unwrap_or_else(|| panic!("{name} not resolved: {methods:?}"))
    };
    for (name, input, output) in [
        ("Generate", "GenerateRequest", "EditResult"),
        ("Edit", "EditRequest", "EditResult"),
        ("Add", "AddRequest", "EditResult"),
        ("Delete", "DeleteRequest", "EditResult"),
        ("RenderSketch", "RenderSketchRequest", "Sketch"),
        ("Import", "ImportRequest", "ImportResponse"),
        ("ApplySequence", "SequenceStep", "SequenceResult"),
        ("GenerateStream", "GenerateRequest", "EditEvent"),
        ("EditStream", "EditRequest", "EditEvent"),
    ] {
        let m = method(name);
        assert_eq!(m["input"], format!("meshpad.v1.{input}"), "{m}");
        assert_eq!(m["output"], format!("meshpad.v1.{output}"), "{m}");
        assert_eq!(m["client_streaming"], name == "ApplySequence", "{m}");
        assert_eq!(
            m["server_streaming"],
            ["ApplySequence", "GenerateStream", "EditStream"].contains(&name),
            "{m}"
        );
    }
    assert_eq!(methods.len(), 9, "{methods:?}");
}
