//! Errors as gRPC statuses and back.
//!
//! A bad field becomes INVALID_ARGUMENT with a `google.rpc.BadRequest` naming it; an
//! overloaded model RESOURCE_EXHAUSTED with `google.rpc.RetryInfo`; an unreachable one
//! UNAVAILABLE. The orchestrator reads the model services' statuses back into
//! [`ModelError`] so the pipeline reports them the same way in process and over the wire.

use std::time::Duration;

use meshpad_pipeline::{ModelError, PipelineError};
use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// The longest message (and field description) a status carries, in bytes. Statuses travel
/// in HTTP/2 headers, whose size peers bound (hyper's default is 16 KiB for all of them): a
/// parser's report on a large broken file would otherwise reach the caller as a transport
/// error instead of the status.
pub const MAX_MESSAGE_BYTES: usize = 1024;

/// `text` cut to [`MAX_MESSAGE_BYTES`] at a character boundary, saying how much was cut.
pub fn bounded(text: &str) -> String {
    if text.len() <= MAX_MESSAGE_BYTES {
        return text.to_owned();
    }
    let mut end = MAX_MESSAGE_BYTES;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... ({} more bytes)", &text[..end], text.len() - end)
}

/// INVALID_ARGUMENT naming `field`.
pub fn invalid_argument(field: &str, reason: &str) -> Status {
    let reason = bounded(reason);
    let mut details = ErrorDetails::new();
    details.add_bad_request_violation(bounded(field), reason.clone());
    Status::with_error_details(
        Code::InvalidArgument,
        bounded(&format!("invalid {field}: {reason}")),
        details,
    )
}

/// RESOURCE_EXHAUSTED asking the caller to retry after `retry_after`.
pub fn overloaded(message: impl Into<String>, retry_after: Duration) -> Status {
    let details = ErrorDetails::with_retry_info(Some(retry_after));
    Status::with_error_details(Code::ResourceExhausted, bounded(&message.into()), details)
}

/// The status a pipeline error answers with.
pub fn from_pipeline(e: &PipelineError) -> Status {
    match e {
        PipelineError::InvalidArgument { field, reason } => invalid_argument(field, reason),
        // What a model refuses in a valid request is the mesh it was given (too long for the
        // model's sequence, typically).
        PipelineError::Deletion(ModelError::Rejected(r)) => {
            invalid_argument("mesh", &format!("the deletion model cannot take it: {r}"))
        }
        PipelineError::Addition(ModelError::Rejected(r)) => {
            invalid_argument("mesh", &format!("the addition model cannot take it: {r}"))
        }
        PipelineError::Deletion(m) => from_model(m, "deletion"),
        PipelineError::Addition(m) => from_model(m, "addition"),
        PipelineError::NoValidCandidate { .. } => Status::failed_precondition(bounded(&format!(
            "{e}; another seed, more candidates or a clearer sketch may succeed"
        ))),
        _ => Status::internal(bounded(&meshpad_pipeline::input::error_chain(e))),
    }
}

/// The status a model error answers with; `model` names the model in the message.
pub fn from_model(e: &ModelError, model: &str) -> Status {
    let msg = bounded(&format!("{model}: {e}"));
    match e {
        ModelError::Cancelled => Status::cancelled(msg),
        ModelError::DeadlineExceeded => Status::deadline_exceeded(msg),
        ModelError::Rejected(reason) => invalid_argument(model, reason),
        ModelError::Overloaded(_) => overloaded(msg, Duration::from_millis(500)),
        ModelError::Unavailable(_) => Status::unavailable(msg),
        _ => Status::internal(msg),
    }
}

/// Whether a call failed because the connection did: UNAVAILABLE, or an error the transport
/// made on this side (a peer that died mid-stream shows as UNKNOWN or INTERNAL with the
/// HTTP/2 error as its source, one that died before answering as CANCELLED with hyper's
/// "connection closed"; a status the peer sent has no source).
pub fn is_unavailable(s: &Status) -> bool {
    s.code() == Code::Unavailable
        || (matches!(s.code(), Code::Unknown | Code::Internal | Code::Cancelled)
            && broken_connection(s))
}

/// The status carries a transport error as its source, and not this side's own timeout (a
/// call past its grpc-timeout is CANCELLED with `TimeoutExpired` as the source: that is the
/// deadline, not the peer).
fn broken_connection(s: &Status) -> bool {
    let mut source = std::error::Error::source(s);
    let mut any = false;
    while let Some(e) = source {
        if e.is::<tonic::TimeoutExpired>() {
            return false;
        }
        any = true;
        source = e.source();
    }
    any
}

/// A model service's status as the pipeline's model error.
pub fn to_model(s: &Status) -> ModelError {
    // A refusal's own reason, without the service's "invalid FIELD:" prefix.
    let msg = s
        .get_details_bad_request()
        .and_then(|b| b.field_violations.first().map(|v| v.description.clone()))
        .unwrap_or_else(|| s.message().to_owned());
    match s.code() {
        // A connection that closed is the service gone, not the caller cancelling.
        _ if is_unavailable(s) => ModelError::Unavailable(msg),
        Code::Cancelled => ModelError::Cancelled,
        Code::DeadlineExceeded => ModelError::DeadlineExceeded,
        Code::InvalidArgument | Code::OutOfRange | Code::FailedPrecondition => {
            ModelError::Rejected(msg)
        }
        Code::ResourceExhausted => ModelError::Overloaded(msg),
        _ => ModelError::Internal(format!("{}: {msg}", s.code())),
    }
}

/// The field a status names in its `google.rpc.BadRequest`, if any.
pub fn bad_request_field(s: &Status) -> Option<String> {
    s.get_details_bad_request()
        .and_then(|b| b.field_violations.first().map(|v| v.field.clone()))
}

/// The delay a status's `google.rpc.RetryInfo` asks for, if any.
pub fn retry_after(s: &Status) -> Option<Duration> {
    s.get_details_retry_info().and_then(|r| r.retry_delay)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_reasons_are_cut_to_fit_a_header() {
        let reason = "accessors[0].bufferView: Missing data; ".repeat(2000);
        let s = invalid_argument("data", &reason);
        assert!(
            s.message().len() <= MAX_MESSAGE_BYTES + 32,
            "{}",
            s.message().len()
        );
        assert!(s.message().ends_with("more bytes)"));
        assert_eq!(bad_request_field(&s).as_deref(), Some("data"));
        // A multi-byte character at the cut is not split.
        let cut = bounded(&"é".repeat(MAX_MESSAGE_BYTES));
        assert!(cut.starts_with('é') && cut.len() < 2 * MAX_MESSAGE_BYTES);
        assert_eq!(bounded("short"), "short");
    }

    #[test]
    fn invalid_argument_names_the_field() {
        let s = from_pipeline(&PipelineError::invalid("view.azimuth_deg", "is 120"));
        assert_eq!(s.code(), Code::InvalidArgument);
        assert_eq!(bad_request_field(&s).as_deref(), Some("view.azimuth_deg"));
        assert!(s.message().contains("is 120"), "{}", s.message());
    }

    #[test]
    fn overload_carries_retry_info_and_round_trips() {
        let s = from_model(&ModelError::Overloaded("queue full".into()), "addition");
        assert_eq!(s.code(), Code::ResourceExhausted);
        assert_eq!(retry_after(&s), Some(Duration::from_millis(500)));
        assert!(matches!(to_model(&s), ModelError::Overloaded(_)));
        let u = Status::unavailable("connection refused");
        assert!(matches!(to_model(&u), ModelError::Unavailable(_)));
        assert_eq!(
            from_pipeline(&PipelineError::Addition(to_model(&u))).code(),
            Code::Unavailable
        );
    }
}
