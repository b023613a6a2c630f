//! `meshpad.v1.Orchestrator`: each call (already authenticated: its [`Caller`] is in the
//! request's extensions) validates its request, is admitted by priority and tenant, and runs the
//! pipeline on a blocking thread over [`RemoteDeleter`] and [`RemoteAdder`] bound to the
//! call's deadline and request id. Nothing is kept between calls.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use meshpad_api::{convert, pb, status};
use meshpad_engine::CancelToken;
use meshpad_mesh::io::Format;
use meshpad_mesh::Mesh;
use meshpad_pipeline::input::{self, SketchKind};
use meshpad_pipeline::Library;
use meshpad_pipeline::{
    EditOutcome, Options, OutputFrame, Pipeline, PipelineError, Preview, PreviewUpdate,
    SequenceState, SequenceStep, Step,
};
use meshpad_server::auth::caller_of;
use meshpad_server::metrics::{observe_for, record_request_for};
use meshpad_server::{deadline, request_id, Admission, Caller, FairAdmission};
use meshpad_sketch::Camera;
use tokio::sync::mpsc;
use tokio_stream::{Stream, StreamExt};
use tonic::transport::Channel;
use tonic::{Request, Response, Status, Streaming};

use crate::remote::{CallContext, RemoteAdder, RemoteDeleter};

/// The model services and the sizes they agreed on.
#[derive(Debug, Clone)]
pub struct Backends {
    /// Channel to the addition service(s).
    pub addition: Channel,
    /// Channel to the deletion service(s).
    pub deletion: Channel,
    /// The sketch size both models read.
    pub image_size: u32,
}

/// The `meshpad.v1.Orchestrator` implementation.
#[derive(Debug, Clone)]
pub struct OrchestratorService {
    backends: Arc<tokio::sync::OnceCell<Backends>>,
    /// Calls that use the models: Generate, Edit, Add, Delete, ApplySequence; by priority
    /// and tenant.
    admission: FairAdmission,
    /// Calls this process does alone (RenderSketch, Import), so they never queue behind
    /// generations that take seconds.
    local: Admission,
    max_message_bytes: usize,
    /// The library whose items are generation candidates and whose shapes the shipped
    /// reranking reads; none: the model alone, ranked by stroke Chamfer.
    library: Option<Arc<Library>>,
}

struct Call {
    pipeline: Pipeline,
    deadline: Option<Instant>,
    caller: Caller,
}

/// Cancels the pipeline when the call's future is dropped (caller gone, deadline passed).
struct CancelOnDrop(CancelToken);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.cancel();
    }
}

fn invalid(e: PipelineError) -> Status {
    status::from_pipeline(&e)
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::EditEvent, Status>> + Send>>;

type ResultStream = Pin<Box<dyn Stream<Item = Result<pb::SequenceResult, Status>> + Send>>;

impl OrchestratorService {
    /// A service that answers UNAVAILABLE until `backends` is set; `admission` bounds the
    /// calls that use the models, `local` those that do not.
    pub fn new(
        backends: Arc<tokio::sync::OnceCell<Backends>>,
        admission: FairAdmission,
        local: Admission,
        max_message_bytes: usize,
    ) -> OrchestratorService {
        OrchestratorService {
            backends,
            admission,
            local,
            max_message_bytes,
            library: None,
        }
    }

    /// The same service with `library` ([`meshpad_pipeline::library`]).
    pub fn with_library(mut self, library: Option<Arc<Library>>) -> OrchestratorService {
        self.library = library;
        self
    }

    fn call<T>(&self, req: &Request<T>) -> Result<Call, Status> {
        let b = self
            .backends
            .get()
            .ok_or_else(|| Status::unavailable("the model services are not reachable yet"))?;
        let deadline = deadline::of(req.metadata());
        let caller = caller_of(req);
        let ctx = Arc::new(CallContext {
            runtime: tokio::runtime::Handle::current(),
            deadline,
            request_id: request_id::of(req.metadata()),
            max_message_bytes: self.max_message_bytes,
            caller: caller.clone(),
        });
        let pipeline = Pipeline::new(
            Arc::new(RemoteDeleter {
                channel: b.deletion.clone(),
                image_size: b.image_size,
                ctx: Arc::clone(&ctx),
            }),
            Arc::new(RemoteAdder {
                channel: b.addition.clone(),
                image_size: b.image_size,
                ctx,
            }),
        )
        .map_err(invalid)?
        .with_library(self.library.clone());
        Ok(Call {
            pipeline,
            deadline,
            caller,
        })
    }

    /// Admits the call (`admit` gives its place) and runs `work` on a blocking thread within
    /// its deadline.
    async fn run<T: Send + 'static, P>(
        &self,
        admit: impl std::future::Future<Output = Result<P, Status>>,
        deadline: Option<Instant>,
        work: impl FnOnce(&CancelToken) -> Result<T, Status> + Send + 'static,
    ) -> Result<T, Status> {
        deadline::within(deadline, async {
            let _permit = admit.await?;
            let cancel = CancelToken::new();
            let _guard = CancelOnDrop(cancel.clone());
            let span = tracing::Span::current();
            tokio::task::spawn_blocking(move || {
                let _enter = span.enter();
                work(&cancel)
            })
            .await
            .map_err(|e| Status::internal(format!("the request's worker failed: {e}")))?
        })
        .await
    }
}

fn outcome(out: &EditOutcome, glb: bool) -> Result<pb::EditResult, Status> {
    tracing::info!(
        faces = out.mesh.faces().len(),
        removed = out.removed_faces.len(),
        added = out.stats.faces_added,
        timings = out.timings.summary(),
        "done"
    );
    convert::edit_result(out, glb).map_err(invalid)
}

fn wants_glb(o: Option<&pb::OutputOptions>) -> bool {
    o.is_some_and(|o| o.glb)
}

/// A public sketch: its strokes at the models' size and its camera (`field` prefixes the
/// names of its parts).
fn sketch(
    s: Option<&pb::Sketch>,
    size: u32,
    nonempty: bool,
) -> Result<(meshpad_sketch::StrokeSet, Camera), PipelineError> {
    let s = s.ok_or_else(|| PipelineError::invalid("sketch", "is required"))?;
    let camera = convert::camera(s.view.as_ref(), "sketch.view").map_err(|e| match e {
        PipelineError::InvalidArgument { field, reason } => PipelineError::invalid(
            match field {
                "view.azimuth_deg" => "sketch.view.azimuth_deg",
                "view.elevation_deg" => "sketch.view.elevation_deg",
                _ => "sketch.view",
            },
            reason,
        ),
        e => e,
    })?;
    let kind = convert::sketch_kind(s.kind)?;
    let strokes = if nonempty {
        input::read_nonempty_sketch(&s.png, kind, size, "sketch.png")?
    } else {
        input::read_sketch(&s.png, kind, size, "sketch.png")?
    };
    Ok((strokes, camera))
}

fn drawing(
    png: &[u8],
    size: u32,
    field: &'static str,
) -> Result<meshpad_sketch::Bitmap, PipelineError> {
    Ok(input::read_sketch(png, SketchKind::Drawing, size, field)?.all())
}

/// One step of a sequence from the wire.
fn sequence_step(s: &pb::SequenceStep, size: u32) -> Result<SequenceStep, PipelineError> {
    let mut options = convert::options(s.sampling.as_ref(), s.output.as_ref());
    options.deletion_rule = convert::deletion_rule(s.deletion_rule.as_deref(), "deletion_rule")?;
    let op = s.op.as_ref().ok_or_else(|| {
        PipelineError::invalid("op", "one of generate, edit, add, delete is required")
    })?;
    let (step, camera) = match op {
        pb::sequence_step::Op::Generate(sk) => {
            let (sketch, camera) = sketch(Some(sk), size, true)?;
            (Step::Generate { sketch }, camera)
        }
        pb::sequence_step::Op::Edit(e) => (
            Step::Edit {
                old: if e.old_sketch.is_empty() {
                    None
                } else {
                    Some(drawing(&e.old_sketch, size, "edit.old_sketch")?)
                },
                new: drawing(&e.new_sketch, size, "edit.new_sketch")?,
            },
            convert::camera(s.view.as_ref(), "view")?,
        ),
        pb::sequence_step::Op::Add(sk) => {
            let (strokes, camera) = sketch(Some(sk), size, true)?;
            (Step::Add { strokes }, camera)
        }
        pb::sequence_step::Op::Delete(sk) => {
            let (strokes, camera) = sketch(Some(sk), size, true)?;
            (Step::Delete { strokes }, camera)
        }
    };
    Ok(SequenceStep {
        step,
        camera,
        options,
    })
}

/// A request answered with an [`pb::EditResult`]: what it asks of the pipeline.
trait Operation: Send + 'static {
    /// The metrics' name of the method.
    const METHOD: &'static str;
    fn sampling(&self) -> Option<&pb::Sampling>;
    fn output(&self) -> Option<&pb::OutputOptions>;
    /// The request's `deletion_rule` (requests that delete nothing have none).
    fn deletion_rule(&self) -> Option<&str> {
        None
    }
    /// Reads the request's parts (on the worker thread: PNG decoding is work) and runs it;
    /// `on_update` sees the leading candidate's faces as they are generated.
    fn apply(
        self,
        p: &Pipeline,
        options: &Options,
        cancel: &CancelToken,
        on_update: &mut (dyn FnMut(PreviewUpdate) + Send),
    ) -> Result<EditOutcome, PipelineError>;
}

impl Operation for pb::GenerateRequest {
    const METHOD: &'static str = "Orchestrator/Generate";
    fn sampling(&self) -> Option<&pb::Sampling> {
        self.sampling.as_ref()
    }
    fn output(&self) -> Option<&pb::OutputOptions> {
        self.output.as_ref()
    }
    fn apply(
        self,
        p: &Pipeline,
        o: &Options,
        cancel: &CancelToken,
        on_update: &mut (dyn FnMut(PreviewUpdate) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        let (strokes, camera) = sketch(self.sketch.as_ref(), p.image_size(), true)?;
        let mut preview = Preview::new(&Mesh::default(), o.frame);
        p.generate(&strokes, camera, o, cancel, &mut |e| {
            preview.push(&e).map(&mut *on_update);
        })
    }
}

impl Operation for pb::EditRequest {
    const METHOD: &'static str = "Orchestrator/Edit";
    fn sampling(&self) -> Option<&pb::Sampling> {
        self.sampling.as_ref()
    }
    fn deletion_rule(&self) -> Option<&str> {
        self.deletion_rule.as_deref()
    }
    fn output(&self) -> Option<&pb::OutputOptions> {
        self.output.as_ref()
    }
    fn apply(
        self,
        p: &Pipeline,
        o: &Options,
        cancel: &CancelToken,
        on_update: &mut (dyn FnMut(PreviewUpdate) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        let size = p.image_size();
        let mesh = convert::mesh(self.mesh.as_ref(), "mesh")?;
        let camera = convert::camera(self.view.as_ref(), "view")?;
        let new = drawing(&self.new_sketch, size, "new_sketch")?;
        let old = if self.old_sketch.is_empty() {
            p.render_sketch(&mesh, camera)?
        } else {
            drawing(&self.old_sketch, size, "old_sketch")?
        };
        let mut preview = Preview::new(&mesh, o.frame);
        p.edit(&mesh, camera, &old, &new, o, cancel, &mut |e| {
            preview.push(&e).map(&mut *on_update);
        })
    }
}

impl Operation for pb::AddRequest {
    const METHOD: &'static str = "Orchestrator/Add";
    fn sampling(&self) -> Option<&pb::Sampling> {
        self.sampling.as_ref()
    }
    fn output(&self) -> Option<&pb::OutputOptions> {
        self.output.as_ref()
    }
    fn apply(
        self,
        p: &Pipeline,
        o: &Options,
        cancel: &CancelToken,
        on_update: &mut (dyn FnMut(PreviewUpdate) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        let mesh = convert::mesh(self.mesh.as_ref(), "mesh")?;
        let (strokes, camera) = sketch(self.sketch.as_ref(), p.image_size(), true)?;
        let mut preview = Preview::new(&mesh, o.frame);
        p.add(&mesh, camera, &strokes, o, cancel, &mut |e| {
            preview.push(&e).map(&mut *on_update);
        })
    }
}

impl Operation for pb::DeleteRequest {
    const METHOD: &'static str = "Orchestrator/Delete";
    fn sampling(&self) -> Option<&pb::Sampling> {
        None
    }
    fn deletion_rule(&self) -> Option<&str> {
        self.deletion_rule.as_deref()
    }
    fn output(&self) -> Option<&pb::OutputOptions> {
        self.output.as_ref()
    }
    fn apply(
        self,
        p: &Pipeline,
        o: &Options,
        cancel: &CancelToken,
        on_update: &mut (dyn FnMut(PreviewUpdate) + Send),
    ) -> Result<EditOutcome, PipelineError> {
        let _ = on_update;
        let mesh = convert::mesh(self.mesh.as_ref(), "mesh")?;
        let (strokes, camera) = sketch(self.sketch.as_ref(), p.image_size(), true)?;
        p.delete(&mesh, camera, &strokes, o, cancel)
    }
}

impl OrchestratorService {
    /// Generate, Edit, Add and Delete: admitted, run on a worker within the deadline, timed.
    async fn operation<R: Operation>(
        &self,
        req: Request<R>,
    ) -> Result<Response<pb::EditResult>, Status> {
        let caller = caller_of(&req);
        observe_for(R::METHOD, &caller, async {
            let call = self.call(&req)?;
            let r = req.into_inner();
            let glb = wants_glb(r.output());
            let mut options = convert::options(r.sampling(), r.output());
            options.deletion_rule =
                convert::deletion_rule(r.deletion_rule(), "deletion_rule").map_err(invalid)?;
            let p = call.pipeline;
            let admit = self.admission.admit(&call.caller);
            self.run(admit, call.deadline, move |cancel| {
                let out = r
                    .apply(&p, &options, cancel, &mut |_| {})
                    .map_err(invalid)?;
                outcome(&out, glb)
            })
            .await
            .map(Response::new)
        })
        .await
    }

    /// GenerateStream and EditStream: `R` admitted and run as [`Self::operation`] runs it,
    /// its preview updates streamed as they come (those that pile up while the client reads
    /// merged into one) and its result last. The stream's end (the client cancelling, the
    /// call's deadline) drops the work's future, which cancels the pipeline.
    async fn operation_stream<R: Operation>(
        &self,
        req: Request<R>,
        method: &'static str,
    ) -> Result<Response<EventStream>, Status> {
        let started = Instant::now();
        let caller = caller_of(&req);
        let refuse = |s: Status| {
            record_request_for(method, &caller, s.code(), started.elapsed());
            s
        };
        let call = self.call(&req).map_err(refuse)?;
        let r = req.into_inner();
        let glb = wants_glb(r.output());
        let mut options = convert::options(r.sampling(), r.output());
        options.deletion_rule = convert::deletion_rule(r.deletion_rule(), "deletion_rule")
            .map_err(|e| refuse(invalid(e)))?;
        let (tx, rx) = mpsc::channel::<Result<pb::EditEvent, Status>>(8);
        let this = self.clone();
        let span = tracing::Span::current();
        tokio::spawn(async move {
            let (updates, mut pending) = mpsc::unbounded_channel::<PreviewUpdate>();
            let p = call.pipeline;
            let admit = this.admission.admit(&call.caller);
            let work = this.run(admit, call.deadline, move |cancel| {
                let out = r
                    .apply(&p, &options, cancel, &mut |u| {
                        // The receiver is gone only once the call is over.
                        let _ = updates.send(u);
                    })
                    .map_err(invalid)?;
                outcome(&out, glb)
            });
            tokio::pin!(work);
            let code = loop {
                tokio::select! {
                    // Updates first: the result must come after every face it follows.
                    biased;
                    Some(mut u) = pending.recv() => {
                        while let Ok(next) = pending.try_recv() {
                            u.merge(next);
                        }
                        let mut gone = false;
                        for ev in convert::preview_pb(&u) {
                            gone |= tx.send(Ok(ev)).await.is_err();
                        }
                        if gone {
                            break tonic::Code::Cancelled;
                        }
                    }
                    r = &mut work => {
                        // The worker has ended (or the deadline passed): what it sent is
                        // queued already.
                        let mut last: Option<PreviewUpdate> = None;
                        while let Ok(next) = pending.try_recv() {
                            match &mut last {
                                Some(u) => u.merge(next),
                                None => last = Some(next),
                            }
                        }
                        for ev in last.iter().flat_map(convert::preview_pb) {
                            let _ = tx.send(Ok(ev)).await;
                        }
                        let code = r.as_ref().map_or_else(|s| s.code(), |_| tonic::Code::Ok);
                        let ev = r.map(|result| pb::EditEvent {
                            event: Some(pb::edit_event::Event::Result(result)),
                        });
                        let _ = tx.send(ev).await;
                        break code;
                    }
                    () = tx.closed() => break tonic::Code::Cancelled,
                }
            };
            span.in_scope(|| record_request_for(method, &call.caller, code, started.elapsed()));
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

#[tonic::async_trait]
impl pb::orchestrator_server::Orchestrator for OrchestratorService {
    type GenerateStreamStream = EventStream;

    async fn generate_stream(
        &self,
        req: Request<pb::GenerateRequest>,
    ) -> Result<Response<EventStream>, Status> {
        self.operation_stream(req, "Orchestrator/GenerateStream")
            .await
    }

    type EditStreamStream = EventStream;

    async fn edit_stream(
        &self,
        req: Request<pb::EditRequest>,
    ) -> Result<Response<EventStream>, Status> {
        self.operation_stream(req, "Orchestrator/EditStream").await
    }

    async fn generate(
        &self,
        req: Request<pb::GenerateRequest>,
    ) -> Result<Response<pb::EditResult>, Status> {
        self.operation(req).await
    }

    async fn edit(
        &self,
        req: Request<pb::EditRequest>,
    ) -> Result<Response<pb::EditResult>, Status> {
        self.operation(req).await
    }

    async fn add(&self, req: Request<pb::AddRequest>) -> Result<Response<pb::EditResult>, Status> {
        self.operation(req).await
    }

    async fn delete(
        &self,
        req: Request<pb::DeleteRequest>,
    ) -> Result<Response<pb::EditResult>, Status> {
        self.operation(req).await
    }

    async fn render_sketch(
        &self,
        req: Request<pb::RenderSketchRequest>,
    ) -> Result<Response<pb::Sketch>, Status> {
        let caller = caller_of(&req);
        observe_for("Orchestrator/RenderSketch", &caller, async {
            let call = self.call(&req)?;
            let r = req.into_inner();
            let p = call.pipeline;
            self.run(self.local.admit(), call.deadline, move |_| {
                let mesh = convert::mesh(r.mesh.as_ref(), "mesh").map_err(invalid)?;
                let camera = convert::camera(r.view.as_ref(), "view").map_err(invalid)?;
                let b = p.render_sketch(&mesh, camera).map_err(invalid)?;
                Ok(convert::sketch_pb(&b, &camera))
            })
            .await
            .map(Response::new)
        })
        .await
    }

    async fn import(
        &self,
        req: Request<pb::ImportRequest>,
    ) -> Result<Response<pb::ImportResponse>, Status> {
        let caller = caller_of(&req);
        observe_for("Orchestrator/Import", &caller, async {
            let call = self.call(&req)?;
            let r = req.into_inner();
            let p = call.pipeline;
            self.run(self.local.admit(), call.deadline, move |_| {
                let ext = r.format.rsplit('.').next().unwrap_or_default();
                let format = Format::from_extension(ext).ok_or_else(|| {
                    status::invalid_argument(
                        "format",
                        &format!("{:?} is not one of obj, ply, stl, off, gltf, glb", r.format),
                    )
                })?;
                let camera = convert::camera(r.view.as_ref(), "view").map_err(invalid)?;
                let frame = match r.frame() {
                    pb::Frame::Client => OutputFrame::Client,
                    pb::Frame::Normalized => OutputFrame::Normalized,
                };
                let mesh = input::mesh_from_file(&r.data, format, "data").map_err(invalid)?;
                let imported = p.import(mesh, camera, frame).map_err(invalid)?;
                Ok(pb::ImportResponse {
                    mesh: Some(convert::mesh_pb(&imported.mesh)),
                    sketch: Some(convert::sketch_pb(&imported.sketch, &camera)),
                    grid_faces: imported.grid_faces as u32,
                })
            })
            .await
            .map(Response::new)
        })
        .await
    }

    type ApplySequenceStream = ResultStream;

    async fn apply_sequence(
        &self,
        req: Request<Streaming<pb::SequenceStep>>,
    ) -> Result<Response<ResultStream>, Status> {
        let started = Instant::now();
        let call = match self.call(&req) {
            Ok(c) => c,
            Err(s) => {
                let caller = caller_of(&req);
                record_request_for(
                    "Orchestrator/ApplySequence",
                    &caller,
                    s.code(),
                    started.elapsed(),
                );
                return Err(s);
            }
        };
        let mut steps = req.into_inner();
        let (tx, rx) = mpsc::channel::<Result<pb::SequenceResult, Status>>(4);
        let this = self.clone();
        let span = tracing::Span::current();
        tokio::spawn(async move {
            let p = call.pipeline;
            let work = async {
                let mut state: Option<SequenceState> = None;
                let mut index: u32 = 0;
                while let Some(msg) = steps.next().await {
                    let msg = msg?;
                    let st = match state.take() {
                        Some(s) => s,
                        None => SequenceState::new(
                            convert::mesh(msg.start.as_ref(), "start").map_err(invalid)?,
                        ),
                    };
                    let p = p.clone();
                    let glb = wants_glb(msg.output.as_ref());
                    let i = index;
                    let admit = this.admission.admit(&call.caller);
                    let (st, result) = this
                        .run(admit, None, move |cancel| {
                            let mut st = st;
                            let step = sequence_step(&msg, p.image_size()).map_err(|e| {
                                let s = invalid(e);
                                Status::with_details(
                                    s.code(),
                                    format!("step {i}: {}", s.message()),
                                    s.details().to_vec().into(),
                                )
                            })?;
                            let out = p.step(&mut st, &step, cancel).map_err(|e| {
                                let s = invalid(e);
                                Status::with_details(
                                    s.code(),
                                    format!("step {i}: {}", s.message()),
                                    s.details().to_vec().into(),
                                )
                            })?;
                            Ok((st, outcome(&out, glb)?))
                        })
                        .await?;
                    state = Some(st);
                    if tx
                        .send(Ok(pb::SequenceResult {
                            index,
                            result: Some(result),
                        }))
                        .await
                        .is_err()
                    {
                        return Err(Status::cancelled("caller gone"));
                    }
                    index += 1;
                }
                Ok(())
            };
            let r = deadline::within(call.deadline, work).await;
            let code = r.as_ref().map_or_else(|s| s.code(), |()| tonic::Code::Ok);
            span.in_scope(|| {
                record_request_for(
                    "Orchestrator/ApplySequence",
                    &call.caller,
                    code,
                    started.elapsed(),
                )
            });
            if let Err(s) = r {
                let _ = tx.send(Err(s)).await;
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}
