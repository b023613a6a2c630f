//! The target: its URL resolved, refused unless every address is loopback, and the address
//! that accepts a connection picked (so what is load-tested is the address that was checked,
//! not whatever the name resolves to later).

use std::net::{IpAddr, SocketAddr, ToSocketAddrs as _};
use std::time::Duration;

use tonic::codegen::http::Uri;

/// How long connecting to one address may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// A target URL whose host resolved to loopback addresses only.
#[derive(Debug, Clone)]
pub struct Target {
    /// What was given.
    pub url: String,
    /// Every address the host resolved to, in resolver order.
    pub addrs: Vec<SocketAddr>,
    /// The host as given: the name a TLS certificate is verified against.
    pub host: String,
    /// https: the channels speak TLS.
    pub tls: bool,
}

/// True for 127.0.0.0/8, ::1 and IPv4-mapped loopback.
pub fn is_loopback(ip: IpAddr) -> bool {
    match ip {
        IpAddr::V4(v4) => v4.is_loopback(),
        IpAddr::V6(v6) => {
            v6.is_loopback() || v6.to_ipv4_mapped().is_some_and(|v4| v4.is_loopback())
        }
    }
}

impl Target {
    /// Parses `url` (`http://HOST:PORT` or `https://...`; `HOST:PORT` alone means http),
    /// resolves its host
    /// and refuses it unless it resolves to loopback addresses only. Errors here are the
    /// caller's bad arguments.
    pub fn resolve(url: &str) -> anyhow::Result<Target> {
        let full = if url.contains("://") {
            url.to_owned()
        } else {
            format!("http://{url}")
        };
        let uri: Uri = full
            .parse()
            .map_err(|e| anyhow::anyhow!("--target {url:?} is not a URL: {e}"))?;
        let tls = match uri.scheme_str() {
            Some("http") => false,
            Some("https") => true,
            Some(other) => anyhow::bail!(
                "--target {url:?}: scheme {other:?} is not supported (http or https on loopback)"
            ),
            None => anyhow::bail!("--target {url:?}: no scheme"),
        };
        if !matches!(uri.path(), "" | "/") {
            anyhow::bail!("--target {url:?}: a path is not allowed");
        }
        let host = uri
            .host()
            .ok_or_else(|| anyhow::anyhow!("--target {url:?}: no host"))?
            .trim_matches(|c| c == '[' || c == ']')
            .to_owned();
        let port = uri.port_u16().unwrap_or(if tls { 443 } else { 80 });
        let addrs: Vec<SocketAddr> = match host.parse::<IpAddr>() {
            Ok(ip) => vec![SocketAddr::new(ip, port)],
            Err(_) => (host.as_str(), port)
                .to_socket_addrs()
                .map_err(|e| {
                    anyhow::anyhow!(
                        "--target {url:?}: cannot resolve {host} ({e}); only loopback \
                         targets are allowed"
                    )
                })?
                .collect(),
        };
        if addrs.is_empty() {
            anyhow::bail!("--target {url:?}: {host} resolves to no address");
        }
        let outside: Vec<String> = addrs
            .iter()
            .filter(|a| !is_loopback(a.ip()))
            .map(|a| a.ip().to_string())
            .collect();
        if !outside.is_empty() {
            anyhow::bail!(
                "refusing --target {url:?}: {host} resolves to {}, which is not a loopback \
                 address; meshpad-loadtest only sends load to this machine (127.0.0.1, ::1, \
                 localhost)",
                outside.join(", ")
            );
        }
        Ok(Target {
            url: url.to_owned(),
            addrs,
            host,
            tls,
        })
    }

    /// The first address that accepts a TCP connection, as the URL the channels use.
    pub async fn reachable(&self) -> anyhow::Result<String> {
        let mut failures = Vec::new();
        for &a in &self.addrs {
            match tokio::time::timeout(CONNECT_TIMEOUT, tokio::net::TcpStream::connect(a)).await {
                Ok(Ok(_)) => {
                    let scheme = if self.tls { "https" } else { "http" };
                    return Ok(format!("{scheme}://{a}"));
                }
                Ok(Err(e)) => failures.push(format!("{a}: {e}")),
                Err(_) => failures.push(format!("{a}: no answer within {CONNECT_TIMEOUT:?}")),
            }
        }
        anyhow::bail!(
            "cannot connect to {} ({}); is the orchestrator running there? (`meshpad serve` \
             starts one on 127.0.0.1:50050)",
            self.url,
            failures.join("; ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_targets_pass() {
        for ok in [
            "http://127.0.0.1:50050",
            "127.0.0.1:50050",
            "http://127.0.0.2:1",
            "http://[::1]:50050",
            "http://[::ffff:127.0.0.1]:9",
            "http://localhost:50050/",
            "https://localhost:50050",
            "https://127.0.0.1:50050",
        ] {
            let t = Target::resolve(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
            assert!(t.addrs.iter().all(|a| is_loopback(a.ip())), "{ok}");
        }
    }

    #[test]
    fn other_targets_are_refused() {
        for bad in [
            "http://192.0.2.1:50050",
            "http://10.0.0.1:1",
            "http://[2001:db8::1]:1",
            "http://0.0.0.0:50050",
            "https://192.0.2.1:50050",
            "ftp://127.0.0.1:50050",
            "http://127.0.0.1:50050/meshpad",
            "not a url",
        ] {
            assert!(Target::resolve(bad).is_err(), "{bad} was accepted");
        }
        let e = Target::resolve("http://192.0.2.1:50050").unwrap_err();
        assert!(e.to_string().contains("not a loopback address"), "{e}");
    }
}
