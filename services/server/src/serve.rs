//! Serving: the server builder every service starts from (TLS, limits, the request-id layer)
//! and the drain on SIGTERM or Ctrl-C: report NOT_SERVING, wait the grace period, stop
//! accepting, let in-flight requests finish (up to a time limit), exit.

use std::future::Future;
use std::time::Duration;

use tokio::sync::watch;
use tonic::transport::server::Server;
use tonic::transport::{Certificate, Identity, ServerTlsConfig};
use tower::layer::util::{Identity as NoLayer, Stack};

use crate::request_id::RequestIdLayer;
use crate::{CommonArgs, Health};

/// The server every service adds its routes to.
pub type Builder = Server<Stack<RequestIdLayer, NoLayer>>;

/// A server with TLS when configured (requiring client certificates signed by
/// `--tls-client-ca` when given) and the request-id layer.
pub fn builder(args: &CommonArgs) -> anyhow::Result<Builder> {
    builder_with(args, false)
}

/// [`builder`], where `certificate_optional` lets a client without a certificate through
/// TLS (the orchestrator with a tenants file: a bearer token identifies it instead, and
/// authentication refuses a call with neither). A certificate that is presented is verified
/// either way.
pub fn builder_with(args: &CommonArgs, certificate_optional: bool) -> anyhow::Result<Builder> {
    let mut server = Server::builder();
    if let (Some(cert), Some(key)) = (&args.tls_cert, &args.tls_key) {
        let read = |p: &std::path::Path| {
            std::fs::read(p).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))
        };
        let identity = Identity::from_pem(read(cert)?, read(key)?);
        let mut tls = ServerTlsConfig::new().identity(identity);
        if let Some(ca) = &args.tls_client_ca {
            tls = tls
                .client_ca_root(Certificate::from_pem(read(ca)?))
                .client_auth_optional(certificate_optional);
        }
        server = server.tls_config(tls)?;
    }
    Ok(server
        .http2_keepalive_interval(Some(Duration::from_secs(30)))
        .layer(RequestIdLayer))
}

/// With `--health-listen`, serves `health` alone in plain text there until `drain` fires:
/// the probes' port of a server whose main port requires TLS or client certificates.
pub async fn spawn_health<H>(
    args: &CommonArgs,
    health: tonic_health::pb::health_server::HealthServer<H>,
    drain: &Drain,
) -> anyhow::Result<()>
where
    H: tonic_health::pb::health_server::Health,
{
    let Some(addr) = args.health_listen else {
        return Ok(());
    };
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr} (--health-listen): {e}"))?;
    tracing::info!(%addr, "serving plain-text health for probes");
    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
    let fired = drain.fired();
    tokio::spawn(async move {
        if let Err(e) = Server::builder()
            .add_service(health)
            .serve_with_incoming_shutdown(incoming, fired)
            .await
        {
            tracing::error!(error = %e, "the health listener failed");
        }
    });
    Ok(())
}

/// SIGTERM or Ctrl-C.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}

/// The drain of one server: begun by a signal (or [`Drain::begin`]), which turns health
/// NOT_SERVING, then fired (after the grace period, or by [`Drain::trigger`]), which stops
/// accepting while in-flight requests go on.
#[derive(Debug, Clone)]
pub struct Drain {
    // 0 serving, 1 draining (NOT_SERVING), 2 no longer accepting.
    tx: watch::Sender<u8>,
}

impl Drain {
    /// A drain begun by SIGTERM or Ctrl-C and fired `grace` later.
    pub fn on_signal(grace: Duration) -> Drain {
        let drain = Drain::manual();
        let d = drain.clone();
        tokio::spawn(async move {
            shutdown_signal().await;
            tracing::info!(?grace, "shutdown signal: draining");
            d.begin();
            tokio::time::sleep(grace).await;
            d.trigger();
        });
        drain
    }

    /// A drain begun and fired only by its methods.
    pub fn manual() -> Drain {
        Drain {
            tx: watch::channel(0).0,
        }
    }

    /// Reports NOT_SERVING from now on.
    pub fn begin(&self) {
        self.tx.send_if_modified(|s| {
            let was = *s;
            *s = was.max(1);
            was < 1
        });
    }

    /// Stops accepting; in-flight requests go on.
    pub fn trigger(&self) {
        self.tx.send_replace(2);
    }

    /// True once the drain has begun.
    pub fn is_draining(&self) -> bool {
        *self.tx.borrow() >= 1
    }

    fn reached(&self, level: u8) -> impl Future<Output = ()> + Send + 'static {
        let mut rx = self.tx.subscribe();
        async move {
            let _ = rx.wait_for(|&s| s >= level).await;
        }
    }

    /// Resolves once the drain has begun.
    pub fn draining(&self) -> impl Future<Output = ()> + Send + 'static {
        self.reached(1)
    }

    /// Resolves once the server must stop accepting.
    pub fn fired(&self) -> impl Future<Output = ()> + Send + 'static {
        self.reached(2)
    }

    /// Turns `health` NOT_SERVING when the drain begins.
    pub fn watch(&self, health: &Health) {
        let (health, draining) = (health.clone(), self.draining());
        tokio::spawn(async move {
            draining.await;
            health.set(false).await;
        });
    }

    /// Sets `health` SERVING unless the drain has begun.
    pub async fn ready(&self, health: &Health) {
        if !self.is_draining() {
            health.set(true).await;
        }
    }
}

/// Runs `serving` (a server started with `drain.fired()` as its shutdown) until it ends; once
/// the drain fires, in-flight requests get `timeout` to finish.
pub async fn serve(
    serving: impl Future<Output = Result<(), tonic::transport::Error>>,
    drain: &Drain,
    timeout: Duration,
) -> anyhow::Result<()> {
    tokio::pin!(serving);
    tokio::select! {
        r = &mut serving => return Ok(r?),
        () = drain.fired() => {}
    }
    match tokio::time::timeout(timeout, serving).await {
        Ok(r) => r?,
        Err(_) => tracing::warn!(?timeout, "drain time limit reached with requests in flight"),
    }
    tracing::info!("drained");
    Ok(())
}

/// A server's routes, ready to serve.
pub type Routes = tonic::transport::server::Router<Stack<RequestIdLayer, NoLayer>>;

/// Serves `routes` on `listener` until `drain` fires and in-flight requests are done (or
/// `timeout` passes).
pub async fn run(
    routes: Routes,
    listener: tokio::net::TcpListener,
    drain: &Drain,
    timeout: Duration,
) -> anyhow::Result<()> {
    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
    serve(
        routes.serve_with_incoming_shutdown(incoming, drain.fired()),
        drain,
        timeout,
    )
    .await
}

/// [`run`] while `startup` (loading and warming up a model) goes on beside it: the server
/// answers from the start (health says NOT_SERVING), and a failed start-up ends it with the
/// start-up's error.
pub async fn run_with_startup(
    routes: Routes,
    listener: tokio::net::TcpListener,
    drain: &Drain,
    timeout: Duration,
    startup: tokio::task::JoinHandle<anyhow::Result<()>>,
) -> anyhow::Result<()> {
    tracing::info!(addr = %listener.local_addr()?, "serving gRPC");
    let serving = run(routes, listener, drain, timeout);
    tokio::pin!(serving);
    tokio::select! {
        r = &mut serving => return r,
        r = startup => r??,
    }
    serving.await
}

/// The whole life of a service binary: telemetry and metrics per `common`, the listener on
/// `listen`, `run` until drained on SIGTERM or Ctrl-C, the trace exporter flushed.
pub async fn main<F, Fut>(
    name: &str,
    listen: std::net::SocketAddr,
    common: &CommonArgs,
    run: F,
) -> anyhow::Result<()>
where
    F: FnOnce(tokio::net::TcpListener, Drain) -> Fut,
    Fut: Future<Output = anyhow::Result<()>>,
{
    crate::telemetry::init(name, common.log_format, common.otlp_endpoint.as_deref())?;
    if let Some(addr) = common.metrics_listen {
        crate::metrics::install(addr)?;
    }
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {listen}: {e}"))?;
    let r = run(listener, Drain::on_signal(common.drain_grace())).await;
    crate::telemetry::shutdown();
    r
}
