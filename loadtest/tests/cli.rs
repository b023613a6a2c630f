//! The `meshpad-loadtest` binary without a server: its flags, the loopback-only rule, and a
//! clear error when nothing listens at the target. (Runs against a real cluster are in the
//! end-to-end tests, `tests/tests/loadtest.rs`.)

use std::net::TcpListener;
use std::process::{Command, Output};

fn loadtest(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_meshpad-loadtest"))
        .args(args)
        .env_remove("MESHPAD_SERVER")
        .output()
        .expect("meshpad-loadtest runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_lists_every_flag() {
    let o = loadtest(&["--help"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let help = String::from_utf8(o.stdout).unwrap();
    for flag in [
        "--target",
        "--concurrency",
        "--duration",
        "--requests",
        "--mix",
        "--rate",
        "--seed",
        "--max-faces",
        "--candidates",
        "--deadline-ms",
        "--json",
        "MESHPAD_SERVER",
    ] {
        assert!(help.contains(flag), "--help does not list {flag}:\n{help}");
    }
}

#[test]
fn targets_off_this_machine_are_refused_without_connecting() {
    for target in [
        "http://192.0.2.1:50050",
        "http://example.com:1",
        "http://[2001:db8::1]:50050",
        "http://0.0.0.0:50050",
    ] {
        let o = loadtest(&["--target", target, "--requests", "1", "--json"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{target}: {err}");
        assert!(err.contains("loopback"), "{target}: {err}");
        assert!(!err.contains("cannot connect"), "{target}: {err}");
        assert!(o.stdout.is_empty(), "{target}: printed a report");
    }
}

#[test]
fn bad_arguments_exit_2() {
    for args in [
        &["--mix", "generate=0"][..],
        &["--mix", "draw=1"],
        &["--rate", "0"],
        &["--concurrency", "0"],
        &["--requests", "0"],
        &["--duration", "-1"],
        &["--target", "ftp://127.0.0.1:50050"],
        &["--priority", "urgent"],
        &["--tls-client-cert", "c.pem"],
    ] {
        let o = loadtest(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn nothing_listening_is_a_clear_error() {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    // https targets are taken (TLS load), so they too reach the connection attempt.
    for scheme in ["http", "https"] {
        let url = format!("{scheme}://127.0.0.1:{port}");
        let o = loadtest(&["--target", &url, "--requests", "1", "--json"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("cannot connect to"), "{err}");
        assert!(err.contains(&port.to_string()), "{err}");
        assert!(o.stdout.is_empty(), "printed a report: {err}");
    }
}
