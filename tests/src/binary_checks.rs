//! Checks of a service binary's configuration surface, shared by each service crate's own
//! `tests/cli.rs`: its `--help` documents the flags and environment variables, a listen
//! address it cannot take is a clear error, and a bad flag value is a usage error.

use std::process::Command;

/// Every one of `flags` and `vars` appears in `bin --help`.
pub fn help_lists(bin: &str, flags: &[&str], vars: &[&str]) {
    let out = Command::new(bin).arg("--help").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout).unwrap();
    for name in flags.iter().chain(vars) {
        assert!(help.contains(name), "{name} missing from --help:\n{help}");
    }
}

/// `bin --listen` on a taken address fails with "cannot listen on", and a non-numeric
/// `--max-queue` exits 2.
pub fn refuses_a_taken_address_and_bad_values(bin: &str) {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = Command::new(bin)
        .args(["--listen", &addr])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot listen on"), "{err}");
    let out = Command::new(bin)
        .args(["--max-queue", "many"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "a bad flag value is a usage error"
    );
}
