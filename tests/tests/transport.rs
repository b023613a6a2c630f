//! Telemetry and transport security across processes: traces reach an OpenTelemetry
//! collector when an endpoint is configured (a collector of our own, the OTLP trace service,
//! receives the orchestrator's request spans), and every hop can run over TLS.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshpad_api::{convert, pb};
use meshpad_e2e::{free_port, orchestrator, runtime, Cluster, Flags};
use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};

#[derive(Clone, Default)]
struct Collector {
    spans: Arc<Mutex<Vec<(String, String)>>>,
}

#[tonic::async_trait]
impl TraceService for Collector {
    async fn export(
        &self,
        req: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        let mut spans = self.spans.lock().unwrap();
        for rs in req.into_inner().resource_spans {
            let service = rs
                .resource
                .iter()
                .flat_map(|r| &r.attributes)
                .find(|a| a.key == "service.name")
                .and_then(|a| a.value.as_ref())
                .map(|v| format!("{:?}", v.value))
                .unwrap_or_default();
            for ss in rs.scope_spans {
                for s in ss.spans {
                    spans.push((service.clone(), s.name));
                }
            }
        }
        Ok(tonic::Response::new(ExportTraceServiceResponse::default()))
    }
}

#[test]
fn request_spans_are_exported_over_otlp() {
    let rt = runtime();
    let collector = Collector::default();
    let port = free_port().unwrap();
    let addr = format!("127.0.0.1:{port}").parse().unwrap();
    let c = collector.clone();
    rt.spawn(async move {
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(c))
            .serve(addr)
            .await
    });
    let cluster = Cluster::start(
        "otlp",
        Flags {
            orchestrator: vec!["--otlp-endpoint".into(), format!("http://{addr}")],
            ..Flags::default()
        },
    )
    .unwrap();
    rt.block_on(async {
        let mut client = orchestrator(&cluster.orchestrator.url).await.unwrap();
        client
            .render_sketch(pb::RenderSketchRequest {
                mesh: Some(pb::Mesh {
                    positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                    indices: vec![0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3],
                }),
                view: Some(convert::view(&meshpad_sketch::Camera::view(
                    meshpad_sketch::View::TopLeft,
                ))),
            })
            .await
            .unwrap();
    });
    // The batch exporter sends every few seconds.
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        let spans = collector.spans.lock().unwrap().clone();
        if spans
            .iter()
            .any(|(svc, name)| svc.contains("meshpad-orchestrator") && name == "request")
        {
            break;
        }
        assert!(
            Instant::now() < end,
            "no request span exported; got {spans:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn every_hop_can_run_over_tls() {
    let dir = meshpad_e2e::repo().join("target/tmp/e2e/tls-certs");
    std::fs::create_dir_all(&dir).unwrap();
    let c = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&cert, c.cert.pem()).unwrap();
    std::fs::write(&key, c.signing_key.serialize_pem()).unwrap();
    let cluster = Cluster::start(
        "tls",
        Flags {
            tls: Some((cert, key)),
            ..Flags::default()
        },
    )
    .unwrap();
    assert!(cluster.orchestrator.url.starts_with("https://"));
    runtime().block_on(async {
        let ca = cluster.ca.as_deref();
        let channel = meshpad_e2e::connect(&cluster.orchestrator.url, ca)
            .await
            .unwrap();
        let mut client = meshpad_api::pb::orchestrator_client::OrchestratorClient::new(channel);
        let png = std::fs::read(meshpad_e2e::repo().join("examples/sketches/chair.png")).unwrap();
        let view = Some(convert::view(&meshpad_sketch::Camera::view(
            meshpad_sketch::View::TopFrontLeft,
        )));
        let r = client
            .generate(pb::GenerateRequest {
                sketch: Some(pb::Sketch { png, view, kind: 0 }),
                sampling: Some(pb::Sampling {
                    seed: 0,
                    candidates: Some(1),
                    max_faces: Some(20),
                    ..Default::default()
                }),
                output: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(!r.mesh.unwrap().indices.is_empty());
        // Plain text to a TLS port is refused.
        let plain = cluster
            .orchestrator
            .url
            .replace("https://localhost", "http://127.0.0.1");
        let refused = match orchestrator(&plain).await {
            Err(_) => true,
            Ok(mut c) => c.generate(pb::GenerateRequest::default()).await.is_err(),
        };
        assert!(refused, "plain text was served on a TLS port");
    });
    // The command line as a client: it verifies the server with --tls-ca, and without it a
    // self-signed server is unreachable (exit 3), not trusted.
    let health = |ca: Option<&std::path::Path>| {
        let mut c = std::process::Command::new(meshpad_e2e::binary("meshpad").unwrap());
        c.args(["health", "--server", &cluster.orchestrator.url])
            .env_remove("MESHPAD_TLS_CA");
        if let Some(ca) = ca {
            c.arg("--tls-ca").arg(ca);
        }
        c.output().unwrap()
    };
    let ok = health(Some(&dir.join("cert.pem")));
    assert!(ok.status.success(), "{ok:?}");
    let untrusted = health(None);
    assert_eq!(untrusted.status.code(), Some(3), "{untrusted:?}");
}
