//! Admission by priority and fair shares: at most `max_concurrent` requests run and at most
//! `max_queue` wait, as in [`crate::Admission`], but which waiting request runs next depends
//! on who sent it.
//!
//! - Interactive requests go before batch requests; `interactive_reserve` places are kept
//!   for them, so a batch storm can fill at most `max_concurrent - interactive_reserve` and
//!   an artist's request never waits for a batch job's to finish.
//! - Within a priority, places go to tenants in proportion to their shares whatever their
//!   numbers of clients (stride scheduling: each start advances the tenant's pass by
//!   `1/share`, and the waiting tenant with the lowest pass goes next; a tenant that was idle
//!   rejoins at the current pass, so idleness earns no burst).
//! - A tenant with `max_concurrent` in its policy has at most that many requests running or
//!   waiting; past it, RESOURCE_EXHAUSTED with a retry delay at once, which costs other
//!   tenants nothing.
//!
//! One mutex guards the whole state; a place is handed to a waiter through a oneshot, and a
//! waiter that goes away (cancelled, deadline) gives back a place handed to it too late.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::oneshot;

use crate::caller::{Caller, Priority, Tenant};
use crate::metrics;

/// The bounds of [`FairAdmission`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bounds {
    /// Requests running at once (at least 1).
    pub max_concurrent: usize,
    /// Requests waiting at once.
    pub max_queue: usize,
    /// Places only interactive requests may take (less than `max_concurrent`).
    pub interactive_reserve: usize,
}

/// Admission control by priority and tenant.
#[derive(Debug, Clone)]
pub struct FairAdmission {
    state: Arc<Mutex<State>>,
    bounds: Bounds,
    retry_after: Duration,
}

#[derive(Debug, Default)]
struct PerTenant {
    running: usize,
    waiting: usize,
    share: u32,
    /// Its virtual time: advanced by `STRIDE / share` at each start.
    pass: u64,
}

/// The pass one start costs a tenant of share 1.
const STRIDE: u64 = 1 << 20;

#[derive(Debug)]
struct Waiter {
    id: u64,
    tenant: Tenant,
    tx: oneshot::Sender<()>,
}

#[derive(Debug, Default)]
struct State {
    running: usize,
    running_batch: usize,
    waiting: usize,
    next_id: u64,
    /// The pass of the last start: where an idle tenant rejoins.
    vtime: u64,
    tenants: HashMap<Tenant, PerTenant>,
    /// Waiters by priority (index `Priority as usize`), oldest first.
    queues: [VecDeque<Waiter>; 2],
    /// What each admitted id runs as, so its release frees the right counters.
    admitted: HashMap<u64, (Tenant, Priority)>,
}

impl State {
    fn can_start(&self, p: Priority, b: &Bounds) -> bool {
        match p {
            Priority::Interactive => self.running < b.max_concurrent,
            Priority::Batch => {
                self.running < b.max_concurrent
                    && self.running_batch < b.max_concurrent - b.interactive_reserve
            }
        }
    }

    fn start(&mut self, id: u64, tenant: &Tenant, p: Priority) {
        self.running += 1;
        if p == Priority::Batch {
            self.running_batch += 1;
        }
        let t = self.tenants.entry(tenant.clone()).or_default();
        t.running += 1;
        let at = t.pass.max(self.vtime);
        t.pass = at + STRIDE / u64::from(t.share.max(1));
        self.vtime = at;
        self.admitted.insert(id, (tenant.clone(), p));
        metrics::running_gauge().increment(1.0);
    }

    fn finish(&mut self, id: u64) {
        let Some((tenant, p)) = self.admitted.remove(&id) else {
            return;
        };
        self.running -= 1;
        if p == Priority::Batch {
            self.running_batch -= 1;
        }
        self.leave(&tenant, |t| t.running -= 1);
        metrics::running_gauge().decrement(1.0);
    }

    fn leave(&mut self, tenant: &Tenant, f: impl FnOnce(&mut PerTenant)) {
        if let Some(t) = self.tenants.get_mut(tenant) {
            f(t);
            if t.running == 0 && t.waiting == 0 {
                self.tenants.remove(tenant);
            }
        }
    }

    /// The index in `queues[p]` of the oldest waiter of the tenant with the lowest pass.
    fn pick(&self, p: Priority) -> Option<usize> {
        let q = &self.queues[p as usize];
        let mut best: Option<(usize, u64)> = None;
        for (i, w) in q.iter().enumerate() {
            let pass = self.tenants[&w.tenant].pass.max(self.vtime);
            // Strictly lower: among a tenant's waiters (or equals) the oldest wins.
            if best.is_none_or(|(_, b)| pass < b) {
                best = Some((i, pass));
            }
        }
        best.map(|(i, _)| i)
    }

    /// Hands free places to waiters: interactive first, then batch.
    fn hand_out(&mut self, b: &Bounds) {
        for p in [Priority::Interactive, Priority::Batch] {
            while self.can_start(p, b) {
                let Some(i) = self.pick(p) else { break };
                let w = self.queues[p as usize]
                    .remove(i)
                    .expect("pick returns an index in the queue");
                self.waiting -= 1;
                self.leave(&w.tenant, |t| t.waiting -= 1);
                ::metrics::gauge!(metrics::ADMISSION_WAITING).decrement(1.0);
                self.start(w.id, &w.tenant, p);
                if w.tx.send(()).is_err() {
                    // Its receiver is gone; its guard found nothing to remove, so free here.
                    self.finish(w.id);
                }
            }
        }
    }
}

/// A place to run; dropping it frees the place for the next waiter.
#[derive(Debug)]
pub struct FairPermit {
    id: u64,
    admission: FairAdmission,
}

impl Drop for FairPermit {
    fn drop(&mut self) {
        let mut s = self.admission.lock();
        s.finish(self.id);
        s.hand_out(&self.admission.bounds);
    }
}

/// Takes a waiter out of the queue if its future is dropped before it got a place.
struct Abandon<'a> {
    admission: &'a FairAdmission,
    id: u64,
    priority: Priority,
    done: bool,
}

impl Drop for Abandon<'_> {
    fn drop(&mut self) {
        if self.done {
            return;
        }
        let mut s = self.admission.lock();
        let q = &mut s.queues[self.priority as usize];
        if let Some(i) = q.iter().position(|w| w.id == self.id) {
            let w = q.remove(i).expect("position is in the queue");
            s.waiting -= 1;
            s.leave(&w.tenant, |t| t.waiting -= 1);
            ::metrics::gauge!(metrics::ADMISSION_WAITING).decrement(1.0);
        } else {
            // Handed a place just as it went away: give it to the next.
            s.finish(self.id);
            s.hand_out(&self.admission.bounds);
        }
    }
}

impl FairAdmission {
    /// Admission within `bounds` (the reserve clamped below `max_concurrent`).
    pub fn new(bounds: Bounds) -> FairAdmission {
        let max_concurrent = bounds.max_concurrent.max(1);
        let bounds = Bounds {
            max_concurrent,
            interactive_reserve: bounds.interactive_reserve.min(max_concurrent - 1),
            ..bounds
        };
        FairAdmission {
            state: Arc::new(Mutex::new(State::default())),
            bounds,
            retry_after: Duration::from_millis(500),
        }
    }

    /// The bounds in force.
    pub fn bounds(&self) -> Bounds {
        self.bounds
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn refuse(&self, reason: &'static str, message: String) -> tonic::Status {
        ::metrics::counter!(metrics::ADMISSION_REJECTIONS, "reason" => reason).increment(1);
        meshpad_api::status::overloaded(message, self.retry_after)
    }

    /// A place for `caller`'s request: at once if one is free for its priority, else after
    /// waiting its turn; RESOURCE_EXHAUSTED when its tenant is at its limit or the queue is
    /// full. Waiting ends when the caller drops the future (cancel, deadline).
    pub async fn admit(&self, caller: &Caller) -> Result<FairPermit, tonic::Status> {
        let (id, rx) = {
            let mut s = self.lock();
            let id = s.next_id;
            s.next_id += 1;
            let t = s.tenants.entry(caller.tenant.clone()).or_default();
            t.share = caller.policy.share;
            let in_flight = t.running + t.waiting;
            if let Some(max) = caller.policy.max_concurrent {
                if in_flight >= max {
                    s.leave(&caller.tenant, |_| {});
                    return Err(self.refuse(
                        "tenant_limit",
                        format!(
                            "tenant {} has {in_flight} requests in flight, its limit; retry later",
                            caller.tenant
                        ),
                    ));
                }
            }
            // Nobody of this priority waits and a place is free: run at once.
            if s.queues[caller.priority as usize].is_empty()
                && s.can_start(caller.priority, &self.bounds)
            {
                s.start(id, &caller.tenant, caller.priority);
                return Ok(FairPermit {
                    id,
                    admission: self.clone(),
                });
            }
            if s.waiting >= self.bounds.max_queue {
                let (running, waiting) = (s.running, s.waiting);
                s.leave(&caller.tenant, |_| {});
                return Err(self.refuse(
                    "queue_full",
                    format!(
                        "overloaded: {running} requests running and {waiting} waiting; retry later"
                    ),
                ));
            }
            let (tx, rx) = oneshot::channel();
            s.waiting += 1;
            if let Some(t) = s.tenants.get_mut(&caller.tenant) {
                t.waiting += 1;
            }
            s.queues[caller.priority as usize].push_back(Waiter {
                id,
                tenant: caller.tenant.clone(),
                tx,
            });
            ::metrics::gauge!(metrics::ADMISSION_WAITING).increment(1.0);
            // A place may have been free for this priority behind older waiters of it.
            s.hand_out(&self.bounds);
            (id, rx)
        };
        let mut guard = Abandon {
            admission: self,
            id,
            priority: caller.priority,
            done: false,
        };
        match rx.await {
            Ok(()) => {
                guard.done = true;
                Ok(FairPermit {
                    id,
                    admission: self.clone(),
                })
            }
            // The sender is only dropped after a send or with the admission itself.
            Err(_) => {
                guard.done = true;
                Err(tonic::Status::unavailable("shutting down"))
            }
        }
    }

    /// Requests running now, interactive and batch.
    pub fn running(&self) -> (usize, usize) {
        let s = self.lock();
        (s.running - s.running_batch, s.running_batch)
    }

    /// Requests waiting now.
    pub fn waiting(&self) -> usize {
        self.lock().waiting
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::caller::Policy;

    fn caller(tenant: &str, p: Priority, max: Option<usize>) -> Caller {
        Caller::new(
            Tenant::named(tenant).unwrap(),
            p,
            Policy {
                max_concurrent: max,
                ..Policy::default()
            },
        )
    }

    fn bounds(c: usize, q: usize, r: usize) -> Bounds {
        Bounds {
            max_concurrent: c,
            max_queue: q,
            interactive_reserve: r,
        }
    }

    async fn until_waiting(a: &FairAdmission, n: usize) {
        while a.waiting() != n {
            tokio::task::yield_now().await;
        }
    }

    #[tokio::test]
    async fn batch_leaves_the_reserve_to_interactive_work() {
        let a = FairAdmission::new(bounds(3, 8, 1));
        let b = caller("farm", Priority::Batch, None);
        let p1 = a.admit(&b).await.unwrap();
        let p2 = a.admit(&b).await.unwrap();
        // The third place is reserved: batch waits, interactive runs at once.
        let a2 = a.clone();
        let b2 = b.clone();
        let waiting = tokio::spawn(async move { a2.admit(&b2).await.map(drop) });
        until_waiting(&a, 1).await;
        let i = a
            .admit(&caller("artist", Priority::Interactive, None))
            .await
            .unwrap();
        assert_eq!(a.running(), (1, 2));
        drop(i);
        // Freeing the interactive place does not let batch past its bound...
        tokio::task::yield_now().await;
        assert_eq!(a.waiting(), 1);
        // ...freeing a batch place does.
        drop(p1);
        waiting.await.unwrap().unwrap();
        drop(p2);
    }

    #[tokio::test]
    async fn waiting_interactive_work_goes_first_then_tenants_share() {
        let a = FairAdmission::new(bounds(1, 16, 0));
        let first = a
            .admit(&caller("big", Priority::Batch, None))
            .await
            .unwrap();
        let order = Arc::new(Mutex::new(Vec::new()));
        let mut tasks = Vec::new();
        // big queues three batch requests, then small one, then an artist one interactive.
        let queued = [
            ("big", Priority::Batch),
            ("big", Priority::Batch),
            ("big", Priority::Batch),
            ("small", Priority::Batch),
            ("artist", Priority::Interactive),
        ];
        for (n, (tenant, p)) in queued.into_iter().enumerate() {
            let (a2, order) = (a.clone(), Arc::clone(&order));
            tasks.push(tokio::spawn(async move {
                let permit = a2.admit(&caller(tenant, p, None)).await.unwrap();
                order.lock().unwrap().push(tenant);
                // Hold the place until the next poll so the order is the admission's.
                tokio::task::yield_now().await;
                drop(permit);
            }));
            until_waiting(&a, n + 1).await;
        }
        drop(first);
        for t in tasks {
            t.await.unwrap();
        }
        let order = order.lock().unwrap().clone();
        // The artist first; then small, which has not run yet, before big, which has.
        assert_eq!(order, ["artist", "small", "big", "big", "big"]);
    }

    #[tokio::test]
    async fn a_tenant_at_its_limit_is_refused_and_others_are_not() {
        let a = FairAdmission::new(bounds(4, 4, 0));
        let limited = caller("ci", Priority::Interactive, Some(1));
        let held = a.admit(&limited).await.unwrap();
        let refused = a.admit(&limited).await.unwrap_err();
        assert_eq!(refused.code(), tonic::Code::ResourceExhausted);
        assert!(meshpad_api::status::retry_after(&refused).is_some());
        assert!(refused.message().contains("ci"), "{refused:?}");
        a.admit(&caller("artists", Priority::Interactive, Some(1)))
            .await
            .unwrap();
        drop(held);
        a.admit(&limited).await.unwrap();
    }

    #[tokio::test]
    async fn a_cancelled_waiter_leaves_no_trace() {
        let a = FairAdmission::new(bounds(1, 1, 0));
        let c = caller("x", Priority::Batch, Some(2));
        let held = a.admit(&c).await.unwrap();
        let a2 = a.clone();
        let c2 = c.clone();
        let w = tokio::spawn(async move { a2.admit(&c2).await.map(drop) });
        until_waiting(&a, 1).await;
        // The queue is full for others.
        let full = a
            .admit(&caller("y", Priority::Batch, None))
            .await
            .unwrap_err();
        assert_eq!(full.code(), tonic::Code::ResourceExhausted);
        w.abort();
        let _ = w.await;
        assert_eq!(a.waiting(), 0);
        drop(held);
        // Both of x's places are free again.
        let p1 = a.admit(&c).await.unwrap();
        assert_eq!(a.running(), (0, 1));
        drop(p1);
        assert_eq!(a.running(), (0, 0));
    }
}
