//! Structured logs and traces: JSON lines (or text) filtered by `RUST_LOG` (default `info`),
//! each with the fields of the spans it is in, so the request span's id is on every line a
//! request causes; and, when an OTLP endpoint is configured, the same spans exported to an
//! OpenTelemetry collector over gRPC.

use std::sync::OnceLock;

use opentelemetry::trace::TracerProvider as _;
use opentelemetry_otlp::WithExportConfig as _;
use opentelemetry_sdk::trace::SdkTracerProvider;
use tracing_subscriber::layer::SubscriberExt as _;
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
        LogFormat::Text => tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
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

/// Flushes and stops the trace exporter, if one was started.
pub fn shutdown() {
    if let Some(p) = PROVIDER.get() {
        let _ = p.shutdown();
    }
}
