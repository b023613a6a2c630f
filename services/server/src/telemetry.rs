//! Structured logs: JSON lines (or text) filtered by `RUST_LOG` (default `info`), each with
//! the fields of the spans it is in, so the request span's id is on every line a request
//! causes.

use tracing_subscriber::EnvFilter;

use crate::LogFormat;

/// Installs the global subscriber; `service` is recorded on the start-up line.
pub fn init(service: &str, format: LogFormat) {
    init_with(service, format, "info");
}

/// [`init`] with another filter than `info` when `RUST_LOG` is not set.
pub fn init_with(service: &str, format: LogFormat, default_filter: &str) {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    // A second init (several services in one process) keeps the first subscriber.
    let _ = match format {
        LogFormat::Json => builder
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
        LogFormat::Text => builder.try_init(),
    };
    tracing::info!(service, version = env!("CARGO_PKG_VERSION"), "starting");
}
