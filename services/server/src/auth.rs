//! Client authentication: bearer tokens checked against a tenants file, and client
//! certificates verified by TLS against `--tls-client-ca`; either names the [`Tenant`].
//!
//! The tenants file holds one entry a line, `#` starting a comment:
//!
//! ```text
//! # tenant    sha256 of the token (hex), or - for a tenant that uses certificates   options
//! artists     9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08
//! farm        60303ae22b998861bce3b28f33eec1be758a213c86c93c076dbe9f558c11c752 batch-only max-concurrent=16 share=2
//! render-ci   -                                                                 batch-only
//! ```
//!
//! Only hashes are stored, so the file (a Kubernetes Secret) never holds a usable token. A
//! tenant may have several lines (two tokens while one replaces the other); its options are
//! the union of its lines'. The file is read again whenever its content changes (polled, so
//! a Secret's atomic symlink swap is seen as well as an edit in place); a file that no longer
//! parses is reported and the last good one stays in force, so a typo does not lock
//! everyone out.
//!
//! A presented token is hashed and compared with every stored hash in constant time
//! ([`subtle`]), so neither the position of a match nor the length of a common prefix shows
//! in the time taken. Nothing of a token is ever logged: a refusal says only that the token
//! is unknown.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use subtle::ConstantTimeEq as _;
use tonic::metadata::MetadataMap;
use tonic::Status;

use crate::caller::{Caller, Policy, Priority, Tenant, TenantNameError};

/// How often the tenants file is checked for changes.
pub const RELOAD_INTERVAL: Duration = Duration::from_secs(2);

/// Auth reloads, by `result` (`ok`, `error`).
pub const RELOADS: &str = "meshpad_auth_reloads_total";
/// Requests refused by authentication, by `reason` (`missing`, `unknown`, `malformed`).
pub const REFUSALS: &str = "meshpad_auth_refusals_total";

/// A tenants file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TenantsError {
    /// The file cannot be read.
    #[error("cannot read the tenants file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line does not parse.
    #[error("{path}:{line}: {reason}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// The SHA-256 of a token.
type Digest = [u8; 32];

fn sha256(token: &[u8]) -> Digest {
    let d = ring::digest::digest(&ring::digest::SHA256, token);
    let mut out = [0u8; 32];
    out.copy_from_slice(d.as_ref());
    out
}

/// The lowercase hex SHA-256 of `token`: what the tenants file stores for it.
pub fn token_hash(token: &str) -> String {
    sha256(token.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn parse_hash(s: &str) -> Option<Digest> {
    let s = s.strip_prefix("sha256:").unwrap_or(s);
    if s.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// A parsed tenants file.
#[derive(Debug, Clone, Default)]
pub struct Tenants {
    tokens: Vec<(Digest, Tenant)>,
    policies: HashMap<Tenant, Policy>,
}

impl Tenants {
    /// Parses the text of a tenants file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Tenants, TenantsError> {
        let mut t = Tenants::default();
        for (i, raw) in text.lines().enumerate() {
            let bad = |reason: String| TenantsError::Line {
                path: path.to_owned(),
                line: i + 1,
                reason,
            };
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut words = line.split_whitespace();
            let (Some(name), Some(hash)) = (words.next(), words.next()) else {
                return Err(bad("expected TENANT SHA256|- [OPTIONS]".into()));
            };
            let tenant = Tenant::named(name).map_err(|e: TenantNameError| bad(e.to_string()))?;
            if hash != "-" {
                // The hash is not echoed: a token pasted by mistake must not reach the logs.
                let d = parse_hash(hash).ok_or_else(|| {
                    bad("the second field is not a 64-digit hex SHA-256 (nor -)".into())
                })?;
                t.tokens.push((d, tenant.clone()));
            }
            let p = t.policies.entry(tenant).or_default();
            for w in words {
                match w.split_once('=') {
                    None if w == "batch-only" => p.batch_only = true,
                    Some(("max-concurrent", n)) => {
                        let n: usize = n
                            .parse()
                            .ok()
                            .filter(|&n| n > 0)
                            .ok_or_else(|| bad(format!("{w}: a whole number above 0")))?;
                        p.max_concurrent = Some(p.max_concurrent.map_or(n, |m| m.min(n)));
                    }
                    Some(("share", n)) => {
                        p.share = n
                            .parse()
                            .ok()
                            .filter(|&n| (1..=1000).contains(&n))
                            .ok_or_else(|| bad(format!("{w}: a whole number from 1 to 1000")))?;
                    }
                    _ => {
                        return Err(bad(format!(
                            "unknown option {w:?} (batch-only, max-concurrent=N, share=N)"
                        )))
                    }
                }
            }
        }
        Ok(t)
    }

    /// Reads and parses the file at `path`.
    pub fn read(path: &Path) -> Result<Tenants, TenantsError> {
        let text = std::fs::read_to_string(path).map_err(|source| TenantsError::Read {
            path: path.to_owned(),
            source,
        })?;
        Tenants::parse(&text, path)
    }

    /// The tenant whose token hashes to `token`'s hash. Every stored hash is compared, in
    /// constant time, whether or not an earlier one matched.
    pub fn by_token(&self, token: &str) -> Option<&Tenant> {
        let d = sha256(token.as_bytes());
        let mut found = None;
        for (h, tenant) in &self.tokens {
            if bool::from(h.ct_eq(&d)) {
                found = Some(tenant);
            }
        }
        found
    }

    /// The policy of `tenant` (the default for a tenant the file does not name).
    pub fn policy(&self, tenant: &Tenant) -> Policy {
        self.policies.get(tenant).copied().unwrap_or_default()
    }

    /// Tokens on file.
    pub fn token_count(&self) -> usize {
        self.tokens.len()
    }
}

/// The server's authentication: off (every request is the anonymous tenant), or on with a
/// tenants file and/or a client CA whose certificates name tenants.
#[derive(Debug, Clone)]
pub struct Auth {
    tenants: Option<Arc<RwLock<Arc<Tenants>>>>,
    certificates: bool,
}

impl Auth {
    /// No authentication: every caller is anonymous (development).
    pub fn off() -> Auth {
        Auth {
            tenants: None,
            certificates: false,
        }
    }

    /// Authentication by the tenants file at `tenants` (tokens and policies, reloaded when
    /// it changes) and/or by client certificates (`certificates`: the server verifies them
    /// against `--tls-client-ca`). Off when neither is given. Must run inside a Tokio
    /// runtime when `tenants` is given: the reload task is spawned on it.
    pub fn new(tenants: Option<&Path>, certificates: bool) -> Result<Auth, TenantsError> {
        let Some(path) = tenants else {
            return Ok(Auth {
                tenants: None,
                certificates,
            });
        };
        let first = Tenants::read(path)?;
        tracing::info!(
            path = %path.display(),
            tokens = first.token_count(),
            "tenants file loaded"
        );
        let shared = Arc::new(RwLock::new(Arc::new(first)));
        tokio::spawn(reload(
            path.to_owned(),
            Arc::downgrade(&shared),
            RELOAD_INTERVAL,
        ));
        Ok(Auth {
            tenants: Some(shared),
            certificates,
        })
    }

    /// True when requests must carry credentials.
    pub fn is_on(&self) -> bool {
        self.tenants.is_some() || self.certificates
    }

    fn current(&self) -> Option<Arc<Tenants>> {
        self.tenants
            .as_ref()
            .map(|t| Arc::clone(&t.read().unwrap_or_else(std::sync::PoisonError::into_inner)))
    }

    /// The caller of a request with `metadata` and the client certificate chain TLS verified
    /// (`peer`, leaf first), or UNAUTHENTICATED.
    pub fn authenticate(
        &self,
        metadata: &MetadataMap,
        peer: Option<&[tonic::transport::CertificateDer<'static>]>,
    ) -> Result<Caller, Status> {
        let asked = Priority::of(metadata)?;
        if !self.is_on() {
            return Ok(Caller::anonymous(asked));
        }
        let tenants = self.current().unwrap_or_default();
        if let Some(value) = metadata.get("authorization") {
            let token = value
                .to_str()
                .ok()
                .and_then(|v| {
                    let (scheme, rest) = v.trim().split_once(' ')?;
                    scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
                })
                .filter(|t| !t.is_empty())
                .ok_or_else(|| {
                    refuse(
                        "malformed",
                        "the authorization metadata is not \"Bearer TOKEN\"",
                    )
                })?;
            let tenant = tenants
                .by_token(token)
                .ok_or_else(|| refuse("unknown", "unknown or revoked token"))?;
            return Ok(Caller::new(tenant.clone(), asked, tenants.policy(tenant)));
        }
        if self.certificates {
            if let Some(leaf) = peer.and_then(<[_]>::first) {
                let tenant = tenant_of_certificate(leaf).ok_or_else(|| {
                    refuse(
                        "malformed",
                        "the client certificate names no usable tenant (its subject's CN)",
                    )
                })?;
                let policy = tenants.policy(&tenant);
                return Ok(Caller::new(tenant, asked, policy));
            }
        }
        Err(refuse(
            "missing",
            "no credentials: send \"authorization: Bearer TOKEN\" metadata or a client \
             certificate",
        ))
    }
}

fn refuse(reason: &'static str, message: &str) -> Status {
    metrics::counter!(REFUSALS, "reason" => reason).increment(1);
    Status::unauthenticated(message)
}

/// The tenant a verified client certificate names: its subject's common name.
pub fn tenant_of_certificate(der: &[u8]) -> Option<Tenant> {
    let (_, cert) = x509_parser::parse_x509_certificate(der).ok()?;
    let cn = cert.subject().iter_common_name().next()?.as_str().ok()?;
    Tenant::named(cn).ok()
}

/// Reads `path` every `interval` and swaps in what it holds whenever its content changed
/// and parses; ends when the [`Auth`] is dropped.
async fn reload(path: PathBuf, shared: std::sync::Weak<RwLock<Arc<Tenants>>>, interval: Duration) {
    let mut last = std::fs::read(&path).ok();
    loop {
        tokio::time::sleep(interval).await;
        let Some(shared) = shared.upgrade() else {
            return;
        };
        let now = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) => {
                // A Secret being swapped can be absent for a moment: keep the last good one.
                tracing::warn!(path = %path.display(), error = %e, "cannot read the tenants file; keeping the last one");
                continue;
            }
        };
        if last.as_deref() == Some(&now[..]) {
            continue;
        }
        match Tenants::parse(&String::from_utf8_lossy(&now), &path) {
            Ok(t) => {
                tracing::info!(path = %path.display(), tokens = t.token_count(), "tenants file reloaded");
                metrics::counter!(RELOADS, "result" => "ok").increment(1);
                *shared
                    .write()
                    .unwrap_or_else(std::sync::PoisonError::into_inner) = Arc::new(t);
            }
            Err(e) => {
                tracing::error!(error = %e, "the tenants file does not parse; keeping the last good one");
                metrics::counter!(RELOADS, "result" => "error").increment(1);
            }
        }
        last = Some(now);
    }
}

/// The interceptor in front of a service: authenticates every call and leaves its
/// [`Caller`] in the request's extensions for the handler.
#[derive(Debug, Clone)]
pub struct Authenticate(pub Auth);

impl tonic::service::Interceptor for Authenticate {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, Status> {
        let peer = req.peer_certs();
        let caller = self
            .0
            .authenticate(req.metadata(), peer.as_deref().map(Vec::as_slice))?;
        req.extensions_mut().insert(caller);
        Ok(req)
    }
}

/// The caller [`Authenticate`] left on `req`; anonymous and interactive for a service built
/// without it (tests that call a handler directly).
pub fn caller_of<T>(req: &tonic::Request<T>) -> Caller {
    req.extensions()
        .get::<Caller>()
        .cloned()
        .unwrap_or_else(|| Caller::anonymous(Priority::of(req.metadata()).unwrap_or_default()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "\
# comment
artists  HASH_A
farm     HASH_B  batch-only max-concurrent=2 share=3  # trailing
ci       -       max-concurrent=1
";

    fn file() -> String {
        FILE.replace("HASH_A", &token_hash("secret-a"))
            .replace("HASH_B", &format!("sha256:{}", token_hash("secret-b")))
    }

    fn md(pairs: &[(&'static str, &str)]) -> MetadataMap {
        let mut m = MetadataMap::new();
        for (k, v) in pairs {
            m.insert(*k, v.parse().unwrap());
        }
        m
    }

    #[test]
    fn the_tenants_file_parses_with_its_options() {
        let t = Tenants::parse(&file(), Path::new("t")).unwrap();
        assert_eq!(t.token_count(), 2);
        assert_eq!(t.by_token("secret-a").unwrap().as_str(), "artists");
        assert_eq!(t.by_token("secret-b").unwrap().as_str(), "farm");
        assert!(t.by_token("secret-c").is_none());
        let farm = t.policy(&Tenant::named("farm").unwrap());
        assert!(farm.batch_only);
        assert_eq!((farm.max_concurrent, farm.share), (Some(2), 3));
        let ci = t.policy(&Tenant::named("ci").unwrap());
        assert_eq!(ci.max_concurrent, Some(1));
    }

    #[test]
    fn bad_lines_are_refused_with_their_line_and_without_the_secret() {
        for (bad, line) in [
            ("artists", 1),
            ("# x\nartists not-a-hash", 2),
            ("a b c", 1),
            ("bad name! -", 1),
            ("ci - max-concurrent=0", 1),
            ("ci - share=x", 1),
            ("ci - fast", 1),
        ] {
            let e = Tenants::parse(bad, Path::new("t")).unwrap_err();
            match &e {
                TenantsError::Line { line: l, .. } => assert_eq!(*l, line, "{bad:?}: {e}"),
                _ => panic!("{bad:?}: {e}"),
            }
        }
        let e = Tenants::parse("artists my-secret-token", Path::new("t")).unwrap_err();
        assert!(!e.to_string().contains("my-secret-token"), "{e}");
    }

    #[tokio::test]
    async fn tokens_name_tenants_and_anything_else_is_unauthenticated() {
        let dir = std::env::temp_dir().join(format!("meshpad-auth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("tenants");
        std::fs::write(&path, file()).unwrap();
        let auth = Auth::new(Some(&path), false).unwrap();
        let ok = auth
            .authenticate(&md(&[("authorization", "Bearer secret-a")]), None)
            .unwrap();
        assert_eq!(
            (ok.tenant.as_str(), ok.priority),
            ("artists", Priority::Interactive)
        );
        let farm = auth
            .authenticate(&md(&[("authorization", "bearer  secret-b ")]), None)
            .unwrap();
        assert_eq!(
            (farm.tenant.as_str(), farm.priority),
            ("farm", Priority::Batch)
        );
        for m in [
            md(&[]),
            md(&[("authorization", "Bearer wrong")]),
            md(&[("authorization", "Basic c2VjcmV0LWE=")]),
            md(&[("authorization", "Bearer ")]),
        ] {
            let s = auth.authenticate(&m, None).unwrap_err();
            assert_eq!(s.code(), tonic::Code::Unauthenticated, "{m:?}");
            assert!(!s.message().contains("secret"), "{s:?}");
        }
        // Off: everyone is anonymous.
        let c = Auth::off().authenticate(&md(&[]), None).unwrap();
        assert_eq!(c.tenant, Tenant::anonymous());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(start_paused = true)]
    async fn a_changed_file_is_reloaded_and_a_broken_one_ignored() {
        let dir = std::env::temp_dir().join(format!("meshpad-reload-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("tenants");
        std::fs::write(&path, file()).unwrap();
        let auth = Auth::new(Some(&path), false).unwrap();
        let a = md(&[("authorization", "Bearer secret-a")]);
        assert!(auth.authenticate(&a, None).is_ok());
        // Broken: the last good file stays.
        std::fs::write(&path, "artists nonsense").unwrap();
        tokio::time::sleep(RELOAD_INTERVAL * 2).await;
        assert!(auth.authenticate(&a, None).is_ok());
        // Revoked: artists' line removed.
        std::fs::write(&path, format!("farm {}\n", token_hash("secret-b"))).unwrap();
        tokio::time::sleep(RELOAD_INTERVAL * 2).await;
        assert_eq!(
            auth.authenticate(&a, None).unwrap_err().code(),
            tonic::Code::Unauthenticated
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_certificate_names_its_tenant_by_common_name() {
        let mut params = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, "render-farm");
        let key = rcgen::KeyPair::generate().unwrap();
        let cert = params.self_signed(&key).unwrap();
        assert_eq!(
            tenant_of_certificate(cert.der()).unwrap().as_str(),
            "render-farm"
        );
        assert!(tenant_of_certificate(b"not a certificate").is_none());
    }
}
