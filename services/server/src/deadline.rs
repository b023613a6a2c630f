//! The caller's deadline, from the `grpc-timeout` header every gRPC client sends when it has
//! one, so a service stops working for a caller that has given up and passes what is left of
//! the deadline on to the services it calls.

use std::time::{Duration, Instant};

use tonic::metadata::MetadataMap;

/// The deadline of a request that arrived now, if its caller set one: a tenth (at most
/// 100 ms) before the caller's own, so the caller gets this service's DEADLINE_EXCEEDED
/// rather than the CANCELLED that tonic's transport sends when the caller's deadline itself
/// passes first.
pub fn of(metadata: &MetadataMap) -> Option<Instant> {
    timeout(metadata).map(|t| Instant::now() + t - (t / 10).min(Duration::from_millis(100)))
}

/// The `grpc-timeout` of a request (`<digits><unit>`, unit one of H M S m u n).
pub fn timeout(metadata: &MetadataMap) -> Option<Duration> {
    let v = metadata.get("grpc-timeout")?.to_str().ok()?;
    if v.len() < 2 || v.len() > 9 {
        return None;
    }
    let (digits, unit) = v.split_at(v.len() - 1);
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// Runs `work` until `deadline`; past it, DEADLINE_EXCEEDED (and `work` is dropped, which
/// cancels whatever it was waiting on).
///
/// Calls `work` makes downstream carry the same deadline, so they may end a moment before
/// this timer does, as CANCELLED (tonic's client timeout) or DEADLINE_EXCEEDED from the
/// callee: at the deadline, either is this call's DEADLINE_EXCEEDED.
pub async fn within<T>(
    deadline: Option<Instant>,
    work: impl std::future::Future<Output = Result<T, tonic::Status>>,
) -> Result<T, tonic::Status> {
    let exceeded = || tonic::Status::deadline_exceeded("deadline exceeded");
    match deadline {
        None => work.await,
        Some(d) => match tokio::time::timeout_at(d.into(), work).await {
            Err(_) => Err(exceeded()),
            Ok(Err(s))
                if matches!(
                    s.code(),
                    tonic::Code::Cancelled | tonic::Code::DeadlineExceeded
                ) && Instant::now() + SLACK >= d =>
            {
                Err(exceeded())
            }
            Ok(r) => r,
        },
    }
}

/// How close to the deadline a downstream cancellation counts as the deadline's.
const SLACK: Duration = Duration::from_millis(20);

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_downstream_cancellation_at_the_deadline_is_deadline_exceeded() {
        let d = Instant::now() + Duration::from_millis(50);
        let r: Result<(), _> = within(Some(d), async {
            tokio::time::sleep_until((d - Duration::from_millis(5)).into()).await;
            Err(tonic::Status::cancelled("Timeout expired"))
        })
        .await;
        assert_eq!(r.unwrap_err().code(), tonic::Code::DeadlineExceeded);
        // Long before the deadline, a cancellation is what it says.
        let d = Instant::now() + Duration::from_secs(60);
        let r: Result<(), _> =
            within(Some(d), async { Err(tonic::Status::cancelled("gone")) }).await;
        assert_eq!(r.unwrap_err().code(), tonic::Code::Cancelled);
    }

    #[test]
    fn parses_every_unit_and_refuses_garbage() {
        let mut m = MetadataMap::new();
        for (v, d) in [
            ("2S", Duration::from_secs(2)),
            ("1500m", Duration::from_millis(1500)),
            ("3M", Duration::from_secs(180)),
            ("7u", Duration::from_micros(7)),
        ] {
            m.insert("grpc-timeout", v.parse().unwrap());
            assert_eq!(timeout(&m), Some(d), "{v}");
        }
        for v in ["", "S", "12x", "1234567890S", "-1S"] {
            m.insert("grpc-timeout", v.parse().unwrap());
            assert_eq!(timeout(&m), None, "{v}");
        }
    }
}
