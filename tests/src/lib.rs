//! `meshpad-e2e`: a harness that starts the addition, deletion and orchestrator binaries as
//! separate processes on free loopback ports, waits for them to report SERVING, and kills
//! them when dropped; the tests in `tests/` drive them over gRPC like any client would.
//!
//! The binaries are the ones `cargo test --workspace` builds next to the test executable
//! (`target/<profile>/`: each service crate has integration tests of its binary, so cargo
//! builds it); the harness says which one is missing rather than building it.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};

pub mod binary_checks;
mod serve;
mod slow_link;
use meshpad_api::pb::orchestrator_client::OrchestratorClient;
pub use serve::Serve;
pub use slow_link::SlowLink;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A workspace binary built beside the running test.
pub fn binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .context("the test executable has no target directory")?;
    let p = dir.join(name);
    if !p.is_file() {
        bail!(
            "{} is not built; run the tests with `cargo test --workspace`",
            p.display()
        );
    }
    Ok(p)
}

/// A port nothing listens on right now.
pub fn free_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// One service process.
#[derive(Debug)]
pub struct Service {
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    /// Where its Prometheus metrics are served.
    pub metrics: String,
    child: Child,
    name: &'static str,
    args: Vec<String>,
    log: PathBuf,
}

impl Service {
    fn spawn(
        name: &'static str,
        args: Vec<String>,
        log: PathBuf,
        tls: bool,
    ) -> anyhow::Result<Service> {
        let mut port = free_port()?;
        let mut metrics = free_port()?;
        let url = if tls {
            format!("https://localhost:{port}")
        } else {
            format!("http://127.0.0.1:{port}")
        };
        let mut s = Service {
            url,
            metrics: format!("127.0.0.1:{metrics}"),
            child: Command::new("true").spawn()?,
            name,
            args,
            log,
        };
        s.child = s.start(port, metrics)?;
        // A port free when picked may be taken before the service binds it (another test,
        // any process's bind to port 0): then try others.
        for _ in 0..3 {
            if s.listening(port)? {
                return Ok(s);
            }
            if !s.log().contains("Address already in use") {
                break;
            }
            (port, metrics) = (free_port()?, free_port()?);
            s.url = format!("{}:{port}", s.url.rsplit_once(':').map_or("", |(h, _)| h));
            s.metrics = format!("127.0.0.1:{metrics}");
            s.child = s.start(port, metrics)?;
        }
        bail!("{} did not start:\n{}", s.name, s.log())
    }

    /// Waits until the process accepts connections on `port` (true) or exits (false).
    fn listening(&mut self, port: u16) -> anyhow::Result<bool> {
        let end = Instant::now() + Duration::from_secs(60);
        while Instant::now() < end {
            if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
                return Ok(true);
            }
            if self.child.try_wait()?.is_some() {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        bail!(
            "{} did not listen on {port} within 60 s:\n{}",
            self.name,
            self.log()
        )
    }

    fn start(&self, port: u16, metrics: u16) -> anyhow::Result<Child> {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)?;
        Command::new(binary(self.name)?)
            .args(["--listen", &format!("127.0.0.1:{port}")])
            .args(["--metrics-listen", &format!("127.0.0.1:{metrics}")])
            .args(&self.args)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", self.name))
    }

    fn port(url: &str) -> u16 {
        url.rsplit(':')
            .next()
            .and_then(|p| p.parse().ok())
            .unwrap_or(0)
    }

    /// Kills the process (SIGKILL) and waits for it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Starts the process again on the same ports.
    pub fn restart(&mut self) -> anyhow::Result<()> {
        self.kill();
        let (p, m) = (Self::port(&self.url), Self::port(&self.metrics));
        self.child = self.start(p, m)?;
        Ok(())
    }

    /// Sends SIGTERM (through `kill`, the way an orchestrator of containers would).
    pub fn terminate(&self) -> anyhow::Result<()> {
        let ok = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()?
            .success();
        anyhow::ensure!(ok, "kill -TERM {} failed", self.child.id());
        Ok(())
    }

    /// Waits up to `limit` for the process to exit; its exit status.
    pub fn wait_exit(&mut self, limit: Duration) -> anyhow::Result<std::process::ExitStatus> {
        let end = Instant::now() + limit;
        loop {
            if let Some(s) = self.child.try_wait()? {
                return Ok(s);
            }
            if Instant::now() > end {
                bail!("{} did not exit within {limit:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Its peak resident memory so far (VmHWM), in bytes.
    pub fn peak_rss(&self) -> anyhow::Result<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id()))?;
        let kib = status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .context("no VmHWM in /proc/PID/status")?;
        Ok(kib << 10)
    }

    /// True while the process runs.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// The log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The three services of one test.
#[derive(Debug)]
pub struct Cluster {
    /// The addition service.
    pub addition: Service,
    /// The deletion service.
    pub deletion: Service,
    /// The orchestrator.
    pub orchestrator: Service,
    /// Where the logs are.
    pub dir: PathBuf,
    /// The CA clients verify the services with, when they serve TLS.
    pub ca: Option<Vec<u8>>,
    /// The relay the orchestrator reaches deletion through, with [`Flags::slow_deletion`].
    pub deletion_link: Option<SlowLink>,
}

/// Extra flags per service.
#[derive(Debug, Clone, Default)]
pub struct Flags {
    /// Serve TLS everywhere with this PEM certificate (valid for `localhost`) and key; the
    /// orchestrator verifies the model services against the certificate.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// Engine threads of each model service (`None`: 1, so tests running side by side share
    /// the cores; 0: one per core).
    pub threads: Option<usize>,
    /// For the addition service.
    pub addition: Vec<String>,
    /// For the deletion service.
    pub deletion: Vec<String>,
    /// For the orchestrator.
    pub orchestrator: Vec<String>,
    /// Put a [`SlowLink`] between the orchestrator and the deletion service.
    pub slow_deletion: bool,
}

impl Cluster {
    /// Starts the three processes (logs under `target/tmp/e2e/<name>`) and waits until the
    /// orchestrator reports SERVING.
    pub fn start(name: &str, flags: Flags) -> anyhow::Result<Cluster> {
        let dir = repo().join("target/tmp/e2e").join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        let tls: Vec<String> = match &flags.tls {
            Some((cert, key)) => vec![
                "--tls-cert".into(),
                cert.display().to_string(),
                "--tls-key".into(),
                key.display().to_string(),
            ],
            None => Vec::new(),
        };
        let model = |mut extra: Vec<String>| {
            extra.extend(["--threads".into(), flags.threads.unwrap_or(1).to_string()]);
            extra.extend(tls.iter().cloned());
            extra
        };
        let on = flags.tls.is_some();
        let addition = Service::spawn(
            "meshpad-addition",
            model(flags.addition),
            dir.join("addition.log"),
            on,
        )?;
        let deletion = Service::spawn(
            "meshpad-deletion",
            model(flags.deletion),
            dir.join("deletion.log"),
            on,
        )?;
        let mut o = tls.clone();
        if let Some((cert, _)) = &flags.tls {
            o.extend(["--tls-ca".into(), cert.display().to_string()]);
        }
        let deletion_link = if flags.slow_deletion {
            let port = Service::port(&deletion.url);
            Some(SlowLink::start(([127, 0, 0, 1], port).into())?)
        } else {
            None
        };
        o.extend([
            "--addition".to_owned(),
            addition.url.clone(),
            "--deletion".to_owned(),
            deletion_link
                .as_ref()
                .map_or(deletion.url.clone(), |l| l.url.clone()),
        ]);
        o.extend(flags.orchestrator);
        let orchestrator =
            Service::spawn("meshpad-orchestrator", o, dir.join("orchestrator.log"), on)?;
        let c = Cluster {
            addition,
            deletion,
            orchestrator,
            dir,
            deletion_link,
            ca: match &flags.tls {
                Some((cert, _)) => Some(std::fs::read(cert)?),
                None => None,
            },
        };
        c.wait_serving(Duration::from_secs(120))?;
        Ok(c)
    }

    /// Waits until the orchestrator's overall health is SERVING.
    pub fn wait_serving(&self, limit: Duration) -> anyhow::Result<()> {
        let end = Instant::now() + limit;
        let rt = runtime();
        loop {
            let status =
                rt.block_on(health_with(&self.orchestrator.url, "", self.ca.as_deref()))?;
            if status == Some(ServingStatus::Serving) {
                return Ok(());
            }
            if Instant::now() > end {
                bail!(
                    "not SERVING within {limit:?}; orchestrator log:\n{}",
                    self.orchestrator.log()
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

/// A runtime for a test's client calls.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

/// The health status of `service` at `url`; `None` when it cannot be reached.
pub async fn health(url: &str, service: &str) -> anyhow::Result<Option<ServingStatus>> {
    health_with(url, service, None).await
}

/// A channel to `url`, verifying its TLS certificate against `ca` when given.
pub async fn connect(url: &str, ca: Option<&[u8]>) -> anyhow::Result<Channel> {
    let mut e = Channel::from_shared(url.to_owned())?.connect_timeout(Duration::from_secs(1));
    if let Some(ca) = ca {
        e = e.tls_config(
            tonic::transport::ClientTlsConfig::new()
                .ca_certificate(tonic::transport::Certificate::from_pem(ca)),
        )?;
    }
    Ok(e.connect().await?)
}

/// [`health`] over TLS verified against `ca` when given.
pub async fn health_with(
    url: &str,
    service: &str,
    ca: Option<&[u8]>,
) -> anyhow::Result<Option<ServingStatus>> {
    let channel = match connect(url, ca).await {
        Ok(c) => c,
        Err(_) => return Ok(None),
    };
    let mut r = tonic::Request::new(HealthCheckRequest {
        service: service.to_owned(),
    });
    r.set_timeout(Duration::from_secs(2));
    match HealthClient::new(channel).check(r).await {
        Ok(s) => Ok(Some(s.into_inner().status())),
        Err(_) => Ok(None),
    }
}

/// A client of the orchestrator at `url`.
pub async fn orchestrator(url: &str) -> anyhow::Result<OrchestratorClient<Channel>> {
    let channel = Channel::from_shared(url.to_owned())?.connect().await?;
    Ok(OrchestratorClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

/// The sum of a metric's samples (every label set) in a Prometheus text exposition; 0 when
/// absent.
pub fn metric_sum(exposition: &str, name: &str) -> f64 {
    exposition
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| {
            l.strip_prefix(name)
                .is_some_and(|rest| rest.starts_with('{') || rest.starts_with(' '))
        })
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// `GET /metrics` of a service.
pub async fn metrics(addr: &str) -> anyhow::Result<String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    s.write_all(format!("GET /metrics HTTP/1.0\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await?;
    let mut body = String::new();
    s.read_to_string(&mut body).await?;
    Ok(body)
}
