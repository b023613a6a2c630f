//! `meshpad-addition`: the addition model behind `meshpad.v1.Addition`.
//!
//! Owns the service: request validation before any queueing, admission by the priority and
//! tenant the orchestrator forwards, step-level continuous batching of every candidate of
//! every request, interactive first and batch shared fairly between tenants ([`scheduler`]), faces streamed as
//! they are generated, deadlines and cancellation (a caller that goes away stops its
//! sequences within one step), health (NOT_SERVING until the weights are loaded and a
//! warm-up generation has run). It does not own the model or decoding (`meshpad-engine`) or
//! the plumbing (`meshpad-server`).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod scheduler;

use std::net::SocketAddr;
use std::path::Path;
use std::pin::Pin;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use meshpad_api::{convert, pb, status};
use meshpad_engine::backend::select::Selected;
use meshpad_engine::{Backend, SamplingParams};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::local::{default_models_dir, load_addition, DEFAULT_MAX_BATCH};
use meshpad_pipeline::{AddRequest, Added, SketchHold};
use meshpad_server::metrics::observe;
use meshpad_server::{
    deadline, Caller, CommonArgs, Drain, FairAdmission, FairPermit, Health, ModelArgs,
};
use meshpad_sketch::{Bitmap, Camera, StrokeSet};
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::scheduler::{Event, Job, Scheduler};

/// The full name of the service, as health reports it.
pub const SERVICE: &str = "meshpad.v1.Addition";

/// The addition service's flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "meshpad-addition",
    version,
    about = "The MeshPad addition model service (gRPC)"
)]
pub struct Args {
    /// Address to serve gRPC on.
    #[arg(long, env = "MESHPAD_LISTEN", default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    /// Sequences (candidates) decoded together in one batch.
    #[arg(long, env = "MESHPAD_MAX_BATCH", default_value_t = DEFAULT_MAX_BATCH)]
    pub max_batch: usize,
    /// Sequences of batch requests in the decode batch at most (default: three quarters of
    /// --max-batch), so interactive requests always find room to join at once.
    #[arg(long, env = "MESHPAD_BATCH_MAX_SEQUENCES")]
    pub batch_max_sequences: Option<usize>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub model: ModelArgs,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub common: CommonArgs,
}

struct Loaded {
    scheduler: Scheduler,
    info: pb::ModelInfo,
}

/// The `meshpad.v1.Addition` implementation.
#[derive(Clone)]
pub struct AdditionService {
    loaded: Arc<OnceLock<Loaded>>,
    admission: FairAdmission,
}

impl std::fmt::Debug for AdditionService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AdditionService")
            .field("loaded", &self.loaded.get().is_some())
            .finish_non_exhaustive()
    }
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::AdditionEvent, Status>> + Send>>;

impl AdditionService {
    fn loaded(&self) -> Result<&Loaded, Status> {
        self.loaded
            .get()
            .ok_or_else(|| Status::unavailable("the addition model is still loading"))
    }

    /// Validates, admits and submits; the events of the job come back on the receiver.
    async fn start(
        &self,
        req: Request<pb::AdditionRequest>,
    ) -> Result<(FairPermit, mpsc::UnboundedReceiver<Event>, Option<Instant>), Status> {
        let deadline = deadline::of(req.metadata());
        let caller = Caller::forwarded(req.metadata());
        let loaded = self.loaded()?;
        let request = convert::addition_request(req.get_ref(), loaded.info.image_size)
            .map_err(|e| status::from_pipeline(&e))?;
        let permit = deadline::within(deadline, self.admission.admit(&caller)).await?;
        let (tx, rx) = mpsc::unbounded_channel();
        loaded
            .scheduler
            .submit(Job {
                request,
                events: tx,
                span: tracing::Span::current(),
                caller,
            })
            .map_err(|e| status::from_model(&e, "addition"))?;
        Ok((permit, rx, deadline))
    }
}

async fn until_done(rx: &mut mpsc::UnboundedReceiver<Event>) -> Result<Added, Status> {
    while let Some(e) = rx.recv().await {
        if let Event::Done(r) = e {
            return (*r).map_err(|e| status::from_model(&e, "addition"));
        }
    }
    Err(Status::internal("the batching thread dropped the request"))
}

fn face_event(candidate: usize, face: &meshpad_engine::Face) -> pb::AdditionEvent {
    pb::AdditionEvent {
        event: Some(pb::addition_event::Event::Face(pb::FaceGenerated {
            candidate: candidate as u32,
            vertices: face.iter().flatten().copied().collect(),
        })),
    }
}

#[tonic::async_trait]
impl pb::addition_server::Addition for AdditionService {
    async fn info(
        &self,
        _: Request<pb::ModelInfoRequest>,
    ) -> Result<Response<pb::ModelInfo>, Status> {
        observe("Addition/Info", async {
            Ok(Response::new(self.loaded()?.info.clone()))
        })
        .await
    }

    async fn add(
        &self,
        req: Request<pb::AdditionRequest>,
    ) -> Result<Response<pb::AdditionResponse>, Status> {
        observe("Addition/Add", async {
            let (_permit, mut rx, deadline) = self.start(req).await?;
            let added = deadline::within(deadline, until_done(&mut rx)).await?;
            Ok(Response::new(convert::addition_response_pb(&added)))
        })
        .await
    }

    type AddStreamStream = EventStream;

    async fn add_stream(
        &self,
        req: Request<pb::AdditionRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let started = Instant::now();
        let (permit, mut rx, deadline) = match self.start(req).await {
            Ok(s) => s,
            Err(s) => {
                meshpad_server::metrics::record_request(
                    "Addition/AddStream",
                    s.code(),
                    started.elapsed(),
                );
                return Err(s);
            }
        };
        let (tx, out) = mpsc::channel::<Result<pb::AdditionEvent, Status>>(64);
        let span = tracing::Span::current();
        tokio::spawn(async move {
            let _permit = permit;
            let forward = async {
                while let Some(e) = rx.recv().await {
                    let msg = match e {
                        Event::Face { candidate, face } => face_event(candidate, &face),
                        Event::Progress {
                            tokens,
                            faces,
                            finished,
                        } => pb::AdditionEvent {
                            event: Some(pb::addition_event::Event::Progress(pb::Progress {
                                tokens: tokens as u32,
                                faces: faces as u32,
                                finished: finished as u32,
                            })),
                        },
                        Event::Done(r) => {
                            return (*r)
                                .map(|a| pb::AdditionEvent {
                                    event: Some(pb::addition_event::Event::Done(
                                        convert::addition_response_pb(&a),
                                    )),
                                })
                                .map_err(|e| status::from_model(&e, "addition"));
                        }
                    };
                    // The caller went away: dropping `rx` cancels the job.
                    tx.send(Ok(msg))
                        .await
                        .map_err(|_| Status::cancelled("caller gone"))?;
                }
                Err(Status::internal("the batching thread dropped the request"))
            };
            let last = deadline::within(deadline, forward).await;
            let code = last.as_ref().map_or_else(|s| s.code(), |_| tonic::Code::Ok);
            span.in_scope(|| {
                meshpad_server::metrics::record_request(
                    "Addition/AddStream",
                    code,
                    started.elapsed(),
                )
            });
            let _ = tx.send(last).await;
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(out),
        )))
    }
}

fn load(args: &Args) -> anyhow::Result<Loaded> {
    let dir = args.model.models.clone().unwrap_or_else(default_models_dir);
    match args.model.open_backend()? {
        Selected::Cpu(backend) => start(args, &dir, backend),
        Selected::Vulkan(backend) => start(args, &dir, backend),
    }
}

/// Loads the model onto `backend` and starts the batching thread.
fn start<B: Backend>(args: &Args, dir: &Path, backend: Arc<B>) -> anyhow::Result<Loaded> {
    let model = load_addition(dir, backend)?;
    let cfg = model.config().clone();
    let info = pb::ModelInfo {
        model_type: "addition".into(),
        image_size: cfg.image_size as u32,
        layout: meshpad_engine::layout::LAYOUT_VERSION.into(),
        max_seq_len: cfg.max_seq_len as u32,
        weights: dir.join("addition").display().to_string(),
    };
    let batch_max = args
        .batch_max_sequences
        .unwrap_or(args.max_batch.max(1) * 3 / 4);
    let scheduler = Scheduler::start(model, args.max_batch, batch_max)?;
    Ok(Loaded { scheduler, info })
}

/// A one-face generation through the batching thread, so the first request pays no
/// first-touch costs and the thread is known to work.
async fn warm_up(loaded: &Loaded) -> anyhow::Result<()> {
    let size = loaded.info.image_size;
    let mut edit = Bitmap::new(size, size);
    for i in size / 4..3 * size / 4 {
        edit.set(i64::from(i), i64::from(size / 2), true);
    }
    let (tx, mut rx) = mpsc::unbounded_channel();
    loaded.scheduler.submit(Job {
        request: AddRequest {
            kept: QuantizedMesh::empty(),
            strokes: StrokeSet {
                keep: Bitmap::new(size, size),
                edit,
            },
            camera: Camera::new(-30.0, 20.0)?,
            candidates: vec![SamplingParams::default()],
            use_speculator: true,
            max_faces: 1,
            min_new_tokens: 0,
            hold: SketchHold::Off,
            enough: 1,
        },
        events: tx,
        span: tracing::Span::current(),
        caller: Caller::anonymous(meshpad_server::Priority::Interactive),
    })?;
    until_done(&mut rx)
        .await
        .map_err(|s| anyhow::anyhow!("warm-up failed: {}", s.message()))?;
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
    let service = AdditionService {
        loaded: Arc::new(OnceLock::new()),
        admission: FairAdmission::new(args.common.bounds()),
    };
    let max = args.common.max_message_bytes();
    let routes = meshpad_server::serve::builder(&args.common)?
        .add_service(health_service)
        .add_service(meshpad_server::health::reflection()?)
        .add_service(meshpad_server::health::reflection_v1alpha()?)
        .add_service(
            pb::addition_server::AdditionServer::new(service.clone())
                .max_decoding_message_size(max)
                .max_encoding_message_size(max),
        );
    let loaded = Arc::clone(&service.loaded);
    let (h, d, a) = (health.clone(), drain.clone(), args.clone());
    let loading = tokio::spawn(async move {
        let start = Instant::now();
        let l = tokio::task::spawn_blocking(move || load(&a)).await??;
        warm_up(&l).await?;
        tracing::info!(
            weights = l.info.weights,
            image_size = l.info.image_size,
            seconds = start.elapsed().as_secs_f64(),
            "model loaded and warmed up"
        );
        let scheduler = l.scheduler.clone();
        let _ = loaded.set(l);
        d.ready(&h).await;
        // Without its batching thread the service can only fail: say so to the probes (a
        // liveness probe then restarts the process) and to new calls.
        tokio::spawn(async move {
            while scheduler.is_running() {
                tokio::time::sleep(std::time::Duration::from_millis(500)).await;
            }
            tracing::error!("the batching thread has stopped; reporting NOT_SERVING");
            h.set(false).await;
        });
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
