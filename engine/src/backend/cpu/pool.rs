//! One persistent thread pool for all CPU kernels.
//!
//! A decode step runs a few dozen kernels of tens of microseconds each, so waking threads
//! through the OS for every kernel would cost as much as the kernels. The caller thread takes
//! part in every job; the other workers spin on a generation counter for a short while after
//! each job and only then park. With `threads` equal to the core count there is never more
//! runnable work than cores: no oversubscription.
//!
//! Jobs are submitted one at a time (a submit lock serialises concurrent callers), and
//! [`ThreadPool::run`] returns only after every task finished, which is what allows handing
//! workers a borrowed closure.
#![allow(unsafe_code)]

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

/// How long an idle worker spins before parking.
const SPIN: Duration = Duration::from_micros(200);

type Task<'a> = &'a (dyn Fn(usize) + Sync);

/// The job workers see: a lifetime-erased task pointer and its task count.
#[derive(Clone, Copy)]
struct Job {
    task: *const (dyn Fn(usize) + Sync + 'static),
    tasks: usize,
    generation: u64,
}

// SAFETY: the pointer is only dereferenced while `run` keeps the closure alive, and the
// closure is `Sync`, so sharing it across threads is sound.
unsafe impl Send for Job {}

struct Shared {
    job: Mutex<Option<Job>>,
    generation: AtomicU64,
    /// `generation << 32 | next task index`: a worker can only claim tasks of the job whose
    /// generation it read together with the task pointer.
    next: AtomicU64,
    done: AtomicUsize,
    panicked: AtomicBool,
    shutdown: AtomicBool,
    sleepers: Vec<AtomicBool>,
}

/// A fixed set of worker threads plus the calling thread.
pub struct ThreadPool {
    shared: Arc<Shared>,
    workers: Vec<(JoinHandle<()>, Thread)>,
    submit: Mutex<()>,
    threads: usize,
}

impl std::fmt::Debug for ThreadPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ThreadPool")
            .field("threads", &self.threads)
            .finish()
    }
}

impl ThreadPool {
    /// A pool running jobs on `threads` threads in all, the caller included (at least 1).
    pub fn new(threads: usize) -> Self {
        let threads = threads.max(1);
        let shared = Arc::new(Shared {
            job: Mutex::new(None),
            generation: AtomicU64::new(0),
            next: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            shutdown: AtomicBool::new(false),
            sleepers: (1..threads).map(|_| AtomicBool::new(false)).collect(),
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for index in 0..threads - 1 {
            let s = Arc::clone(&shared);
            let spawned = thread::Builder::new()
                .name(format!("meshpad-cpu-{index}"))
                .spawn(move || worker(&s, index));
            // A pool that cannot spawn runs on fewer threads; jobs still complete.
            if let Ok(handle) = spawned {
                let t = handle.thread().clone();
                workers.push((handle, t));
            }
        }
        let threads = workers.len() + 1;
        Self {
            shared,
            workers,
            submit: Mutex::new(()),
            threads,
        }
    }

    /// Threads taking part in a job, the caller included.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `task(i)` for every `i < tasks`, spread over the pool; returns when all finished.
    pub fn run(&self, tasks: usize, task: Task<'_>) {
        if tasks == 0 {
            return;
        }
        if tasks == 1 || self.workers.is_empty() {
            for i in 0..tasks {
                task(i);
            }
            return;
        }
        let _guard = self
            .submit
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let s = &*self.shared;
        // SAFETY: only the lifetime is erased; `run` does not return before every task
        // finished (`done == tasks`) and the job is cleared, so no worker holds the pointer
        // past the closure's life.
        let erased: *const (dyn Fn(usize) + Sync + 'static) =
            unsafe { std::mem::transmute::<Task<'_>, Task<'static>>(task) };
        let generation = (s.generation.load(Ordering::SeqCst) + 1) & 0xFFFF_FFFF;
        s.done.store(0, Ordering::SeqCst);
        s.next.store(generation << 32, Ordering::SeqCst);
        {
            let mut job = s
                .job
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            *job = Some(Job {
                task: erased,
                tasks,
                generation,
            });
        }
        s.generation.store(generation, Ordering::SeqCst);
        for (i, (_, t)) in self.workers.iter().enumerate() {
            if s.sleepers[i].load(Ordering::SeqCst) {
                t.unpark();
            }
        }
        // SAFETY: `task` outlives this call, and this call outlives the job.
        unsafe { claim_tasks(s, erased, tasks, generation) };
        while s.done.load(Ordering::Acquire) < tasks {
            std::hint::spin_loop();
        }
        *s.job
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = None;
        if s.panicked.swap(false, Ordering::SeqCst) {
            panic!("a CPU kernel task panicked");
        }
    }
}

/// Claims and runs tasks of job `generation` until none is left.
///
/// # Safety
/// `task` points to a live closure for as long as job `generation` has unfinished tasks.
unsafe fn claim_tasks(
    s: &Shared,
    task: *const (dyn Fn(usize) + Sync + 'static),
    tasks: usize,
    generation: u64,
) {
    loop {
        let cur = s.next.load(Ordering::Acquire);
        let i = (cur & 0xFFFF_FFFF) as usize;
        if cur >> 32 != generation || i >= tasks {
            break;
        }
        if s.next
            .compare_exchange_weak(cur, cur + 1, Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            continue;
        }
        // SAFETY: index i < tasks of this generation is claimed and not yet done, so `run`
        // is still waiting and the closure is alive (the function's contract).
        let task: Task<'_> = unsafe { &*task };
        if catch_unwind(AssertUnwindSafe(|| task(i))).is_err() {
            s.panicked.store(true, Ordering::SeqCst);
        }
        s.done.fetch_add(1, Ordering::AcqRel);
    }
}

fn worker(s: &Shared, index: usize) {
    let mut seen = 0u64;
    loop {
        let started = Instant::now();
        let mut spins = 0u32;
        loop {
            if s.shutdown.load(Ordering::Acquire) {
                return;
            }
            if s.generation.load(Ordering::Acquire) != seen {
                break;
            }
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) && started.elapsed() > SPIN {
                s.sleepers[index].store(true, Ordering::SeqCst);
                if s.generation.load(Ordering::SeqCst) == seen && !s.shutdown.load(Ordering::SeqCst)
                {
                    thread::park();
                }
                s.sleepers[index].store(false, Ordering::SeqCst);
            }
        }
        seen = s.generation.load(Ordering::Acquire);
        let job = *s
            .job
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(job) = job {
            // SAFETY: `run` keeps the closure alive until every task of `job.generation`
            // is done, and `claim_tasks` only touches it after claiming such a task.
            unsafe { claim_tasks(s, job.task, job.tasks, job.generation) };
        }
    }
}

impl Drop for ThreadPool {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        for (handle, t) in self.workers.drain(..) {
            t.unpark();
            // A worker that panicked outside a task has nothing left to clean up.
            let _ = handle.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_every_task_once() {
        let pool = ThreadPool::new(3);
        for tasks in [0, 1, 2, 7, 100] {
            let hits: Vec<AtomicUsize> = (0..tasks).map(|_| AtomicUsize::new(0)).collect();
            pool.run(tasks, &|i| {
                hits[i].fetch_add(1, Ordering::SeqCst);
            });
            assert!(hits.iter().all(|h| h.load(Ordering::SeqCst) == 1));
        }
    }

    #[test]
    fn survives_parking_between_jobs() {
        let pool = ThreadPool::new(2);
        let sum = AtomicUsize::new(0);
        for round in 0..3 {
            pool.run(4, &|i| {
                sum.fetch_add(i, Ordering::SeqCst);
            });
            if round == 1 {
                thread::sleep(Duration::from_millis(5));
            }
        }
        assert_eq!(sum.load(Ordering::SeqCst), 18);
    }
}
