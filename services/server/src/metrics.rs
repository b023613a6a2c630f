//! The Prometheus exporter and the metric names, in the conventions of
//! text-generation-inference and vLLM (`_count`/`_duration_seconds` per method and code, queue
//! and batch gauges, time to first face and per token, tokens and faces generated).

use std::net::SocketAddr;
use std::time::Duration;

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder};

/// Requests finished, by `method` and gRPC `code`.
pub const REQUEST_COUNT: &str = "meshpad_request_count";
/// Request latency in seconds, by `method` and `code`.
pub const REQUEST_DURATION: &str = "meshpad_request_duration_seconds";
/// Sequences waiting to join the decode batch (the addition service's queue).
pub const QUEUE_SIZE: &str = "meshpad_queue_size";
/// Requests admitted to wait for a place to run (admission control's queue).
pub const ADMISSION_WAITING: &str = "meshpad_admission_waiting";
/// Requests being worked on.
pub const REQUESTS_RUNNING: &str = "meshpad_requests_running";
/// Sequences in the running decode batch.
pub const BATCH_SIZE: &str = "meshpad_batch_current_size";
/// Requests refused by admission control.
pub const ADMISSION_REJECTIONS: &str = "meshpad_admission_rejections_total";
/// Seconds from a request joining the batch to its first face.
pub const TIME_TO_FIRST_FACE: &str = "meshpad_time_to_first_face_seconds";
/// Seconds per generated token of a sequence.
pub const TIME_PER_TOKEN: &str = "meshpad_time_per_output_token_seconds";
/// Tokens generated.
pub const TOKENS_GENERATED: &str = "meshpad_generation_tokens_total";
/// Faces generated.
pub const FACES_GENERATED: &str = "meshpad_generated_faces_total";
/// Seconds spent prefilling joining sequences.
pub const PREFILL_DURATION: &str = "meshpad_prefill_duration_seconds";
/// Seconds per decode step of the batch.
pub const DECODE_DURATION: &str = "meshpad_decode_step_duration_seconds";
/// Seconds per deletion model pass.
pub const DELETION_DURATION: &str = "meshpad_deletion_duration_seconds";

/// Installs the global recorder and serves `/metrics` on `addr`. Must run inside a Tokio
/// runtime. Several services in one process share the first recorder.
pub fn install(addr: SocketAddr) -> anyhow::Result<()> {
    let latency = [
        0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
    ];
    let step = [
        0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
    ];
    PrometheusBuilder::new()
        .with_http_listener(addr)
        .set_buckets_for_metric(Matcher::Full(REQUEST_DURATION.into()), &latency)?
        .set_buckets_for_metric(Matcher::Full(TIME_TO_FIRST_FACE.into()), &latency)?
        .set_buckets_for_metric(Matcher::Full(PREFILL_DURATION.into()), &step)?
        .set_buckets_for_metric(Matcher::Full(DECODE_DURATION.into()), &step)?
        .set_buckets_for_metric(Matcher::Full(TIME_PER_TOKEN.into()), &step)?
        .set_buckets_for_metric(Matcher::Full(DELETION_DURATION.into()), &latency)?
        .install()?;
    describe();
    Ok(())
}

fn describe() {
    use metrics::{describe_counter, describe_gauge, describe_histogram, Unit};
    describe_counter!(REQUEST_COUNT, "Requests finished, by method and gRPC code");
    describe_histogram!(REQUEST_DURATION, Unit::Seconds, "Request latency");
    describe_gauge!(QUEUE_SIZE, "Sequences waiting to join the decode batch");
    describe_gauge!(ADMISSION_WAITING, "Requests waiting for a place to run");
    describe_gauge!(REQUESTS_RUNNING, "Requests being worked on");
    describe_gauge!(BATCH_SIZE, "Sequences in the running decode batch");
    describe_counter!(
        ADMISSION_REJECTIONS,
        "Requests refused by admission control"
    );
    describe_histogram!(
        TIME_TO_FIRST_FACE,
        Unit::Seconds,
        "Time from joining to the first face"
    );
    describe_histogram!(TIME_PER_TOKEN, Unit::Seconds, "Time per generated token");
    describe_counter!(TOKENS_GENERATED, "Tokens generated");
    describe_counter!(FACES_GENERATED, "Faces generated");
    describe_histogram!(
        PREFILL_DURATION,
        Unit::Seconds,
        "Prefill time of joining sequences"
    );
    describe_histogram!(DECODE_DURATION, Unit::Seconds, "Time of one decode step");
    describe_histogram!(
        DELETION_DURATION,
        Unit::Seconds,
        "Time of one deletion pass"
    );
}

/// The gauge of requests running.
pub fn running_gauge() -> ::metrics::Gauge {
    ::metrics::gauge!(REQUESTS_RUNNING)
}

/// Records a finished request of `method` with its gRPC `code`.
pub fn record_request(method: &'static str, code: tonic::Code, elapsed: Duration) {
    let code = code_name(code);
    metrics::counter!(REQUEST_COUNT, "method" => method, "code" => code).increment(1);
    metrics::histogram!(REQUEST_DURATION, "method" => method, "code" => code)
        .record(elapsed.as_secs_f64());
}

/// Records a finished request of `method` from `caller`: the request metrics with the
/// caller's `tenant` and `priority` as labels too (tenants are the names in the tenants file
/// or the client CA's certificates, so the labels stay few).
pub fn record_request_for(
    method: &'static str,
    caller: &crate::Caller,
    code: tonic::Code,
    elapsed: Duration,
) {
    let code = code_name(code);
    let tenant = caller.tenant.as_str().to_owned();
    let priority = caller.priority.as_str();
    metrics::counter!(REQUEST_COUNT, "method" => method, "code" => code, "tenant" => tenant.clone(), "priority" => priority)
        .increment(1);
    metrics::histogram!(REQUEST_DURATION, "method" => method, "code" => code, "tenant" => tenant, "priority" => priority)
        .record(elapsed.as_secs_f64());
}

/// [`observe`] for a request from `caller`, recorded with [`record_request_for`].
pub async fn observe_for<T>(
    method: &'static str,
    caller: &crate::Caller,
    work: impl std::future::Future<Output = Result<T, tonic::Status>>,
) -> Result<T, tonic::Status> {
    let start = std::time::Instant::now();
    let out = work.await;
    let code = out.as_ref().map_or_else(|s| s.code(), |_| tonic::Code::Ok);
    record_request_for(method, caller, code, start.elapsed());
    if let Err(s) = &out {
        tracing::info!(
            method,
            tenant = %caller.tenant,
            code = code_name(s.code()),
            message = s.message(),
            "request failed"
        );
    }
    out
}

/// Times `work` and records it as a request of `method`.
pub async fn observe<T>(
    method: &'static str,
    work: impl std::future::Future<Output = Result<T, tonic::Status>>,
) -> Result<T, tonic::Status> {
    let start = std::time::Instant::now();
    let out = work.await;
    let code = out.as_ref().map_or_else(|s| s.code(), |_| tonic::Code::Ok);
    record_request(method, code, start.elapsed());
    if let Err(s) = &out {
        tracing::info!(
            method,
            code = code_name(s.code()),
            message = s.message(),
            "request failed"
        );
    }
    out
}

/// The canonical upper-case name of a code (`INVALID_ARGUMENT`).
pub fn code_name(code: tonic::Code) -> &'static str {
    use tonic::Code as C;
    match code {
        C::Ok => "OK",
        C::Cancelled => "CANCELLED",
        C::Unknown => "UNKNOWN",
        C::InvalidArgument => "INVALID_ARGUMENT",
        C::DeadlineExceeded => "DEADLINE_EXCEEDED",
        C::NotFound => "NOT_FOUND",
        C::AlreadyExists => "ALREADY_EXISTS",
        C::PermissionDenied => "PERMISSION_DENIED",
        C::ResourceExhausted => "RESOURCE_EXHAUSTED",
        C::FailedPrecondition => "FAILED_PRECONDITION",
        C::Aborted => "ABORTED",
        C::OutOfRange => "OUT_OF_RANGE",
        C::Unimplemented => "UNIMPLEMENTED",
        C::Internal => "INTERNAL",
        C::Unavailable => "UNAVAILABLE",
        C::DataLoss => "DATA_LOSS",
        C::Unauthenticated => "UNAUTHENTICATED",
    }
}
