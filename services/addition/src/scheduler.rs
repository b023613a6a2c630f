//! Step-level continuous batching across requests: one thread owns the engine's
//! [`DecodeBatch`]; requests arrive on a channel, each candidate a sequence. Between two steps,
//! sequences of requests whose caller went away are removed (so a cancelled call stops within
//! one step), and waiting sequences join. While others are decoding, at most one joins per
//! step, so a joining prefill delays the running sequences by one prefill at most instead of
//! a whole request's worth.
//!
//! Which waiting sequence joins next: an interactive request's (oldest first) before any
//! batch request's; among batch requests, the tenant with the fewest sequences in the batch
//! (oldest first among equals), so a tenant with many clients does not crowd out one with
//! few. Batch sequences fill at most `batch_max` places of the batch, so an interactive
//! request finds room the step it arrives instead of waiting for a batch candidate to end.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Instant;

use meshpad_engine::{
    AdditionModel, AdditionRequest, Backend, Constraint, DecodeBatch, DecodeStats, Face,
};
use meshpad_mesh::tokenizer;
use meshpad_pipeline::constraint::sketch_constraint;
use meshpad_pipeline::local::view_angles;
use meshpad_pipeline::{AddRequest, Added, CandidateTokens, ModelError};
use meshpad_server::metrics as m;
use meshpad_server::{Caller, Priority, Tenant};
use tokio::sync::mpsc as tmpsc;

/// What a request hears back while it decodes.
#[derive(Debug)]
pub enum Event {
    /// A candidate completed a face.
    Face {
        /// The candidate.
        candidate: usize,
        /// Its grid vertices.
        face: Face,
    },
    /// Totals so far, sent after each step the request took part in.
    Progress {
        /// Tokens generated over its candidates.
        tokens: usize,
        /// Faces generated over its candidates.
        faces: usize,
        /// Candidates finished.
        finished: usize,
    },
    /// The last event: every candidate, or why the request failed.
    Done(Box<Result<Added, ModelError>>),
}

/// A validated request on its way to the batch.
#[derive(Debug)]
pub struct Job {
    /// The request.
    pub request: AddRequest,
    /// Where its events go; a closed receiver cancels it.
    pub events: tmpsc::UnboundedSender<Event>,
    /// The request's span, entered whenever the scheduler works for it.
    pub span: tracing::Span,
    /// Who it is for: its priority and tenant decide when its candidates join.
    pub caller: Caller,
}

/// The handle requests are submitted through.
#[derive(Debug, Clone)]
pub struct Scheduler {
    tx: mpsc::Sender<Job>,
    waiting: Arc<AtomicUsize>,
    thread: Arc<std::thread::JoinHandle<()>>,
}

impl Scheduler {
    /// Starts the batching thread over `model`, decoding up to `max_batch` sequences at once,
    /// at most `batch_max` of them batch requests' (at least 1). Fails if the batch's device
    /// buffers cannot be made or the thread cannot start.
    pub fn start<B: Backend>(
        model: Arc<AdditionModel<B>>,
        max_batch: usize,
        batch_max: usize,
    ) -> std::io::Result<Scheduler> {
        let (tx, rx) = mpsc::channel();
        let waiting = Arc::new(AtomicUsize::new(0));
        let w = Arc::clone(&waiting);
        let max_batch = max_batch.max(1);
        let batch_max = batch_max.clamp(1, max_batch);
        let batch = DecodeBatch::new(model, max_batch).map_err(std::io::Error::other)?;
        let thread = std::thread::Builder::new()
            .name("addition-batch".into())
            .spawn(move || Loop::new(batch, max_batch, batch_max, w).run(&rx))?;
        Ok(Scheduler {
            tx,
            waiting,
            thread: Arc::new(thread),
        })
    }

    /// False once the batching thread has ended (it only does on a bug): the service can no
    /// longer generate and must stop reporting SERVING.
    pub fn is_running(&self) -> bool {
        !self.thread.is_finished()
    }

    /// Queues a job; its events arrive on the job's channel.
    pub fn submit(&self, job: Job) -> Result<(), ModelError> {
        self.waiting
            .fetch_add(job.request.candidates.len(), Ordering::SeqCst);
        self.tx
            .send(job)
            .map_err(|_| ModelError::Unavailable("the batching thread has stopped".into()))
    }

    /// Sequences waiting to join the batch.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::SeqCst)
    }
}

struct Active {
    job: Job,
    sketch: Vec<f32>,
    kept: Vec<u16>,
    constraint: Option<Constraint>,
    results: Vec<Option<CandidateTokens>>,
    unfinished: usize,
    tokens: usize,
    faces: usize,
    joined: Option<Instant>,
    prefill_seconds: f64,
    steps: usize,
    first_face: Option<f64>,
    live: Vec<u64>,
}

impl Active {
    fn gone(&self) -> bool {
        self.job.events.is_closed()
    }

    fn send(&self, e: Event) {
        // A closed channel is noticed before the next step.
        let _ = self.job.events.send(e);
    }
}

struct Loop<B: Backend> {
    batch: DecodeBatch<B>,
    max_batch: usize,
    batch_max: usize,
    waiting: Arc<AtomicUsize>,
    jobs: HashMap<u64, Active>,
    next_job: u64,
    queue: VecDeque<(u64, usize)>,
    live: HashMap<u64, (u64, usize, Instant)>,
}

impl<B: Backend> Loop<B> {
    fn new(
        batch: DecodeBatch<B>,
        max_batch: usize,
        batch_max: usize,
        waiting: Arc<AtomicUsize>,
    ) -> Self {
        Loop {
            batch,
            max_batch,
            batch_max,
            waiting,
            jobs: HashMap::new(),
            next_job: 0,
            queue: VecDeque::new(),
            live: HashMap::new(),
        }
    }

    fn run(mut self, rx: &mpsc::Receiver<Job>) {
        loop {
            if self.live.is_empty() && self.queue.is_empty() {
                match rx.recv() {
                    Ok(job) => self.accept(job),
                    Err(_) => return,
                }
            }
            while let Ok(job) = rx.try_recv() {
                self.accept(job);
            }
            self.drop_abandoned();
            self.admit();
            metrics::gauge!(m::QUEUE_SIZE).set(self.queue.len() as f64);
            metrics::gauge!(m::BATCH_SIZE).set(self.live.len() as f64);
            if !self.live.is_empty() {
                self.step();
            }
        }
    }

    fn accept(&mut self, job: Job) {
        let id = self.next_job;
        self.next_job += 1;
        let n = job.request.candidates.len();
        let sketch = job.request.strokes.to_model_input();
        let kept = tokenizer::tokenize(&job.request.kept).tokens;
        let r = &job.request;
        let constraint = sketch_constraint(&r.strokes, &r.camera, r.hold);
        self.queue.extend((0..n).map(|c| (id, c)));
        self.jobs.insert(
            id,
            Active {
                job,
                sketch,
                kept,
                constraint,
                results: vec![None; n],
                unfinished: n,
                tokens: 0,
                faces: 0,
                joined: None,
                prefill_seconds: 0.0,
                steps: 0,
                first_face: None,
                live: Vec::new(),
            },
        );
    }

    /// Removes every sequence and queued candidate of jobs whose caller is gone.
    fn drop_abandoned(&mut self) {
        let gone: Vec<u64> = self
            .jobs
            .iter()
            .filter(|(_, a)| a.gone())
            .map(|(&id, _)| id)
            .collect();
        for id in gone {
            self.finish_job(id, None);
        }
    }

    /// Ends job `id`: its sequences leave the batch, its queued candidates the queue;
    /// `result` (if any) is its last event.
    fn finish_job(&mut self, id: u64, result: Option<Result<Added, ModelError>>) {
        let Some(a) = self.jobs.remove(&id) else {
            return;
        };
        for seq in &a.live {
            let _ = self.batch.remove(*seq);
            self.live.remove(seq);
        }
        let before = self.queue.len();
        self.queue.retain(|&(j, _)| j != id);
        self.waiting
            .fetch_sub(before - self.queue.len(), Ordering::SeqCst);
        match result {
            Some(r) => a.send(Event::Done(Box::new(r))),
            None => a
                .job
                .span
                .in_scope(|| tracing::info!("cancelled by the caller; sequences removed")),
        }
    }

    fn priority(&self, job: u64) -> Priority {
        self.jobs
            .get(&job)
            .map_or(Priority::Interactive, |a| a.job.caller.priority)
    }

    /// The place in the queue of the candidate that joins next, if any may: see the module.
    /// A job with `enough` candidates decoding holds its others back until one finishes.
    fn next(&self) -> Option<usize> {
        let live = self.live.values().map(|&(id, _, _)| id);
        let eligible: Vec<usize> = (0..self.queue.len())
            .filter(|&i| {
                let id = self.queue[i].0;
                self.jobs
                    .get(&id)
                    .is_none_or(|a| a.live.len() < a.job.request.enough.max(1))
            })
            .collect();
        pick_next(
            eligible.iter().map(|&i| {
                let id = self.queue[i].0;
                let a = self.jobs.get(&id);
                (
                    id,
                    a.map_or(Priority::Interactive, |a| a.job.caller.priority),
                    a.map(|a| &a.job.caller.tenant),
                )
            }),
            live.map(|id| {
                (
                    self.priority(id),
                    self.jobs.get(&id).map(|a| &a.job.caller.tenant),
                )
            }),
            self.batch_max,
        )
        .map(|k| eligible[k])
    }

    fn admit(&mut self) {
        let running = !self.live.is_empty();
        let mut joined = 0;
        while self.live.len() < self.max_batch && !(running && joined >= 1) {
            let Some(i) = self.next() else {
                break;
            };
            let Some((id, c)) = self.queue.remove(i) else {
                break;
            };
            self.waiting.fetch_sub(1, Ordering::SeqCst);
            let Some(a) = self.jobs.get_mut(&id) else {
                continue;
            };
            let r = &a.job.request;
            let req = AdditionRequest {
                sketch: a.sketch.clone(),
                view: Some(view_angles(&r.camera)),
                kept: a.kept.clone(),
                sampling: r.candidates[c],
                use_speculator: r.use_speculator,
                max_faces: r.max_faces,
                min_new_tokens: r.min_new_tokens,
                constraint: a.constraint.clone(),
            };
            let start = Instant::now();
            let added = a.job.span.in_scope(|| self.batch.add(&req));
            let secs = start.elapsed().as_secs_f64();
            metrics::histogram!(m::PREFILL_DURATION).record(secs);
            joined += 1;
            match added {
                Ok(seq) => {
                    a.prefill_seconds += secs;
                    a.joined.get_or_insert(start);
                    a.live.push(seq);
                    self.live.insert(seq, (id, c, start));
                }
                Err(e) => {
                    // Candidates share their inputs: one refused is all refused.
                    self.finish_job(id, Some(Err(ModelError::from(e))));
                }
            }
        }
    }

    fn step(&mut self) {
        let start = Instant::now();
        let events = match self.batch.step() {
            Ok(events) => events.to_vec(),
            Err(e) => {
                // The batch dropped every sequence: each job in it fails with the device's error.
                tracing::error!(error = %e, "decode step failed");
                let ids: Vec<u64> = self.live.values().map(|&(id, _, _)| id).collect();
                self.live.clear();
                for id in ids {
                    if self.jobs.contains_key(&id) {
                        self.finish_job(id, Some(Err(ModelError::from(e.clone()))));
                    }
                }
                return;
            }
        };
        metrics::histogram!(m::DECODE_DURATION).record(start.elapsed().as_secs_f64());
        if events.is_empty() {
            // Live sequences always step; a batch that reports nothing has lost them.
            let ids: Vec<u64> = self.jobs.keys().copied().collect();
            for id in ids {
                let e = ModelError::Internal("the decode step reported no sequence".into());
                self.finish_job(id, Some(Err(e)));
            }
            return;
        }
        let mut touched: Vec<u64> = Vec::new();
        for ev in events {
            let Some(&(id, c, joined)) = self.live.get(&ev.id) else {
                continue;
            };
            let Some(a) = self.jobs.get_mut(&id) else {
                continue;
            };
            let n = ev.tokens().len();
            a.tokens += n;
            metrics::counter!(m::TOKENS_GENERATED).increment(n as u64);
            if let Some(face) = ev.face {
                a.faces += 1;
                metrics::counter!(m::FACES_GENERATED).increment(1);
                if a.first_face.is_none() {
                    let t = a.joined.map_or(0.0, |j| j.elapsed().as_secs_f64());
                    a.first_face = Some(t);
                    metrics::histogram!(m::TIME_TO_FIRST_FACE).record(t);
                }
                a.send(Event::Face { candidate: c, face });
            }
            let r = &mut a.results[c];
            let tokens = &mut r.get_or_insert_with(|| CandidateTokens {
                tokens: Vec::new(),
                finish: None,
                dropped: false,
                steps: 0,
            });
            tokens.tokens.extend_from_slice(ev.tokens());
            tokens.steps += 1;
            if let Some(f) = ev.finished {
                tokens.finish = Some(f);
                let t = tokens.tokens.len().max(1) as f64;
                metrics::histogram!(m::TIME_PER_TOKEN).record(joined.elapsed().as_secs_f64() / t);
                a.unfinished -= 1;
                a.live.retain(|&s| s != ev.id);
                self.live.remove(&ev.id);
            }
            if !touched.contains(&id) {
                touched.push(id);
            }
        }
        for id in touched {
            let Some(a) = self.jobs.get_mut(&id) else {
                continue;
            };
            a.steps += 1;
            a.send(Event::Progress {
                tokens: a.tokens,
                faces: a.faces,
                finished: a.results.len() - a.unfinished,
            });
            let finished = a.results.len() - a.unfinished;
            // Done when every candidate is, or `enough` are: the others are dropped.
            if a.unfinished == 0 || finished >= a.job.request.enough.max(1) {
                let stats = DecodeStats {
                    tokens: a.tokens,
                    steps: a.steps,
                    seconds: a.joined.map_or(0.0, |j| j.elapsed().as_secs_f64()),
                    prefill_seconds: a.prefill_seconds,
                    first_face_seconds: a.first_face.unwrap_or(0.0),
                    ..DecodeStats::default()
                };
                let candidates = a
                    .results
                    .iter_mut()
                    .map(|r| {
                        let mut c = r.take().unwrap_or(CandidateTokens {
                            tokens: Vec::new(),
                            finish: None,
                            dropped: false,
                            steps: 0,
                        });
                        c.dropped = c.finish.is_none();
                        c
                    })
                    .collect();
                a.job.span.in_scope(|| {
                    tracing::info!(
                        tokens = stats.tokens,
                        steps = stats.steps,
                        seconds = stats.seconds,
                        "decoded"
                    )
                });
                self.finish_job(
                    id,
                    Some(Ok(Added {
                        candidates,
                        steps: stats.steps,
                        stats,
                    })),
                );
            }
        }
    }
}

/// The index in `queue` (job, priority, tenant; oldest first) of the candidate to join next,
/// given the sequences in the batch (`live`: priority, tenant) and the most that may be
/// batch requests': the oldest interactive one, else the oldest of the batch tenant with the
/// fewest live sequences while batch is under its bound.
fn pick_next<'a>(
    queue: impl Iterator<Item = (u64, Priority, Option<&'a Tenant>)>,
    live: impl Iterator<Item = (Priority, Option<&'a Tenant>)>,
    batch_max: usize,
) -> Option<usize> {
    let queue: Vec<_> = queue.collect();
    if let Some(i) = queue
        .iter()
        .position(|&(_, p, _)| p == Priority::Interactive)
    {
        return Some(i);
    }
    let mut per_tenant: HashMap<Option<&Tenant>, usize> = HashMap::new();
    let mut batch = 0;
    for (p, t) in live {
        if p == Priority::Batch {
            batch += 1;
            *per_tenant.entry(t).or_default() += 1;
        }
    }
    if batch >= batch_max {
        return None;
    }
    let mut best: Option<(usize, usize)> = None;
    for (i, &(_, _, t)) in queue.iter().enumerate() {
        let n = per_tenant.get(&t).copied().unwrap_or(0);
        if best.is_none_or(|(_, b)| n < b) {
            best = Some((i, n));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshpad_server::Policy;

    fn tenant(name: &str) -> Tenant {
        // Tenants are only made by authentication; a forwarded header is how a test gets one.
        let mut m = tonic::metadata::MetadataMap::new();
        Caller::new(Tenant::anonymous(), Priority::Batch, Policy::default()).forward(&mut m);
        m.insert(meshpad_server::caller::TENANT_HEADER, name.parse().unwrap());
        Caller::forwarded(&m).tenant
    }

    #[test]
    fn interactive_joins_first_then_the_batch_tenant_with_fewest_sequences() {
        let (big, small) = (tenant("big"), tenant("small"));
        let (b, i) = (Priority::Batch, Priority::Interactive);
        let queue = [(1, b, Some(&big)), (2, b, Some(&small)), (3, i, Some(&big))];
        let live = [(b, Some(&big)), (b, Some(&big))];
        assert_eq!(pick_next(queue.into_iter(), live.into_iter(), 8), Some(2));
        // Without the interactive one: small, which has no sequence in the batch.
        assert_eq!(
            pick_next(queue[..2].iter().copied(), live.into_iter(), 8),
            Some(1)
        );
        // Batch at its bound: nothing of batch joins, interactive still does.
        assert_eq!(
            pick_next(queue[..2].iter().copied(), live.into_iter(), 2),
            None
        );
        assert_eq!(pick_next(queue.into_iter(), live.into_iter(), 2), Some(2));
        // Equals: the oldest.
        assert_eq!(
            pick_next(queue[..2].iter().copied(), std::iter::empty(), 8),
            Some(0)
        );
    }
}
