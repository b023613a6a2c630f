//! Who may call and who goes first, across processes: bearer tokens from a tenants file
//! (missing, wrong, revoked after a reload), client certificates (none, plain text, another
//! CA), mutual TLS between the orchestrator and the model services, a batch storm beside one
//! interactive client, and one tenant at its limit beside another. Certificates are made by
//! the tests (rcgen); no private key is committed. No assertion reads the clock: latencies
//! under the storm are printed beside the same client's alone, for the benchmark to report.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_api::{convert, pb};
use meshpad_e2e::{metric_sum, metrics, repo, runtime, Cluster, Flags};
use meshpad_server::auth::token_hash;
use meshpad_server::client::{self, AuthChannel, Credentials};
use meshpad_server::Priority;
use meshpad_sketch::{Camera, StrokeSet, View};
use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair,
};
use tonic::Code;

/// A certificate authority of a test, and the PEM files it writes.
struct Ca {
    issuer: CertifiedIssuer<'static, KeyPair>,
    dir: PathBuf,
}

impl Ca {
    fn new(dir: &Path, name: &str) -> Ca {
        std::fs::create_dir_all(dir).unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name.push(DnType::CommonName, name);
        let issuer = CertifiedIssuer::self_signed(p, KeyPair::generate().unwrap()).unwrap();
        std::fs::write(dir.join(format!("{name}.pem")), issuer.pem()).unwrap();
        Ca {
            issuer,
            dir: dir.to_owned(),
        }
    }

    fn pem(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.pem"))
    }

    /// A client certificate naming `cn` (and valid for localhost): its cert and key files.
    fn client(&self, cn: &str) -> (PathBuf, PathBuf) {
        let mut p = CertificateParams::new(vec!["localhost".to_owned()]).unwrap();
        p.distinguished_name.push(DnType::CommonName, cn);
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ClientAuth,
            ExtendedKeyUsagePurpose::ServerAuth,
        ];
        let key = KeyPair::generate().unwrap();
        let cert = p.signed_by(&key, &self.issuer).unwrap();
        let (c, k) = (
            self.dir.join(format!("{cn}.crt")),
            self.dir.join(format!("{cn}.key")),
        );
        std::fs::write(&c, cert.pem()).unwrap();
        std::fs::write(&k, key.serialize_pem()).unwrap();
        (c, k)
    }
}

/// A self-signed server certificate for localhost: the TLS of every service.
fn server_cert(dir: &Path) -> (PathBuf, PathBuf) {
    std::fs::create_dir_all(dir).unwrap();
    let c = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
    let (cert, key) = (dir.join("server.crt"), dir.join("server.key"));
    std::fs::write(&cert, c.cert.pem()).unwrap();
    std::fs::write(&key, c.signing_key.serialize_pem()).unwrap();
    (cert, key)
}

fn dir(name: &str) -> PathBuf {
    let d = repo().join("target/tmp/e2e-certs").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A client of `url` with `token`, `priority`, and TLS verified against `ca` presenting
/// `identity` when given.
fn client_of(
    url: &str,
    ca: Option<&Path>,
    identity: Option<(&Path, &Path)>,
    token: Option<&str>,
    priority: Priority,
) -> OrchestratorClient<AuthChannel> {
    let tls = client::tls_with_identity(ca, identity).unwrap();
    let channel = client::single(url, tls.as_ref()).unwrap();
    OrchestratorClient::new(client::with_credentials(
        channel,
        Credentials::new(token, priority).unwrap(),
    ))
    .max_decoding_message_size(64 << 20)
    .max_encoding_message_size(64 << 20)
}

fn view() -> Option<pb::View> {
    Some(convert::view(&Camera::view(View::TopFrontLeft)))
}

fn render() -> pb::RenderSketchRequest {
    pb::RenderSketchRequest {
        mesh: Some(pb::Mesh {
            positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            indices: vec![0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3],
        }),
        view: view(),
    }
}

fn generate(seed: u64, max_faces: u32) -> pb::GenerateRequest {
    pb::GenerateRequest {
        sketch: Some(pb::Sketch {
            png: std::fs::read(repo().join("examples/sketches/chair.png")).unwrap(),
            view: view(),
            kind: pb::SketchKind::Drawing as i32,
        }),
        sampling: Some(pb::Sampling {
            seed,
            candidates: Some(1),
            max_faces: Some(max_faces),
            ..Default::default()
        }),
        output: None,
    }
}

/// What a client reports for a connection the server closed at the transport (a broken
/// HTTP/2 preface, a failed or refused TLS handshake): never OK, never a handler's status.
const TRANSPORT: &[Code] = &[
    Code::Unknown,
    Code::Unavailable,
    Code::Internal,
    Code::Cancelled,
];

async fn render_code(c: &mut OrchestratorClient<AuthChannel>) -> Code {
    let mut r = tonic::Request::new(render());
    r.set_timeout(Duration::from_secs(20));
    c.render_sketch(r)
        .await
        .err()
        .map_or(Code::Ok, |s| s.code())
}

/// Requests the orchestrator answered in its handlers (any code): refused calls never get
/// there.
async fn served(cluster: &Cluster) -> f64 {
    let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
    metric_sum(&m, "meshpad_request_count")
}

/// The three services, the orchestrator reading the tenants file `lines` (written in the
/// test's own folder `name`, whose path is returned so a test can rewrite it).
fn with_tenants(name: &str, lines: &str) -> (PathBuf, Cluster) {
    let tenants = dir(name).join("tenants");
    std::fs::write(&tenants, lines).unwrap();
    let cluster = Cluster::start(
        name,
        Flags {
            orchestrator: vec!["--tenants".into(), tenants.display().to_string()],
            ..Flags::default()
        },
    )
    .unwrap();
    (tenants, cluster)
}

#[test]
fn tokens_missing_wrong_or_revoked_are_refused_and_nothing_is_served() {
    let (a, b) = ("artist-token-3f9a", "farm-token-77c1");
    let (tenants, cluster) = with_tenants(
        "tokens",
        &format!(
            "artists {}\nfarm {} batch-only\n",
            token_hash(a),
            token_hash(b)
        ),
    );
    let url = cluster.orchestrator.url.clone();
    let rt = runtime();
    rt.block_on(async {
        // Health stays open to probes without credentials (Cluster::start waited on it).
        assert_eq!(
            meshpad_e2e::health(&url, "").await.unwrap(),
            Some(tonic_health::pb::health_check_response::ServingStatus::Serving)
        );
        let before = served(&cluster).await;
        for token in [None, Some("not-a-token"), Some("")] {
            let mut c = client_of(&url, None, None, token, Priority::Interactive);
            assert_eq!(
                render_code(&mut c).await,
                Code::Unauthenticated,
                "{token:?}"
            );
        }
        assert_eq!(served(&cluster).await, before, "a refused call was served");
        let mut artist = client_of(&url, None, None, Some(a), Priority::Interactive);
        assert_eq!(render_code(&mut artist).await, Code::Ok);
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        assert!(m.contains("tenant=\"artists\""), "{m}");
        assert!(metric_sum(&m, "meshpad_auth_refusals_total") >= 3.0, "{m}");

        // Revoke the artists' token: once the file is read again it is refused, while the
        // farm's goes on.
        std::fs::write(&tenants, format!("farm {} batch-only\n", token_hash(b))).unwrap();
        let end = Instant::now() + Duration::from_secs(30);
        while render_code(&mut artist).await == Code::Ok {
            assert!(Instant::now() < end, "the revoked token still works");
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        assert_eq!(render_code(&mut artist).await, Code::Unauthenticated);
        let mut farm = client_of(&url, None, None, Some(b), Priority::Interactive);
        assert_eq!(render_code(&mut farm).await, Code::Ok);
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        // The farm is batch-only: its interactive ask ran as batch.
        assert!(
            m.lines()
                .any(|l| l.contains("tenant=\"farm\"") && l.contains("priority=\"batch\"")),
            "{m}"
        );
    });
    let log = cluster.orchestrator.log();
    for secret in [a, b, "not-a-token"] {
        assert!(!log.contains(secret), "a token reached the log");
    }
}

#[test]
fn mutual_tls_names_the_tenant_and_refuses_plain_text_and_other_cas() {
    let d = dir("mtls");
    let (cert, key) = server_cert(&d);
    let ca = Ca::new(&d, "clients-ca");
    let other = Ca::new(&d.join("other"), "other-ca");
    let studio = ca.client("studio");
    let intruder = other.client("studio");
    // The model services require a certificate of the same CA; the orchestrator presents one.
    let orch = ca.client("meshpad-orchestrator");
    let require = |extra: Vec<String>| {
        let mut v = vec![
            "--tls-client-ca".to_owned(),
            ca.pem("clients-ca").display().to_string(),
        ];
        v.extend(extra);
        v
    };
    let cluster = Cluster::start(
        "mtls",
        Flags {
            tls: Some((cert.clone(), key)),
            addition: require(vec![]),
            deletion: require(vec![]),
            orchestrator: require(vec![
                "--tls-client-cert".into(),
                orch.0.display().to_string(),
                "--tls-client-key".into(),
                orch.1.display().to_string(),
            ]),
            ..Flags::default()
        },
    )
    .unwrap();
    let url = cluster.orchestrator.url.clone();
    let rt = runtime();
    rt.block_on(async {
        let before = served(&cluster).await;
        let plain = url.replace("https://localhost", "http://127.0.0.1");
        // Plain text and another CA's certificate fail at the transport: the server closes
        // the connection, which the client reports as one of TRANSPORT depending on when it
        // notices (in TLS 1.3 a refused client certificate shows only on the first read after
        // the handshake); TLS without a certificate gets through to health, but its
        // API call is UNAUTHENTICATED. None reaches a handler.
        let cases: [(&str, OrchestratorClient<AuthChannel>, &[Code]); 3] = [
            (
                "plain text",
                client_of(&plain, None, None, None, Priority::Interactive),
                TRANSPORT,
            ),
            (
                "TLS without a certificate",
                client_of(&url, Some(&cert), None, None, Priority::Interactive),
                &[Code::Unauthenticated],
            ),
            (
                "a certificate of another CA",
                client_of(
                    &url,
                    Some(&cert),
                    Some((&intruder.0, &intruder.1)),
                    None,
                    Priority::Interactive,
                ),
                TRANSPORT,
            ),
        ];
        for (what, mut c, want) in cases {
            let got = render_code(&mut c).await;
            assert!(
                want.contains(&got),
                "{what}: {got:?}, expected one of {want:?}"
            );
        }
        assert_eq!(served(&cluster).await, before, "a refused call was served");

        // A certificate of the client CA: served, as its tenant, through model services that
        // in turn accept only the orchestrator's certificate.
        let mut c = client_of(
            &url,
            Some(&cert),
            Some((&studio.0, &studio.1)),
            None,
            Priority::Interactive,
        );
        assert_eq!(render_code(&mut c).await, Code::Ok);
        let mut r = tonic::Request::new(generate(1, 12));
        r.set_timeout(Duration::from_secs(120));
        c.generate(r).await.unwrap();
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        assert!(m.contains("tenant=\"studio\""), "{m}");

        // The addition service refuses a caller without the CA's certificate.
        let addition = cluster.addition.url.clone();
        let tls = client::tls(Some(&cert)).unwrap();
        let ch = client::single(&addition, tls.as_ref()).unwrap();
        let mut r = tonic::Request::new(pb::ModelInfoRequest {});
        r.set_timeout(Duration::from_secs(10));
        let refused = pb::addition_client::AdditionClient::new(ch)
            .info(r)
            .await
            .unwrap_err();
        assert!(TRANSPORT.contains(&refused.code()), "{refused:?}");
    });
}

/// An erase-the-top Edit of a chair generated through `c`.
async fn edit_fixture(c: &mut OrchestratorClient<AuthChannel>) -> pb::EditRequest {
    let mut r = tonic::Request::new(generate(7, 40));
    r.set_timeout(Duration::from_secs(120));
    let result = c.generate(r).await.unwrap().into_inner();
    let mesh = result.mesh.clone().unwrap();
    let out = convert::edit_outcome(result).unwrap();
    let old = out.sketch.clone();
    let mut new = old.clone();
    for y in 0..old.height() / 3 {
        for x in 0..old.width() {
            new.set(i64::from(x), i64::from(y), false);
        }
    }
    pb::EditRequest {
        mesh: Some(mesh),
        view: Some(convert::view(&out.camera)),
        old_sketch: StrokeSet::keep_only(old).to_png(),
        new_sketch: StrokeSet::keep_only(new).to_png(),
        sampling: Some(pb::Sampling {
            seed: 3,
            candidates: Some(1),
            max_faces: Some(20),
            ..Default::default()
        }),
        output: None,
        deletion_rule: None,
    }
}

/// `n` Edits one after another; each one's latency (every one must succeed).
async fn edits(
    c: &mut OrchestratorClient<AuthChannel>,
    req: &pb::EditRequest,
    n: usize,
) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 0..n {
        let mut r = tonic::Request::new(req.clone());
        r.set_timeout(Duration::from_secs(120));
        let t = Instant::now();
        if let Err(s) = c.edit(r).await {
            panic!("interactive edit {i} failed under the storm: {s:?}");
        }
        out.push(t.elapsed().as_secs_f64());
    }
    out
}

fn p50(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn a_batch_storm_leaves_every_interactive_edit_served() {
    let cluster = Cluster::start(
        "storm",
        Flags {
            orchestrator: ["--max-concurrent", "4", "--max-queue", "64"]
                .map(String::from)
                .to_vec(),
            ..Flags::default()
        },
    )
    .unwrap();
    let url = cluster.orchestrator.url.clone();
    let rt = runtime();
    rt.block_on(async {
        let mut artist = client_of(&url, None, None, None, Priority::Interactive);
        let req = edit_fixture(&mut artist).await;
        let alone = edits(&mut artist, &req, 3).await;

        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let storm: Vec<_> = (0..16)
            .map(|i| {
                let (url, stop) = (url.clone(), Arc::clone(&stop));
                tokio::spawn(async move {
                    let mut c = client_of(&url, None, None, None, Priority::Batch);
                    let mut codes = Vec::new();
                    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                        let mut r = tonic::Request::new(generate(100 + i, 30));
                        r.set_timeout(Duration::from_secs(300));
                        codes.push(c.generate(r).await.err().map_or(Code::Ok, |s| s.code()));
                    }
                    codes
                })
            })
            .collect();
        // The storm is under way once batch work runs and waits at the orchestrator.
        let end = Instant::now() + Duration::from_secs(60);
        loop {
            let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
            if metric_sum(&m, "meshpad_admission_waiting") >= 1.0 {
                break;
            }
            assert!(Instant::now() < end, "the storm never queued: {m}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let stormy = edits(&mut artist, &req, 5).await;
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        let mut batch = std::collections::BTreeMap::<String, usize>::new();
        for t in storm {
            for c in t.await.unwrap() {
                *batch.entry(format!("{c:?}")).or_default() += 1;
            }
        }
        // Batch work was served too (it is slowed, not shut out).
        assert!(batch.get("Ok").copied().unwrap_or(0) >= 1, "{batch:?}");
        eprintln!(
            "interactive Edit p50: {:.3} s alone, {:.3} s beside 16 batch clients \
             (alone {alone:?}, storm {stormy:?}); batch codes {batch:?}",
            p50(&alone),
            p50(&stormy)
        );
    });
}

#[test]
fn a_tenant_at_its_limit_does_not_stop_another() {
    let (ci, artists) = ("ci-token-0d2e", "artists-token-9b44");
    let (_, cluster) = with_tenants(
        "limits",
        &format!(
            "ci {} max-concurrent=1\nartists {}\n",
            token_hash(ci),
            token_hash(artists)
        ),
    );
    let url = cluster.orchestrator.url.clone();
    let rt = runtime();
    rt.block_on(async {
        // ci's first request holds its one place...
        let mut first = client_of(&url, None, None, Some(ci), Priority::Interactive);
        let holding = tokio::spawn(async move {
            let mut r = tonic::Request::new(generate(1, 200));
            r.set_timeout(Duration::from_secs(300));
            first.generate(r).await.map(drop)
        });
        let end = Instant::now() + Duration::from_secs(60);
        loop {
            let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
            if metric_sum(&m, "meshpad_requests_running") >= 1.0 {
                break;
            }
            assert!(Instant::now() < end, "ci's request never ran: {m}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // ...so its second is refused at once, with a retry delay...
        let mut second = client_of(&url, None, None, Some(ci), Priority::Interactive);
        let mut r = tonic::Request::new(generate(2, 10));
        r.set_timeout(Duration::from_secs(300));
        let refused = second.generate(r).await.unwrap_err();
        assert_eq!(refused.code(), Code::ResourceExhausted, "{refused:?}");
        assert!(
            meshpad_api::status::retry_after(&refused).is_some(),
            "{refused:?}"
        );
        // ...while the artists' request runs beside it and succeeds.
        let mut other = client_of(&url, None, None, Some(artists), Priority::Interactive);
        let mut r = tonic::Request::new(generate(3, 10));
        r.set_timeout(Duration::from_secs(300));
        other.generate(r).await.unwrap();
        holding.await.unwrap().unwrap();
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        assert!(
            m.lines()
                .any(|l| l.starts_with("meshpad_admission_rejections_total")
                    && l.contains("tenant_limit")),
            "{m}"
        );
    });
}
