//! Admission control: at most `max_concurrent` requests run, at most `max_queue` wait;
//! past that a request is refused at once with RESOURCE_EXHAUSTED and a retry delay, rather
//! than piling up memory and latency.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::metrics;

/// The bounds of one service.
#[derive(Debug, Clone)]
pub struct Admission {
    running: Arc<Semaphore>,
    max_concurrent: usize,
    waiting: Arc<AtomicUsize>,
    max_queue: usize,
    retry_after: Duration,
}

/// A place to run; dropping it frees the place.
#[derive(Debug)]
pub struct Permit {
    _permit: OwnedSemaphorePermit,
}

impl Drop for Permit {
    fn drop(&mut self) {
        metrics::running_gauge().decrement(1.0);
    }
}

impl Admission {
    /// Bounds of `max_concurrent` running (at least 1) and `max_queue` waiting.
    pub fn new(max_concurrent: usize, max_queue: usize) -> Admission {
        Admission {
            running: Arc::new(Semaphore::new(max_concurrent.max(1))),
            max_concurrent: max_concurrent.max(1),
            waiting: Arc::new(AtomicUsize::new(0)),
            max_queue,
            retry_after: Duration::from_millis(500),
        }
    }

    /// A place to run, waiting in the queue if there is room; RESOURCE_EXHAUSTED when there is
    /// not. Waiting ends when the caller drops the future (cancel, deadline).
    pub async fn admit(&self) -> Result<Permit, tonic::Status> {
        let permit = match Arc::clone(&self.running).try_acquire_owned() {
            Ok(p) => p,
            Err(_) => {
                let queued = self.waiting.fetch_add(1, Ordering::SeqCst);
                let _leave = Leave(&self.waiting);
                if queued >= self.max_queue {
                    ::metrics::counter!(metrics::ADMISSION_REJECTIONS).increment(1);
                    return Err(meshpad_api::status::overloaded(
                        format!(
                            "overloaded: {} requests running and {} waiting; retry later",
                            self.capacity(),
                            queued
                        ),
                        self.retry_after,
                    ));
                }
                ::metrics::gauge!(metrics::ADMISSION_WAITING).increment(1.0);
                let _gauge = QueueGauge;
                Arc::clone(&self.running)
                    .acquire_owned()
                    .await
                    .map_err(|_| tonic::Status::unavailable("shutting down"))?
            }
        };
        metrics::running_gauge().increment(1.0);
        Ok(Permit { _permit: permit })
    }

    /// Requests that may run at once.
    pub fn capacity(&self) -> usize {
        self.max_concurrent
    }

    /// Requests waiting now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::SeqCst)
    }
}

struct Leave<'a>(&'a AtomicUsize);

impl Drop for Leave<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

struct QueueGauge;

impl Drop for QueueGauge {
    fn drop(&mut self) {
        ::metrics::gauge!(metrics::ADMISSION_WAITING).decrement(1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn past_the_queue_requests_are_refused_at_once() {
        let a = Admission::new(1, 1);
        let first = a.admit().await.unwrap();
        let a2 = a.clone();
        let waiter = tokio::spawn(async move { a2.admit().await.map(|_| ()) });
        while a.waiting() == 0 {
            tokio::task::yield_now().await;
        }
        let refused = a.admit().await.unwrap_err();
        assert_eq!(refused.code(), tonic::Code::ResourceExhausted);
        assert!(meshpad_api::status::retry_after(&refused).is_some());
        drop(first);
        waiter.await.unwrap().unwrap();
        assert_eq!(a.waiting(), 0);
    }
}
