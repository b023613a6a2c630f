//! `meshpad-orchestrator`: the public `meshpad.v1.Orchestrator` API.
//!
//! Owns the service over the model services: it runs `meshpad-pipeline`'s operations (sketch
//! diff, deletion, addition, merge in the client's frame, the regenerated sketch) with the
//! pipeline's seams implemented over gRPC ([`remote`]), holds no state between calls, balances
//! over every address the model services' names resolve to, retries idempotent calls on
//! UNAVAILABLE, and passes deadlines and request ids on. Its health is SERVING only while both
//! model services are. It does not own any model or the plumbing (`meshpad-server`).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod remote;
pub mod service;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use meshpad_api::pb;
use meshpad_pipeline::local::default_models_dir;
use meshpad_pipeline::Library;
use meshpad_server::auth::{Auth, Authenticate};
use meshpad_server::{client, Admission, CommonArgs, Drain, FairAdmission, Health};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

pub use service::{Backends, OrchestratorService};

/// The full name of the service, as health reports it.
pub const SERVICE: &str = "meshpad.v1.Orchestrator";

/// The orchestrator's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "meshpad-orchestrator",
    version,
    about = "The stateless MeshPad orchestrator (gRPC)"
)]
pub struct Args {
    /// Address to serve gRPC on.
    #[arg(long, env = "MESHPAD_LISTEN", default_value = "127.0.0.1:50050")]
    pub listen: SocketAddr,
    /// The addition service; every address its host resolves to is used (a headless Service).
    #[arg(
        long,
        env = "MESHPAD_ADDITION_URL",
        default_value = "http://127.0.0.1:50051"
    )]
    pub addition: String,
    /// The deletion service, resolved the same way.
    #[arg(
        long,
        env = "MESHPAD_DELETION_URL",
        default_value = "http://127.0.0.1:50052"
    )]
    pub deletion: String,
    /// PEM CA certificate to verify the model services' TLS certificates (https:// URLs).
    #[arg(long, env = "MESHPAD_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
    /// PEM certificate chain the orchestrator presents to the model services (mutual TLS:
    /// theirs --tls-client-ca verifies it); with --tls-client-key.
    #[arg(long, env = "MESHPAD_TLS_CLIENT_CERT", requires = "tls_client_key")]
    pub tls_client_cert: Option<PathBuf>,
    /// PEM private key of --tls-client-cert.
    #[arg(long, env = "MESHPAD_TLS_CLIENT_KEY", requires = "tls_client_cert")]
    pub tls_client_key: Option<PathBuf>,
    /// Tenants file: SHA-256 hashes of bearer tokens with the tenant each names, and the
    /// tenants' limits (batch-only, max-concurrent=N, share=N); read again when it changes.
    /// With it (or --tls-client-ca) every call but health and reflection must authenticate.
    #[arg(long, env = "MESHPAD_TENANTS")]
    pub tenants: Option<PathBuf>,
    /// The library file (a `meshpad library build` output): its items fitted to the sketch
    /// are candidates of every generation, and its shapes are what the shipped reranking
    /// reads (default: the models directory's library/library.safetensors, when there is
    /// one). Without one, results come from the model alone, ranked by stroke Chamfer.
    #[arg(long, env = "MESHPAD_LIBRARY")]
    pub library: Option<PathBuf>,

    #[command(flatten)]
    #[allow(missing_docs)]
    pub common: CommonArgs,
}

/// The library at `path`, or the default models directory's when `path` is not given and
/// one is there.
fn load_library(path: Option<&std::path::Path>) -> anyhow::Result<Option<Arc<Library>>> {
    let library = meshpad_pipeline::local::load_library(&default_models_dir(), path)?;
    match &library {
        Some(l) => tracing::info!(items = l.len(), "library loaded"),
        None => tracing::warn!(
            "no library (--library): results come from the model alone, reranked by stroke Chamfer"
        ),
    }
    Ok(library)
}

async fn model_info(channel: &Channel, name: &str) -> Result<pb::ModelInfo, tonic::Status> {
    let mut r = tonic::Request::new(pb::ModelInfoRequest {});
    r.set_timeout(Duration::from_secs(5));
    if name == "addition" {
        pb::addition_client::AdditionClient::new(channel.clone())
            .info(r)
            .await
    } else {
        pb::deletion_client::DeletionClient::new(channel.clone())
            .info(r)
            .await
    }
    .map(tonic::Response::into_inner)
}

async fn serving(channel: &Channel, service: &str) -> bool {
    let mut r = tonic::Request::new(HealthCheckRequest {
        service: service.to_owned(),
    });
    r.set_timeout(Duration::from_secs(2));
    HealthClient::new(channel.clone())
        .check(r)
        .await
        .is_ok_and(|s| s.into_inner().status() == ServingStatus::Serving)
}

/// Waits until both model services answer and agree, then keeps `health` following theirs.
async fn watch_backends(
    addition: Channel,
    deletion: Channel,
    backends: Arc<tokio::sync::OnceCell<Backends>>,
    health: Health,
    drain: Drain,
) -> anyhow::Result<()> {
    let (a, d) = loop {
        match (
            model_info(&addition, "addition").await,
            model_info(&deletion, "deletion").await,
        ) {
            (Ok(a), Ok(d)) => break (a, d),
            (a, d) => {
                let why = [a.err(), d.err()]
                    .into_iter()
                    .flatten()
                    .map(|s| s.message().to_owned())
                    .collect::<Vec<_>>()
                    .join("; ");
                tracing::info!(why, "waiting for the model services");
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }
    };
    if a.image_size != d.image_size || a.layout != d.layout {
        anyhow::bail!(
            "the models disagree: addition reads {} px sketches ({}), deletion {} px ({})",
            a.image_size,
            a.layout,
            d.image_size,
            d.layout
        );
    }
    tracing::info!(
        image_size = a.image_size,
        addition = a.weights,
        deletion = d.weights,
        "model services found"
    );
    let _ = backends.set(Backends {
        addition: addition.clone(),
        deletion: deletion.clone(),
        image_size: a.image_size,
    });
    let mut last = None;
    loop {
        let ok = serving(&addition, "meshpad.v1.Addition").await
            && serving(&deletion, "meshpad.v1.Deletion").await;
        if last != Some(ok) {
            tracing::info!(serving = ok, "model services' health");
            last = Some(ok);
        }
        if ok {
            drain.ready(&health).await;
        } else {
            health.set(false).await;
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

/// Serves on `listener` until `drain` fires; NOT_SERVING until both model services serve.
pub async fn run(
    args: Args,
    listener: tokio::net::TcpListener,
    drain: Drain,
) -> anyhow::Result<()> {
    let (health, health_service) = Health::new(&[SERVICE]).await;
    drain.watch(&health);
    meshpad_server::serve::spawn_health(&args.common, health_service.clone(), &drain).await?;
    let auth = Auth::new(args.tenants.as_deref(), args.common.tls_client_ca.is_some())?;
    if !auth.is_on() {
        tracing::warn!("no --tenants nor --tls-client-ca: every caller is let in, as anonymous");
    }
    let identity = args
        .tls_client_cert
        .as_deref()
        .zip(args.tls_client_key.as_deref());
    let tls = client::tls_with_identity(args.tls_ca.as_deref(), identity)?;
    let addition = client::balanced(&args.addition, tls.clone())?;
    let deletion = client::balanced(&args.deletion, tls)?;
    let backends = Arc::new(tokio::sync::OnceCell::new());
    let max = args.common.max_message_bytes();
    let library = load_library(args.library.as_deref())?;
    let service = OrchestratorService::new(
        Arc::clone(&backends),
        FairAdmission::new(args.common.bounds()),
        // Rendering and importing run on this process's cores alone: one call per core.
        Admission::new(
            std::thread::available_parallelism().map_or(2, |n| n.get()),
            args.common.max_queue,
        ),
        max,
    )
    .with_library(library);
    // TLS lets a client without a certificate through (a certificate presented is verified):
    // health and reflection stay open to probes and tools, a token may stand in for a
    // certificate, and the interceptor refuses API calls with neither.
    let routes = meshpad_server::serve::builder_with(&args.common, true)?
        // Health and reflection stay open: probes and tools carry no credentials.
        .add_service(health_service)
        .add_service(meshpad_server::health::reflection()?)
        .add_service(meshpad_server::health::reflection_v1alpha()?)
        // Authentication in front of the API only, before any decoding of the body.
        .add_service(InterceptedService::new(
            pb::orchestrator_server::OrchestratorServer::new(service)
                .max_decoding_message_size(max)
                .max_encoding_message_size(max),
            Authenticate(auth),
        ));
    let watching = tokio::spawn(watch_backends(
        addition,
        deletion,
        backends,
        health,
        drain.clone(),
    ));
    meshpad_server::serve::run_with_startup(
        routes,
        listener,
        &drain,
        args.common.drain_timeout(),
        watching,
    )
    .await
}
