//! `meshpad-deletion`: the deletion model behind `meshpad.v1.Deletion`.
//!
//! Owns the service: request validation before any queueing, admission, the model pass on a
//! blocking thread (one at a time, its buffers reused across calls), deadlines and
//! cancellation, health (NOT_SERVING until the weights are loaded and one warm-up pass has
//! run). It does not own the model (`meshpad-engine`, through `meshpad-pipeline`'s
//! [`LocalDeleter`]) or the plumbing (`meshpad-server`).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use meshpad_api::{convert, pb, status};
use meshpad_engine::backend::select::Selected;
use meshpad_engine::{Backend, CancelToken};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::local::{default_models_dir, load_deletion};
use meshpad_pipeline::{DeleteRequest, Deleter, GenerationSettings, LocalDeleter, PipelineError};
use meshpad_server::metrics::{observe, DELETION_DURATION};
use meshpad_server::{deadline, Caller, CommonArgs, Drain, FairAdmission, Health, ModelArgs};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use tonic::{Request, Response, Status};

/// The full name of the service, as health reports it.
pub const SERVICE: &str = "meshpad.v1.Deletion";

/// The deletion service's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "meshpad-deletion",
    version,
    about = "The MeshPad deletion model service (gRPC)"
)]
pub struct Args {
    /// Address to serve gRPC on.
    #[arg(long, env = "MESHPAD_LISTEN", default_value = "127.0.0.1:50052")]
    pub listen: SocketAddr,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub model: ModelArgs,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub common: CommonArgs,
}

struct Loaded {
    deleter: Box<dyn Deleter>,
    info: pb::ModelInfo,
}

/// The `meshpad.v1.Deletion` implementation.
#[derive(Clone)]
pub struct DeletionService {
    loaded: Arc<OnceLock<Loaded>>,
    /// By the priority and tenant the orchestrator forwards: an artist's deletion does not
    /// queue behind a batch storm's.
    admission: FairAdmission,
}

impl std::fmt::Debug for DeletionService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeletionService")
            .field("loaded", &self.loaded.get().is_some())
            .finish_non_exhaustive()
    }
}

fn invalid(e: &PipelineError) -> Status {
    status::from_pipeline(e)
}

impl DeletionService {
    fn loaded(&self) -> Result<&Loaded, Status> {
        self.loaded
            .get()
            .ok_or_else(|| Status::unavailable("the deletion model is still loading"))
    }

    async fn delete(
        &self,
        req: Request<pb::DeletionRequest>,
    ) -> Result<pb::DeletionResponse, Status> {
        let deadline = deadline::of(req.metadata());
        let caller = Caller::forwarded(req.metadata());
        let loaded = self.loaded()?;
        let size = loaded.info.image_size;
        let r = req.into_inner();
        let mesh = convert::grid(r.mesh.as_ref(), "mesh").map_err(|e| invalid(&e))?;
        if mesh.is_empty() {
            return Err(status::invalid_argument("mesh", "has no faces to delete"));
        }
        let strokes =
            convert::planes(r.strokes.as_ref(), size, "strokes").map_err(|e| invalid(&e))?;
        let camera = convert::camera(r.view.as_ref(), "view").map_err(|e| invalid(&e))?;
        let rule = convert::deletion_rule(r.rule.as_deref(), "rule")
            .map_err(|e| invalid(&e))?
            .unwrap_or(GenerationSettings::shipped_default().deletion_rule);
        deadline::within(deadline, async {
            let _permit = self.admission.admit(&caller).await?;
            let cancel = CancelToken::new();
            let _cancel_on_drop = CancelOnDrop(cancel.clone());
            let loaded = Arc::clone(&self.loaded);
            let span = tracing::Span::current();
            let (mesh, d) = tokio::task::spawn_blocking(move || {
                let _enter = span.enter();
                let loaded = loaded.get().expect("checked above");
                let start = Instant::now();
                let d = loaded.deleter.delete(
                    &DeleteRequest {
                        mesh: &mesh,
                        strokes: &strokes,
                        camera,
                        rule,
                    },
                    &cancel,
                );
                metrics::histogram!(DELETION_DURATION).record(start.elapsed().as_secs_f64());
                d.map(|d| (mesh, d))
            })
            .await
            .map_err(|e| Status::internal(format!("the deletion pass failed: {e}")))?
            .map_err(|e| status::from_model(&e, "deletion"))?;
            let removed = d.face_deleted.iter().filter(|&&x| x).count();
            tracing::info!(faces = mesh.faces().len(), removed, rule = %rule, "deleted");
            Ok(convert::deletion_response_pb(&mesh, &d))
        })
        .await
    }
}

/// Cancels the model pass when the request's future is dropped (its caller went away or its
/// deadline passed).
struct CancelOnDrop(CancelToken);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

#[tonic::async_trait]
impl pb::deletion_server::Deletion for DeletionService {
    async fn info(
        &self,
        _: Request<pb::ModelInfoRequest>,
    ) -> Result<Response<pb::ModelInfo>, Status> {
        observe("Deletion/Info", async {
            Ok(Response::new(self.loaded()?.info.clone()))
        })
        .await
    }

    async fn delete(
        &self,
        req: Request<pb::DeletionRequest>,
    ) -> Result<Response<pb::DeletionResponse>, Status> {
        observe("Deletion/Delete", async {
            self.delete(req).await.map(Response::new)
        })
        .await
    }
}

fn load(model: &ModelArgs) -> anyhow::Result<Loaded> {
    let dir = model.models.clone().unwrap_or_else(default_models_dir);
    match model.open_backend()? {
        Selected::Cpu(backend) => start(&dir, backend),
        Selected::Vulkan(backend) => start(&dir, backend),
    }
}

/// Loads the model onto `backend` and runs it once.
fn start<B: Backend>(dir: &Path, backend: Arc<B>) -> anyhow::Result<Loaded> {
    let m = load_deletion(dir, backend)?;
    let cfg = m.config().clone();
    let info = pb::ModelInfo {
        model_type: "deletion".into(),
        image_size: cfg.image_size as u32,
        layout: meshpad_engine::layout::LAYOUT_VERSION.into(),
        max_seq_len: cfg.max_seq_len as u32,
        weights: dir.join("deletion").display().to_string(),
    };
    let deleter = LocalDeleter::new(m);
    warm_up(&deleter, info.image_size)?;
    Ok(Loaded {
        deleter: Box::new(deleter),
        info,
    })
}

/// One pass on a small mesh, so the first request does not pay for first-touch costs.
fn warm_up(deleter: &dyn Deleter, size: u32) -> anyhow::Result<()> {
    let mesh = QuantizedMesh::from_grid(
        vec![[10, 10, 10], [60, 10, 10], [10, 60, 10], [10, 10, 60]],
        vec![[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]],
    )?;
    let mut edit = Bitmap::new(size, size);
    for i in 0..size / 2 {
        edit.set(i64::from(i), i64::from(i), true);
    }
    let strokes = StrokeSet {
        keep: Bitmap::new(size, size),
        edit,
    };
    deleter.delete(
        &DeleteRequest {
            mesh: &mesh,
            strokes: &strokes,
            camera: Camera::new(-30.0, 20.0)?,
            rule: GenerationSettings::shipped_default().deletion_rule,
        },
        &CancelToken::new(),
    )?;
    Ok(())
}

/// Serves on `listener` until `drain` fires: NOT_SERVING while the model loads and warms up,
/// SERVING after.
pub async fn run(
    args: Args,
    listener: tokio::net::TcpListener,
    drain: Drain,
) -> anyhow::Result<()> {
    let (health, health_service) = Health::new(&[SERVICE]).await;
    drain.watch(&health);
    meshpad_server::serve::spawn_health(&args.common, health_service.clone(), &drain).await?;
    let service = DeletionService {
        loaded: Arc::new(OnceLock::new()),
        admission: FairAdmission::new(args.common.bounds()),
    };
    let max = args.common.max_message_bytes();
    let routes = meshpad_server::serve::builder(&args.common)?
        .add_service(health_service)
        .add_service(meshpad_server::health::reflection()?)
        .add_service(meshpad_server::health::reflection_v1alpha()?)
        .add_service(
            pb::deletion_server::DeletionServer::new(service.clone())
                .max_decoding_message_size(max)
                .max_encoding_message_size(max),
        );
    let loaded = Arc::clone(&service.loaded);
    let model = args.model.clone();
    let (h, d) = (health.clone(), drain.clone());
    let loading = tokio::spawn(async move {
        let start = Instant::now();
        let l = tokio::task::spawn_blocking(move || load(&model)).await??;
        tracing::info!(
            weights = l.info.weights,
            image_size = l.info.image_size,
            seconds = start.elapsed().as_secs_f64(),
            "model loaded and warmed up"
        );
        let _ = loaded.set(l);
        d.ready(&h).await;
        anyhow::Ok(())
    });
    meshpad_server::serve::run_with_startup(
        routes,
        listener,
        &drain,
        args.common.drain_timeout(),
        loading,
    )
    .await
}
