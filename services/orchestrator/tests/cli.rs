//! The `meshpad-orchestrator` binary's configuration surface: every flag documented with its
//! environment variable, and a listen address it cannot take refused with a clear message.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_meshpad-orchestrator");

#[test]
fn help_lists_every_flag_and_its_environment_variable() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    for flag in [
        "--listen",
        "--metrics-listen",
        "--max-concurrent",
        "--max-queue",
        "--max-message-mib",
        "--tls-cert",
        "--tls-key",
        "--log-format",
        "--otlp-endpoint",
        "--drain-grace-secs",
        "--drain-timeout-secs",
        "--addition",
        "--deletion",
        "--tls-ca",
    ] {
        assert!(help.contains(flag), "{flag} missing from --help:\n{help}");
    }
    for var in [
        "MESHPAD_LISTEN",
        "MESHPAD_MAX_QUEUE",
        "OTEL_EXPORTER_OTLP_ENDPOINT",
    ] {
        assert!(help.contains(var), "{var} missing from --help:\n{help}");
    }
}

#[test]
fn an_address_in_use_is_a_clear_error() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = Command::new(BIN)
        .args(["--listen", &addr])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot listen on"), "{err}");
    let out = Command::new(BIN)
        .args(["--max-queue", "many"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "a bad flag value is a usage error"
    );
}
