//! The pipeline's two seams over gRPC: [`RemoteDeleter`] and [`RemoteAdder`] call the model
//! services for one request, with its deadline and request id. Calls are idempotent (the seed
//! fixes the result), so UNAVAILABLE is retried with backoff while the deadline allows; an
//! addition stream is retried only while no face has been passed on.

use std::sync::Arc;
use std::time::{Duration, Instant};

use meshpad_api::pb::addition_client::AdditionClient;
use meshpad_api::pb::deletion_client::DeletionClient;
use meshpad_api::{convert, pb, status};
use meshpad_engine::CancelToken;
use meshpad_pipeline::models::FaceEvent;
use meshpad_pipeline::{AddRequest, Added, Adder, DeleteRequest, Deleter, Deletion, ModelError};
use meshpad_server::client::{remaining, retry};
use tonic::transport::Channel;

/// Attempts of one call on UNAVAILABLE.
const ATTEMPTS: usize = 4;

/// What every call made for one client request carries.
#[derive(Debug, Clone)]
pub struct CallContext {
    /// The runtime the calls run on (the pipeline calls the seams from a blocking thread).
    pub runtime: tokio::runtime::Handle,
    /// The client request's deadline.
    pub deadline: Option<Instant>,
    /// The client request's id, passed on in `x-request-id`.
    pub request_id: String,
    /// Largest message either way.
    pub max_message_bytes: usize,
    /// Who the client request is from: its tenant and priority go on to the model services,
    /// whose batching schedules by them.
    pub caller: meshpad_server::Caller,
}

impl CallContext {
    fn request<T>(&self, msg: T) -> tonic::Request<T> {
        let mut r = tonic::Request::new(msg);
        if let Some(t) = remaining(self.deadline) {
            r.set_timeout(t.max(Duration::from_millis(1)));
        }
        if let Ok(v) = self.request_id.parse() {
            r.metadata_mut()
                .insert(meshpad_server::request_id::HEADER, v);
        }
        self.caller.forward(r.metadata_mut());
        r
    }

    /// Runs `work` on the runtime until it ends or `cancel` fires.
    fn block_on<T>(
        &self,
        cancel: &CancelToken,
        work: impl std::future::Future<Output = Result<T, ModelError>>,
    ) -> Result<T, ModelError> {
        self.runtime.block_on(async {
            let cancelled = async {
                while !cancel.is_cancelled() {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            };
            tokio::select! {
                r = work => r,
                () = cancelled => Err(ModelError::Cancelled),
            }
        })
    }
}

/// The deletion service as the pipeline's [`Deleter`].
#[derive(Debug, Clone)]
pub struct RemoteDeleter {
    /// A channel to the deletion service(s).
    pub channel: Channel,
    /// The sketch size the deletion model reads.
    pub image_size: u32,
    /// The request's context.
    pub ctx: Arc<CallContext>,
}

impl Deleter for RemoteDeleter {
    fn image_size(&self) -> u32 {
        self.image_size
    }

    fn delete(
        &self,
        req: &DeleteRequest<'_>,
        cancel: &CancelToken,
    ) -> Result<Deletion, ModelError> {
        let msg = convert::deletion_request_pb(req.mesh, req.strokes, &req.camera, req.rule);
        let ctx = &self.ctx;
        let response = ctx.block_on(cancel, async {
            retry(ATTEMPTS, ctx.deadline, || {
                let mut client = DeletionClient::new(self.channel.clone())
                    .max_decoding_message_size(ctx.max_message_bytes)
                    .max_encoding_message_size(ctx.max_message_bytes);
                let r = ctx.request(msg.clone());
                async move { client.delete(r).await.map(tonic::Response::into_inner) }
            })
            .await
            .map_err(|s| status::to_model(&s))
        })?;
        convert::deletion_response(&response, req.mesh)
            .map_err(|e| ModelError::Internal(format!("the deletion service answered badly: {e}")))
    }
}

/// The addition service as the pipeline's [`Adder`], faces streamed back as they come.
#[derive(Debug, Clone)]
pub struct RemoteAdder {
    /// A channel to the addition service(s).
    pub channel: Channel,
    /// The sketch size the addition model reads.
    pub image_size: u32,
    /// The request's context.
    pub ctx: Arc<CallContext>,
}

impl RemoteAdder {
    async fn stream_one(
        &self,
        index: usize,
        msg: &pb::AdditionRequest,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
        forwarded: &mut bool,
    ) -> Result<pb::AdditionResponse, tonic::Status> {
        let ctx = &self.ctx;
        let mut client = AdditionClient::new(self.channel.clone())
            .max_decoding_message_size(ctx.max_message_bytes)
            .max_encoding_message_size(ctx.max_message_bytes);
        let mut stream = client
            .add_stream(ctx.request(msg.clone()))
            .await?
            .into_inner();
        while let Some(ev) = stream.message().await? {
            match ev.event {
                Some(pb::addition_event::Event::Face(f)) => {
                    let v = &f.vertices;
                    if v.len() != 9 {
                        return Err(tonic::Status::internal("a face event without 3 vertices"));
                    }
                    *forwarded = true;
                    on_face(FaceEvent {
                        request: index,
                        candidate: f.candidate as usize,
                        face: [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]],
                    });
                }
                Some(pb::addition_event::Event::Done(d)) => return Ok(d),
                Some(pb::addition_event::Event::Progress(_)) | None => {}
            }
        }
        Err(tonic::Status::unavailable(
            "the addition stream ended without a result",
        ))
    }
}

impl Adder for RemoteAdder {
    fn image_size(&self) -> u32 {
        self.image_size
    }

    fn add_batch(
        &self,
        requests: &[AddRequest],
        cancel: &CancelToken,
        on_face: &mut (dyn FnMut(FaceEvent) + Send),
    ) -> Result<Vec<Added>, ModelError> {
        let ctx = &self.ctx;
        ctx.block_on(cancel, async {
            let mut out = Vec::with_capacity(requests.len());
            for (i, r) in requests.iter().enumerate() {
                let msg = convert::addition_request_pb(r);
                let mut delay = Duration::from_millis(50);
                let mut attempt = 1;
                let response = loop {
                    let mut forwarded = false;
                    match self.stream_one(i, &msg, on_face, &mut forwarded).await {
                        Err(s)
                            if status::is_unavailable(&s)
                                && !forwarded
                                && attempt < ATTEMPTS
                                && ctx.deadline.is_none_or(|d| Instant::now() + delay < d) =>
                        {
                            tracing::info!(
                                attempt,
                                message = s.message(),
                                "addition unavailable; retrying"
                            );
                            tokio::time::sleep(delay).await;
                            delay *= 2;
                            attempt += 1;
                        }
                        r => break r.map_err(|s| status::to_model(&s))?,
                    }
                };
                let added = convert::addition_response(&response).map_err(|e| {
                    ModelError::Internal(format!("the addition service answered badly: {e}"))
                })?;
                if added.candidates.len() != r.candidates.len() {
                    return Err(ModelError::Internal(format!(
                        "the addition service returned {} candidates for {}",
                        added.candidates.len(),
                        r.candidates.len()
                    )));
                }
                out.push(added);
            }
            Ok(out)
        })
    }
}
