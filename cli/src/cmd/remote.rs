//! Client mode: the model-running subcommands with `--server URL` send their inputs to the
//! orchestrator and write what it returns exactly as the in-process pipeline's results are
//! written, so the same seed gives the same files either way.

use std::path::Path;
use std::time::Duration;

use anyhow::Context as _;
use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_api::{convert, pb};
use meshpad_pipeline::{EditOutcome, Options};
use meshpad_server::client::{AuthChannel, ClientAuthArgs};
use meshpad_server::Priority;
use meshpad_sketch::Camera;

use super::stream::Printer;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

/// Largest message either way.
const MAX_MESSAGE: usize = 64 << 20;

/// A connection to an orchestrator.
#[derive(Debug)]
pub struct Remote {
    runtime: tokio::runtime::Runtime,
    channel: AuthChannel,
}

impl Remote {
    /// Connects (lazily: an unreachable server shows on the first call), verifying an
    /// https:// server against `ca` (PEM) when given, authenticating as `auth` says, every
    /// call at `priority`.
    pub fn connect(
        url: &str,
        ca: Option<&Path>,
        auth: &ClientAuthArgs,
        priority: Priority,
    ) -> anyhow::Result<Remote> {
        let tls = meshpad_server::client::tls_with_identity(ca, auth.identity())?;
        let credentials = auth.credentials(priority)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let channel = {
            let _enter = runtime.enter();
            meshpad_server::client::single(url, tls.as_ref())
                .with_context(|| format!("--server {url}"))?
        };
        let channel = meshpad_server::client::with_credentials(channel, credentials);
        Ok(Remote { runtime, channel })
    }

    /// The channel to the orchestrator, for calls of the caller's own.
    pub fn channel(&self) -> AuthChannel {
        self.channel.clone()
    }

    /// Runs `f` on the connection's runtime.
    pub fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.runtime.block_on(f)
    }

    fn client(&self) -> OrchestratorClient<AuthChannel> {
        OrchestratorClient::new(self.channel.clone())
            .max_decoding_message_size(MAX_MESSAGE)
            .max_encoding_message_size(MAX_MESSAGE)
    }

    fn outcome(
        &self,
        call: impl std::future::Future<Output = Result<tonic::Response<pb::EditResult>, tonic::Status>>,
    ) -> anyhow::Result<EditOutcome> {
        let r = self.runtime.block_on(call).map_err(server_error)?;
        Ok(convert::edit_outcome(r.into_inner())?)
    }

    /// `Generate`, or with `stream` `GenerateStream`, its faces shown on `stream`.
    pub fn generate(
        &self,
        png: Vec<u8>,
        image: bool,
        camera: &Camera,
        o: &Options,
        stream: Option<&mut Printer>,
    ) -> anyhow::Result<EditOutcome> {
        let (sampling, output) = convert::options_pb(o, false);
        let kind = if image {
            pb::SketchKind::Image
        } else {
            pb::SketchKind::Drawing
        };
        let req = pb::GenerateRequest {
            sketch: Some(pb::Sketch {
                png,
                view: Some(convert::view(camera)),
                kind: kind as i32,
            }),
            sampling: Some(sampling),
            output: Some(output),
        };
        match stream {
            Some(p) => self.streamed(self.client().generate_stream(req), p),
            None => self.outcome(self.client().generate(req)),
        }
    }

    /// `Edit`, or with `stream` `EditStream`, its faces shown on `stream`.
    pub fn edit(
        &self,
        mesh: &meshpad_mesh::Mesh,
        camera: &Camera,
        old: Vec<u8>,
        new: Vec<u8>,
        o: &Options,
        stream: Option<&mut Printer>,
    ) -> anyhow::Result<EditOutcome> {
        let (sampling, output) = convert::options_pb(o, false);
        let req = pb::EditRequest {
            mesh: Some(convert::mesh_pb(mesh)),
            view: Some(convert::view(camera)),
            old_sketch: old,
            new_sketch: new,
            sampling: Some(sampling),
            output: Some(output),
            deletion_rule: o.deletion_rule.map(|r| r.name().to_owned()),
        };
        match stream {
            Some(p) => self.streamed(self.client().edit_stream(req), p),
            None => self.outcome(self.client().edit(req)),
        }
    }

    /// The events of a GenerateStream or EditStream call, shown on `printer`, to its result.
    fn streamed(
        &self,
        call: impl std::future::Future<
            Output = Result<tonic::Response<tonic::Streaming<pb::EditEvent>>, tonic::Status>,
        >,
        printer: &mut Printer,
    ) -> anyhow::Result<EditOutcome> {
        use pb::edit_event::Event;
        self.runtime.block_on(async {
            let mut events = call.await.map_err(server_error)?.into_inner();
            let mut generated = 0;
            while let Some(ev) = events.message().await.map_err(server_error)? {
                match ev.event {
                    Some(Event::Progress(p)) => generated = p.faces as usize,
                    Some(Event::Faces(f)) => printer.faces(
                        f.candidate as usize,
                        f.reset,
                        f.positions.len() / 9,
                        generated,
                    ),
                    Some(Event::Result(r)) => return Ok(convert::edit_outcome(r)?),
                    None => {}
                }
            }
            anyhow::bail!("the server's stream ended without a result")
        })
    }

    /// `Add` (`add`) or `Delete`.
    pub fn split(
        &self,
        add: bool,
        mesh: &meshpad_mesh::Mesh,
        camera: &Camera,
        png: Vec<u8>,
        o: &Options,
    ) -> anyhow::Result<EditOutcome> {
        let (sampling, output) = convert::options_pb(o, false);
        let sketch = Some(pb::Sketch {
            png,
            view: Some(convert::view(camera)),
            kind: pb::SketchKind::Drawing as i32,
        });
        let mesh = Some(convert::mesh_pb(mesh));
        if add {
            self.outcome(self.client().add(pb::AddRequest {
                mesh,
                sketch,
                sampling: Some(sampling),
                output: Some(output),
            }))
        } else {
            self.outcome(self.client().delete(pb::DeleteRequest {
                mesh,
                sketch,
                output: Some(output),
                deletion_rule: o.deletion_rule.map(|r| r.name().to_owned()),
            }))
        }
    }

    /// `ApplySequence`: `on_step` sees each result as it arrives.
    pub fn sequence(
        &self,
        steps: Vec<pb::SequenceStep>,
        on_step: &mut dyn FnMut(usize, &EditOutcome) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        self.runtime.block_on(async {
            let mut stream = self
                .client()
                .apply_sequence(tokio_stream::iter(steps))
                .await
                .map_err(server_error)?
                .into_inner();
            while let Some(r) = stream.message().await.map_err(server_error)? {
                let out = convert::edit_outcome(r.result.unwrap_or_default())?;
                on_step(r.index as usize, &out)?;
            }
            anyhow::Ok(())
        })
    }

    /// Whether the server's overall health is SERVING.
    pub fn serving(&self, timeout: Duration) -> Result<bool, tonic::Status> {
        self.runtime.block_on(async {
            let mut r = tonic::Request::new(HealthCheckRequest {
                service: String::new(),
            });
            r.set_timeout(timeout);
            let s = HealthClient::new(self.channel.clone()).check(r).await?;
            Ok(s.into_inner().status() == ServingStatus::Serving)
        })
    }
}

/// A status as an error the exit code can be read from (see `main`).
pub fn server_error(s: tonic::Status) -> anyhow::Error {
    let field = meshpad_api::status::bad_request_field(&s);
    let msg = match field {
        Some(f) if !s.message().contains(&f) => format!("{} ({f})", s.message()),
        _ => s.message().to_owned(),
    };
    anyhow::Error::new(ServerError {
        code: s.code(),
        message: msg,
    })
}

/// An error the server answered with.
#[derive(Debug)]
pub struct ServerError {
    /// Its gRPC code.
    pub code: tonic::Code,
    /// Its message.
    pub message: String,
}

impl std::fmt::Display for ServerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "server: {}: {}",
            meshpad_server::metrics::code_name(self.code),
            self.message
        )
    }
}

impl std::error::Error for ServerError {}

/// The exit code for an error: 2 for a bad request, 3 when the server is unreachable or
/// overloaded, 1 for anything else the server refused; 2 for local errors.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if let Some(f) = err.downcast_ref::<super::batch::Failed>() {
        return f.code;
    }
    match err.chain().find_map(|e| e.downcast_ref::<ServerError>()) {
        None => 2,
        Some(s) => match s.code {
            tonic::Code::InvalidArgument | tonic::Code::OutOfRange => 2,
            tonic::Code::Unavailable
            | tonic::Code::ResourceExhausted
            | tonic::Code::DeadlineExceeded => 3,
            _ => 1,
        },
    }
}

/// The bytes of a file named on the command line.
pub fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}
