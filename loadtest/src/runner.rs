//! Sending the load: closed-loop workers or an open-loop schedule, the stop at the count,
//! the time limit or Ctrl-C, and the progress line on stderr.

use std::io::{IsTerminal as _, Write as _};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_server::client::AuthChannel;
use tokio::sync::watch;
use tokio::task::JoinSet;
use tokio::time::Instant;

use crate::args::Args;
use crate::report::Recorder;
use crate::requests::{Request, Workload};

/// How long past its deadline a call may take before the load generator gives up on it
/// itself (the deadline travels as grpc-timeout and is normally enforced before that).
const DEADLINE_SLACK: Duration = Duration::from_secs(1);

/// The client every request goes through.
pub type Client = OrchestratorClient<AuthChannel>;

/// What one run gives back.
#[derive(Debug)]
pub struct Outcome {
    /// Every answer.
    pub recorder: Recorder,
    /// From the first send to the last answer (open-loop: at least the schedule's length).
    pub duration: Duration,
    /// Stopped by Ctrl-C.
    pub interrupted: bool,
}

/// State the senders, the progress line and the report share.
#[derive(Debug)]
struct Shared {
    recorder: Mutex<Recorder>,
    sent: AtomicU64,
    answered: AtomicU64,
    failed: AtomicU64,
    workload: Workload,
    deadline: Duration,
}

impl Shared {
    async fn send(&self, client: Client, request: Request, since: Instant) {
        self.sent.fetch_add(1, Ordering::Relaxed);
        let op = request.op();
        let code = tokio::time::timeout(
            self.deadline + DEADLINE_SLACK,
            call(client, request, self.deadline),
        )
        .await
        .unwrap_or(tonic::Code::DeadlineExceeded);
        let latency = since.elapsed();
        if code != tonic::Code::Ok {
            self.failed.fetch_add(1, Ordering::Relaxed);
        }
        self.recorder
            .lock()
            .expect("the recorder lock is never poisoned")
            .record(op, latency, code);
        self.answered.fetch_add(1, Ordering::Relaxed);
    }
}

/// Sends `request` with `deadline`; the status code of the answer.
async fn call(mut client: Client, request: Request, deadline: Duration) -> tonic::Code {
    fn with_deadline<T>(m: T, deadline: Duration) -> tonic::Request<T> {
        let mut r = tonic::Request::new(m);
        r.set_timeout(deadline);
        r
    }
    let result = match request {
        Request::Generate(m) => client.generate(with_deadline(m, deadline)).await.map(drop),
        Request::Edit(m) => client.edit(with_deadline(m, deadline)).await.map(drop),
        Request::Render(m) => client
            .render_sketch(with_deadline(m, deadline))
            .await
            .map(drop),
    };
    result.err().map_or(tonic::Code::Ok, |s| s.code())
}

/// Sets the stop flag at the time limit or on Ctrl-C; true in the second case.
async fn stopper(limit: Option<Duration>, tx: watch::Sender<bool>) -> bool {
    let timer = async {
        match limit {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending().await,
        }
    };
    let interrupt = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let interrupted = tokio::select! {
        () = timer => false,
        () = interrupt => true,
    };
    if interrupted {
        eprintln!(
            "\nmeshpad-loadtest: interrupted; waiting for the requests in flight (Ctrl-C again \
             to quit without a report)"
        );
        tokio::spawn(async {
            if tokio::signal::ctrl_c().await.is_ok() {
                std::process::exit(130);
            }
        });
    }
    let _ = tx.send(true);
    interrupted
}

/// Closed-loop: each worker sends its next request when the last is answered.
async fn closed_loop(
    shared: Arc<Shared>,
    clients: &[Client],
    limit: Option<u64>,
    stop: watch::Receiver<bool>,
) {
    let next = Arc::new(AtomicU64::new(0));
    let mut workers = JoinSet::new();
    for client in clients {
        let (shared, next, stop, client) = (
            Arc::clone(&shared),
            Arc::clone(&next),
            stop.clone(),
            client.clone(),
        );
        workers.spawn(async move {
            loop {
                if *stop.borrow() {
                    break;
                }
                let k = next.fetch_add(1, Ordering::Relaxed);
                if limit.is_some_and(|n| k >= n) {
                    break;
                }
                let request = shared.workload.request(k);
                shared.send(client.clone(), request, Instant::now()).await;
            }
        });
    }
    while workers.join_next().await.is_some() {}
}

/// Open-loop: request `k` is due at `start + k / rate`, sent then whatever is in flight,
/// and its latency counts from that time.
async fn open_loop(
    shared: Arc<Shared>,
    clients: &[Client],
    rate: f64,
    limit: Option<u64>,
    time_limit: Option<Duration>,
    mut stop: watch::Receiver<bool>,
) {
    let start = Instant::now();
    let mut in_flight = JoinSet::new();
    let mut k: u64 = 0;
    loop {
        if limit.is_some_and(|n| k >= n) {
            break;
        }
        let offset = Duration::from_secs_f64(k as f64 / rate);
        if time_limit.is_some_and(|t| offset >= t) {
            break;
        }
        let due = start + offset;
        tokio::select! {
            () = tokio::time::sleep_until(due) => {}
            _ = stop.changed() => {}
        }
        if *stop.borrow() {
            break;
        }
        let shared = Arc::clone(&shared);
        let client = clients[(k % clients.len() as u64) as usize].clone();
        in_flight.spawn(async move {
            let request = shared.workload.request(k);
            shared.send(client, request, due).await;
        });
        // Reap what has finished so the set does not grow with the run.
        while in_flight.try_join_next().is_some() {}
        k += 1;
    }
    while in_flight.join_next().await.is_some() {}
}

/// Prints the progress line until `done` fires: redrawn in place on a terminal, a plain line
/// every few seconds otherwise.
async fn progress(shared: Arc<Shared>, limit: Option<u64>, mut done: watch::Receiver<bool>) {
    let tty = std::io::stderr().is_terminal();
    let every = if tty {
        Duration::from_millis(250)
    } else {
        Duration::from_secs(5)
    };
    let start = Instant::now();
    let mut tick = tokio::time::interval_at(start + every, every);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = done.changed() => break,
        }
        let t = start.elapsed().as_secs_f64();
        let sent = shared.sent.load(Ordering::Relaxed);
        let answered = shared.answered.load(Ordering::Relaxed);
        let failed = shared.failed.load(Ordering::Relaxed);
        let of = limit.map(|n| format!("/{n}")).unwrap_or_default();
        let line = format!(
            "{t:6.1} s  {answered}{of} answered ({failed} errors), {} in flight, {:.2} req/s",
            sent.saturating_sub(answered),
            if t > 0.0 { answered as f64 / t } else { 0.0 }
        );
        let mut err = std::io::stderr().lock();
        let _ = if tty {
            write!(err, "\r\x1b[2K{line}")
        } else {
            writeln!(err, "meshpad-loadtest: {line}")
        };
        let _ = err.flush();
    }
    if tty {
        let _ = write!(std::io::stderr(), "\r\x1b[2K");
    }
}

/// Runs the load of `args` through `clients` (one per connection) and waits for every
/// answer.
pub async fn run(args: &Args, workload: Workload, clients: &[Client]) -> Outcome {
    let shared = Arc::new(Shared {
        recorder: Mutex::new(Recorder::new(args.mix.ops())),
        sent: AtomicU64::new(0),
        answered: AtomicU64::new(0),
        failed: AtomicU64::new(0),
        workload,
        deadline: Duration::from_millis(args.deadline_ms),
    });
    let time_limit = args.time_limit();
    let (stop_tx, stop_rx) = watch::channel(false);
    let (done_tx, done_rx) = watch::channel(false);
    // Open-loop, the schedule itself ends at the time limit (every request due before it is
    // sent, however late), so only Ctrl-C stops it early.
    let stop_at = if args.rate.is_some() {
        None
    } else {
        time_limit
    };
    let stopper = tokio::spawn(stopper(stop_at, stop_tx));
    let progress = tokio::spawn(progress(Arc::clone(&shared), args.requests, done_rx));
    let start = Instant::now();
    match args.rate {
        Some(rate) => {
            open_loop(
                Arc::clone(&shared),
                clients,
                rate,
                args.requests,
                time_limit,
                stop_rx,
            )
            .await;
        }
        None => closed_loop(Arc::clone(&shared), clients, args.requests, stop_rx).await,
    }
    let mut duration = start.elapsed();
    if let Some(rate) = args.rate {
        // Open-loop, the run lasts at least its schedule: n requests at `rate` take n / rate.
        let sent = shared.sent.load(Ordering::Relaxed);
        duration = duration.max(Duration::from_secs_f64(sent as f64 / rate));
    }
    let _ = done_tx.send(true);
    let _ = progress.await;
    let interrupted = if stopper.is_finished() {
        stopper.await.unwrap_or(false)
    } else {
        stopper.abort();
        false
    };
    let recorder = shared
        .recorder
        .lock()
        .expect("the recorder lock is never poisoned")
        .clone();
    Outcome {
        recorder,
        duration,
        interrupted,
    }
}
