//! Channels to other services: every address a name resolves to (a Kubernetes headless
//! Service resolves to its pods), re-resolved periodically and balanced per request; optional
//! TLS; and retries of idempotent calls on UNAVAILABLE with exponential backoff inside the
//! caller's deadline.

use std::collections::HashSet;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use tonic::transport::channel::Change;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};

/// The flags of a client of the orchestrator: how it authenticates.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClientAuthArgs {
    /// Bearer token to authenticate with (sent as `authorization: Bearer TOKEN`).
    #[arg(long, env = "MESHPAD_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// PEM certificate chain to present to the server (mutual TLS); with --tls-client-key.
    #[arg(long, env = "MESHPAD_TLS_CLIENT_CERT", requires = "tls_client_key")]
    pub tls_client_cert: Option<std::path::PathBuf>,
    /// PEM private key of --tls-client-cert.
    #[arg(long, env = "MESHPAD_TLS_CLIENT_KEY", requires = "tls_client_cert")]
    pub tls_client_key: Option<std::path::PathBuf>,
}

impl ClientAuthArgs {
    /// The client certificate and key, when given.
    pub fn identity(&self) -> Option<(&std::path::Path, &std::path::Path)> {
        self.tls_client_cert
            .as_deref()
            .zip(self.tls_client_key.as_deref())
    }

    /// The credentials every call carries: the token and `priority`.
    pub fn credentials(&self, priority: crate::Priority) -> anyhow::Result<Credentials> {
        Credentials::new(self.token.as_deref(), priority)
    }
}

/// What a client adds to every call: its bearer token (if any) and its priority.
#[derive(Clone)]
pub struct Credentials {
    authorization: Option<tonic::metadata::AsciiMetadataValue>,
    priority: crate::Priority,
}

impl std::fmt::Debug for Credentials {
    // Never the token: a Debug print of a client ends up in logs.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("token", &self.authorization.as_ref().map(|_| "<redacted>"))
            .field("priority", &self.priority)
            .finish()
    }
}

impl Credentials {
    /// `token` (sent as a bearer token) and `priority`; an error for a token that cannot be
    /// a header value (the message does not repeat it).
    pub fn new(token: Option<&str>, priority: crate::Priority) -> anyhow::Result<Credentials> {
        let authorization = token
            .map(|t| {
                let mut v: tonic::metadata::AsciiMetadataValue = format!("Bearer {}", t.trim())
                    .parse()
                    .map_err(|_| anyhow::anyhow!("the token holds characters a header cannot"))?;
                v.set_sensitive(true);
                anyhow::Ok(v)
            })
            .transpose()?;
        Ok(Credentials {
            authorization,
            priority,
        })
    }
}

impl tonic::service::Interceptor for Credentials {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.authorization {
            req.metadata_mut().insert("authorization", v.clone());
        }
        req.metadata_mut().insert(
            crate::caller::PRIORITY_HEADER,
            tonic::metadata::MetadataValue::from_static(self.priority.as_str()),
        );
        Ok(req)
    }
}

/// A channel whose calls carry [`Credentials`].
pub type AuthChannel = tonic::service::interceptor::InterceptedService<Channel, Credentials>;

/// `channel` with `credentials` on every call.
pub fn with_credentials(channel: Channel, credentials: Credentials) -> AuthChannel {
    tonic::service::interceptor::InterceptedService::new(channel, credentials)
}

/// How often names are resolved again.
pub const RESOLVE_INTERVAL: Duration = Duration::from_secs(5);

/// TLS for a client: the CA that signed the server's certificate.
pub fn tls(ca_pem: Option<&std::path::Path>) -> anyhow::Result<Option<ClientTlsConfig>> {
    tls_with_identity(ca_pem, None)
}

fn read(path: &std::path::Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))
}

/// TLS for a client verifying the server against `ca_pem` and, with `identity` (PEM
/// certificate chain and key), presenting a client certificate for mutual TLS. `None` when
/// neither is given; an identity without a CA verifies the server against the system roots.
pub fn tls_with_identity(
    ca_pem: Option<&std::path::Path>,
    identity: Option<(&std::path::Path, &std::path::Path)>,
) -> anyhow::Result<Option<ClientTlsConfig>> {
    if ca_pem.is_none() && identity.is_none() {
        return Ok(None);
    }
    let mut t = ClientTlsConfig::new();
    match ca_pem {
        Some(path) => t = t.ca_certificate(Certificate::from_pem(read(path)?)),
        None => t = t.with_enabled_roots(),
    }
    if let Some((cert, key)) = identity {
        t = t.identity(Identity::from_pem(read(cert)?, read(key)?));
    }
    Ok(Some(t))
}

fn endpoint(uri: String, tls: Option<&ClientTlsConfig>) -> anyhow::Result<Endpoint> {
    let mut e = Endpoint::from_shared(uri)?
        .connect_timeout(Duration::from_secs(2))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(Duration::from_secs(30));
    if let Some(t) = tls {
        e = e.tls_config(t.clone())?;
    }
    Ok(e)
}

/// A channel to one address, connected lazily (the caller sees UNAVAILABLE while it is down).
pub fn single(url: &str, tls: Option<&ClientTlsConfig>) -> anyhow::Result<Channel> {
    Ok(endpoint(url.to_owned(), tls)?.connect_lazy())
}

/// A channel balancing over every address `url`'s host resolves to. Must run inside a Tokio
/// runtime; the resolver task ends when the channel is dropped.
pub fn balanced(url: &str, tls: Option<ClientTlsConfig>) -> anyhow::Result<Channel> {
    let uri: http::Uri = url.parse()?;
    let scheme = uri.scheme_str().unwrap_or("http").to_owned();
    let host = uri
        .host()
        .ok_or_else(|| anyhow::anyhow!("{url}: no host"))?
        .trim_matches(|c| c == '[' || c == ']')
        .to_owned();
    let port = uri
        .port_u16()
        .unwrap_or(if scheme == "https" { 443 } else { 80 });
    let tls = tls.map(|t| t.domain_name(host.clone()));
    // Fail on a malformed URL now, not in the resolver task.
    endpoint(format!("{scheme}://{host}:{port}"), tls.as_ref())?;
    let (channel, tx) = Channel::balance_channel::<SocketAddr>(64);
    tokio::spawn(async move {
        let mut known: HashSet<SocketAddr> = HashSet::new();
        loop {
            match tokio::net::lookup_host((host.as_str(), port)).await {
                Ok(addrs) => {
                    let now: HashSet<SocketAddr> = addrs.collect();
                    for &a in now.difference(&known) {
                        let Ok(ep) = endpoint(format!("{scheme}://{a}"), tls.as_ref()) else {
                            continue;
                        };
                        if tx.send(Change::Insert(a, ep)).await.is_err() {
                            return;
                        }
                        tracing::info!(%a, host, "endpoint added");
                    }
                    for &a in known.difference(&now) {
                        if tx.send(Change::Remove(a)).await.is_err() {
                            return;
                        }
                        tracing::info!(%a, host, "endpoint removed");
                    }
                    known = now;
                }
                Err(e) => tracing::warn!(host, error = %e, "cannot resolve"),
            }
            tokio::time::sleep(RESOLVE_INTERVAL).await;
            if tx.is_closed() {
                return;
            }
        }
    });
    Ok(channel)
}

/// Calls `call` until it gives something other than UNAVAILABLE or a broken connection
/// ([`meshpad_api::status::is_unavailable`]), at most `attempts` times,
/// backing off 50 ms, 100 ms, 200 ms, ... while `deadline` leaves room. Only for idempotent
/// calls.
pub async fn retry<T, F, Fut>(
    attempts: usize,
    deadline: Option<Instant>,
    mut call: F,
) -> Result<T, tonic::Status>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, tonic::Status>>,
{
    let mut delay = Duration::from_millis(50);
    let mut attempt = 1;
    loop {
        match call().await {
            Err(s) if meshpad_api::status::is_unavailable(&s) && attempt < attempts => {
                if deadline.is_some_and(|d| Instant::now() + delay >= d) {
                    return Err(s);
                }
                tracing::info!(
                    attempt,
                    ?delay,
                    message = s.message(),
                    "unavailable; retrying"
                );
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(Duration::from_secs(2));
                attempt += 1;
            }
            r => return r,
        }
    }
}

/// The time left until `deadline`, for the `grpc-timeout` of a call made on its behalf.
pub fn remaining(deadline: Option<Instant>) -> Option<Duration> {
    deadline.map(|d| d.saturating_duration_since(Instant::now()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[tokio::test]
    async fn retries_only_unavailable() {
        let calls = AtomicUsize::new(0);
        let r: Result<(), _> = retry(3, None, || async {
            calls.fetch_add(1, Ordering::SeqCst);
            Err(tonic::Status::unavailable("down"))
        })
        .await;
        assert_eq!(r.unwrap_err().code(), tonic::Code::Unavailable);
        assert_eq!(calls.load(Ordering::SeqCst), 3);
        calls.store(0, Ordering::SeqCst);
        let r: Result<(), _> = retry(3, None, || async {
            calls.fetch_add(1, Ordering::SeqCst);
            Err(tonic::Status::invalid_argument("bad"))
        })
        .await;
        assert_eq!(r.unwrap_err().code(), tonic::Code::InvalidArgument);
        assert_eq!(calls.load(Ordering::SeqCst), 1);
    }
}
