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

/// INVALID_ARGUMENT naming `field`.
pub fn invalid_argument(field: &str, reason: &str) -> Status {
    let mut details = ErrorDetails::new();
    details.add_bad_request_violation(field, reason);
    Status::with_error_details(
        Code::InvalidArgument,
        format!("invalid {field}: {reason}"),
        details,
    )
}

/// RESOURCE_EXHAUSTED asking the caller to retry after `retry_after`.
pub fn overloaded(message: impl Into<String>, retry_after: Duration) -> Status {
    let details = ErrorDetails::with_retry_info(Some(retry_after));
    Status::with_error_details(Code::ResourceExhausted, message, details)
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
        PipelineError::NoValidCandidate { .. } => Status::failed_precondition(format!(
            "{e}; another seed, more candidates or a clearer sketch may succeed"
        )),
        _ => Status::internal(meshpad_pipeline::input::error_chain(e)),
    }
}

/// The status a model error answers with; `model` names the model in the message.
pub fn from_model(e: &ModelError, model: &str) -> Status {
    let msg = format!("{model}: {e}");
    match e {
        ModelError::Cancelled => Status::cancelled(msg),
        ModelError::DeadlineExceeded => Status::deadline_exceeded(msg),
        ModelError::Rejected(reason) => invalid_argument(model, reason),
        ModelError::Overloaded(_) => overloaded(msg, Duration::from_millis(500)),
        ModelError::Unavailable(_) => Status::unavailable(msg),
        _ => Status::internal(msg),
    }
}

/// A model service's status as the pipeline's model error.
pub fn to_model(s: &Status) -> ModelError {
    // A refusal's own reason, without the service's "invalid FIELD:" prefix.
    let msg = s
        .get_details_bad_request()
        .and_then(|b| b.field_violations.first().map(|v| v.description.clone()))
        .unwrap_or_else(|| s.message().to_owned());
    match s.code() {
        Code::Cancelled => ModelError::Cancelled,
        Code::DeadlineExceeded => ModelError::DeadlineExceeded,
        Code::InvalidArgument | Code::OutOfRange | Code::FailedPrecondition => {
            ModelError::Rejected(msg)
        }
        Code::ResourceExhausted => ModelError::Overloaded(msg),
        Code::Unavailable => ModelError::Unavailable(msg),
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
