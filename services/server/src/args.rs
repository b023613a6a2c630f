//! Flags (and their environment variables) every service takes.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use meshpad_engine::backend::cpu::{Isa, KvPrecision};
use meshpad_engine::backend::select::{self, BackendKind, Selected};
use meshpad_engine::CpuBackend;

/// Log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// One JSON object per line (for log collectors).
    Json,
    /// Human-readable lines.
    Text,
}

/// Telemetry, limits, TLS and shutdown: the flags shared by every service.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Serve Prometheus metrics on this address (`/metrics`); none: no exporter.
    #[arg(long, env = "MESHPAD_METRICS_LISTEN")]
    pub metrics_listen: Option<SocketAddr>,
    /// Requests worked on at once; more wait in the queue.
    #[arg(long, env = "MESHPAD_MAX_CONCURRENT", default_value_t = 8)]
    pub max_concurrent: usize,
    /// Requests that may wait for a place; past it, RESOURCE_EXHAUSTED at once.
    #[arg(long, env = "MESHPAD_MAX_QUEUE", default_value_t = 32)]
    pub max_queue: usize,
    /// Places of --max-concurrent that only interactive requests may take, so batch work
    /// never holds them all (at most --max-concurrent - 1).
    #[arg(long, env = "MESHPAD_INTERACTIVE_RESERVE", default_value_t = 2)]
    pub interactive_reserve: usize,
    /// Largest request or response message, MiB.
    #[arg(long, env = "MESHPAD_MAX_MESSAGE_MIB", default_value_t = 64)]
    pub max_message_mib: usize,
    /// PEM certificate chain; with --tls-key, serve TLS.
    #[arg(long, env = "MESHPAD_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, env = "MESHPAD_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// PEM CA certificate(s) of client certificates (mutual TLS; needs --tls-cert). The model
    /// services refuse a connection without a certificate signed by one; the orchestrator
    /// takes the tenant from it (its common name) and refuses API calls (not health or
    /// reflection) with neither such a certificate nor a token of --tenants.
    #[arg(long, env = "MESHPAD_TLS_CLIENT_CA", requires = "tls_cert")]
    pub tls_client_ca: Option<PathBuf>,
    /// Also serve `grpc.health.v1` alone, in plain text, on this address: Kubernetes' gRPC
    /// probes speak no TLS, so a server behind mutual TLS needs it for its probes.
    #[arg(long, env = "MESHPAD_HEALTH_LISTEN")]
    pub health_listen: Option<SocketAddr>,
    /// Log format.
    #[arg(long, env = "MESHPAD_LOG_FORMAT", value_enum, default_value_t = LogFormat::Json)]
    pub log_format: LogFormat,
    /// Export traces to this OpenTelemetry collector (OTLP over gRPC, http://HOST:4317).
    #[arg(long, env = "OTEL_EXPORTER_OTLP_ENDPOINT")]
    pub otlp_endpoint: Option<String>,
    /// On SIGTERM, seconds to report NOT_SERVING before refusing new connections, so load
    /// balancers stop sending first.
    #[arg(long, env = "MESHPAD_DRAIN_GRACE_SECS", default_value_t = 0.0)]
    pub drain_grace_secs: f64,
    /// On SIGTERM, seconds in-flight requests get to finish before the process exits anyway.
    #[arg(long, env = "MESHPAD_DRAIN_TIMEOUT_SECS", default_value_t = 60.0)]
    pub drain_timeout_secs: f64,
}

impl CommonArgs {
    /// The message size limit in bytes.
    pub fn max_message_bytes(&self) -> usize {
        self.max_message_mib.saturating_mul(1 << 20)
    }

    /// The admission bounds: --max-concurrent, --max-queue, --interactive-reserve.
    pub fn bounds(&self) -> crate::Bounds {
        crate::Bounds {
            max_concurrent: self.max_concurrent,
            max_queue: self.max_queue,
            interactive_reserve: self.interactive_reserve,
        }
    }

    /// The drain grace period.
    pub fn drain_grace(&self) -> Duration {
        Duration::from_secs_f64(self.drain_grace_secs.max(0.0))
    }

    /// The drain time limit.
    pub fn drain_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.drain_timeout_secs.max(0.0))
    }
}

/// Where a model service finds its weights and what it runs them on.
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Models directory (holding addition/ and deletion/); default: the shipped models/.
    #[arg(long, env = "MESHPAD_MODELS")]
    pub models: Option<PathBuf>,
    /// Engine threads of the CPU backend (0: one per core).
    #[arg(long, env = "MESHPAD_THREADS", default_value_t = 0)]
    pub threads: usize,
    /// Backend: cpu, vulkan (fails without a device) or auto (a Vulkan GPU if there is one,
    /// else the CPU). MESHPAD_VULKAN_DEVICE picks the device by index or name.
    #[arg(long, env = "MESHPAD_BACKEND", default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// KV-cache storage of the CPU backend: f16, f32 (exact) or i8 (8 bits, a scale per
    /// position and head). The Vulkan backend's cache is f32.
    #[arg(long, env = "MESHPAD_KV", default_value_t = KvPrecision::F16)]
    pub kv: KvPrecision,
}

impl ModelArgs {
    /// Opens the backend and logs what runs the model (the device, its subgroup size and
    /// workgroup memory; or why `auto` stayed on the CPU).
    pub fn open_backend(&self) -> anyhow::Result<Selected> {
        // A CPU ISA asked for by MESHPAD_CPU_ISA that is wrong or missing here is refused.
        Isa::requested()?;
        let cpu = || CpuBackend::new(self.threads).with_kv_precision(self.kv);
        let chosen = select::choose(self.backend, cpu)
            .with_context(|| format!("opening the {} backend", self.backend))?;
        if let Some(note) = &chosen.note {
            tracing::info!("{note}");
        }
        match chosen.backend.device() {
            Some(d) => tracing::info!(
                backend = %chosen.backend.name(),
                device = %d.name,
                device_type = %d.device_type,
                driver = %d.driver,
                subgroup_size = d.subgroup_size,
                shared_memory_bytes = d.max_shared_memory,
                "running the model on Vulkan"
            ),
            None => {
                tracing::info!(backend = %chosen.backend.name(), "running the model on the CPU")
            }
        }
        Ok(chosen.backend)
    }
}
