//! The `meshpad-orchestrator` binary's configuration surface: every flag documented with its
//! environment variable, and a listen address it cannot take refused with a clear message.

use meshpad_e2e::binary_checks;

const BIN: &str = env!("CARGO_BIN_EXE_meshpad-orchestrator");

#[test]
fn help_lists_every_flag_and_its_environment_variable() {
    binary_checks::help_lists(
        BIN,
        &[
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
        ],
        &[
            "MESHPAD_LISTEN",
            "MESHPAD_MAX_QUEUE",
            "OTEL_EXPORTER_OTLP_ENDPOINT",
        ],
    );
}

#[test]
fn an_address_in_use_is_a_clear_error() {
    binary_checks::refuses_a_taken_address_and_bad_values(BIN);
}
