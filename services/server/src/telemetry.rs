//! Structured logs and traces: JSON lines (or text) filtered by `RUST_LOG` (default `info`),
//! each with the fields of the spans it is in, so the request span's id is on every line a
//! request causes; and, when an OTLP endpoint is configured, the same spans exported to an
//! OpenTelemetry collector over gRPC.
//!
//! Text logs are coloured only when stderr is a terminal (and `NO_COLOR` is unset): logs
//! redirected to a file or collected from a pipe carry no ANSI escape codes.

use std::ffi::OsStr;
use std::io::IsTerminal as _;
use std::sync::OnceLock;

use opentelemetry::trace::TracerProvider as _;
use opentelemetry_otlp::WithExportConfig as _;
use opentelemetry_sdk::trace::SdkTracerProvider;
use tracing::Subscriber;
use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::layer::SubscriberExt as _;
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt as _;
use tracing_subscriber::{EnvFilter, Layer, Registry};

use crate::LogFormat;

static PROVIDER: OnceLock<SdkTracerProvider> = OnceLock::new();

/// Installs the global subscriber; `service` names the traces and the start-up line. With
/// `otlp` (a collector's gRPC endpoint, `http://HOST:4317`), spans are exported there too.
/// Must run inside a Tokio runtime when `otlp` is set.
pub fn init(service: &str, format: LogFormat, otlp: Option<&str>) -> anyhow::Result<()> {
    init_with(service, format, otlp, "info")
}

/// [`init`] with another filter than `info` when `RUST_LOG` is not set.
pub fn init_with(
    service: &str,
    format: LogFormat,
    otlp: Option<&str>,
    default_filter: &str,
) -> anyhow::Result<()> {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let mut layers: Vec<Box<dyn Layer<Registry> + Send + Sync>> = vec![match format {
        LogFormat::Json => tracing_subscriber::fmt::layer()
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .with_writer(std::io::stderr)
            .boxed(),
        LogFormat::Text => text_layer(
            std::io::stderr,
            use_ansi(
                std::io::stderr().is_terminal(),
                std::env::var_os("NO_COLOR").as_deref(),
            ),
        )
        .boxed(),
    }];
    if let Some(endpoint) = otlp {
        let exporter = opentelemetry_otlp::SpanExporter::builder()
            .with_tonic()
            .with_endpoint(endpoint)
            .build()?;
        let provider = SdkTracerProvider::builder()
            .with_batch_exporter(exporter)
            .with_resource(
                opentelemetry_sdk::Resource::builder()
                    .with_service_name(service.to_owned())
                    .build(),
            )
            .build();
        let tracer = provider.tracer(service.to_owned());
        layers.push(tracing_opentelemetry::layer().with_tracer(tracer).boxed());
        let _ = PROVIDER.set(provider);
    }
    // A second init (several services in one process) keeps the first subscriber.
    let _ = tracing_subscriber::registry()
        .with(layers)
        .with(filter)
        .try_init();
    tracing::info!(
        service,
        version = env!("CARGO_PKG_VERSION"),
        otlp,
        "starting"
    );
    Ok(())
}

/// Whether text logs carry ANSI colours: only when their stream is a terminal, and not when
/// `NO_COLOR` is set to anything but the empty string (<https://no-color.org>).
fn use_ansi(terminal: bool, no_color: Option<&OsStr>) -> bool {
    terminal && no_color.is_none_or(OsStr::is_empty)
}

/// The text format's layer, writing to `writer`, coloured when `ansi`.
fn text_layer<S, W>(writer: W, ansi: bool) -> impl Layer<S> + Send + Sync
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    W: for<'w> MakeWriter<'w> + Send + Sync + 'static,
{
    tracing_subscriber::fmt::layer()
        .with_ansi(ansi)
        .with_writer(writer)
}

/// Flushes and stops the trace exporter, if one was started.
pub fn shutdown() {
    if let Some(p) = PROVIDER.get() {
        let _ = p.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use std::ffi::OsStr;
    use std::io::Write;
    use std::sync::{Arc, Mutex};

    use tracing_subscriber::layer::SubscriberExt as _;

    use super::{text_layer, use_ansi};

    #[test]
    fn colours_only_on_a_terminal_without_no_color() {
        assert!(use_ansi(true, None));
        assert!(use_ansi(true, Some(OsStr::new(""))));
        assert!(!use_ansi(true, Some(OsStr::new("1"))));
        assert!(!use_ansi(false, None));
        assert!(!use_ansi(false, Some(OsStr::new(""))));
    }

    /// A writer into a shared buffer, standing in for a log file.
    #[derive(Clone, Default)]
    struct Buffer(Arc<Mutex<Vec<u8>>>);

    impl Write for Buffer {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What the text layer writes for one event in a span, coloured or not.
    fn logged(ansi: bool) -> String {
        let buf = Buffer::default();
        let out = buf.clone();
        let subscriber = tracing_subscriber::registry().with(text_layer(move || out.clone(), ansi));
        tracing::subscriber::with_default(subscriber, || {
            let span = tracing::info_span!("request", id = "r-1");
            let _g = span.enter();
            tracing::warn!(faces = 12, "generated");
        });
        let bytes = buf.0.lock().unwrap().clone();
        String::from_utf8(bytes).unwrap()
    }

    #[test]
    fn text_logs_to_a_file_carry_no_escape_codes() {
        let plain = logged(use_ansi(false, None));
        assert!(plain.contains("WARN"), "{plain}");
        assert!(plain.contains("request{id=\"r-1\"}"), "{plain}");
        assert!(plain.contains("generated faces=12"), "{plain}");
        assert!(!plain.contains('\x1b'), "{plain:?}");
        // The same event on a terminal is coloured: the check above is not vacuous.
        assert!(logged(true).contains('\x1b'));
    }
}
