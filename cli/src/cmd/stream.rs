//! `--stream` of `meshpad generate` and `meshpad edit`: the leading candidate's face count on
//! stderr as the faces arrive (from GenerateStream / EditStream with `--server`, from the
//! pipeline's preview in process), and how long the first faces and the result took.

use std::time::{Duration, Instant};

use meshpad_engine::CancelToken;
use meshpad_pipeline::models::FaceEvent;
use meshpad_pipeline::{Preview, PreviewUpdate};

/// Lines are printed at most this often (a reset and the first faces always are).
const EVERY: Duration = Duration::from_millis(100);

/// Prints what a stream shows as it arrives.
#[derive(Debug)]
pub struct Printer {
    started: Instant,
    first: Option<Duration>,
    last_line: Option<Instant>,
    updates: usize,
    /// Faces the client holds for the leading candidate.
    shown: usize,
    candidate: usize,
}

impl Printer {
    /// A printer whose clock starts now (just before the request is sent).
    pub fn start() -> Printer {
        Printer {
            started: Instant::now(),
            first: None,
            last_line: None,
            updates: 0,
            shown: 0,
            candidate: 0,
        }
    }

    /// One message of partial faces: `new` faces of `candidate`, replacing what was shown on
    /// `reset`; `generated` over every candidate.
    pub fn faces(&mut self, candidate: usize, reset: bool, new: usize, generated: usize) {
        let now = Instant::now();
        let at = now - self.started;
        self.updates += 1;
        self.shown = if reset { new } else { self.shown + new };
        self.candidate = candidate;
        let first = self.first.is_none();
        if first {
            self.first = Some(at);
        }
        if first || reset || self.last_line.is_none_or(|t| now - t >= EVERY) {
            self.last_line = Some(now);
            eprintln!(
                "{:>6.0} ms  candidate {candidate}: {} faces{}  ({generated} over all candidates)",
                at.as_secs_f64() * 1000.0,
                self.shown,
                if reset && !first {
                    " (took the lead)"
                } else {
                    ""
                },
            );
        }
    }

    /// An in-process preview update.
    pub fn update(&mut self, u: &PreviewUpdate) {
        self.faces(u.candidate, u.reset, u.faces.len(), u.generated);
    }

    /// The result arrived: prints the summary line.
    pub fn done(&self, faces: usize) {
        let total = self.started.elapsed().as_secs_f64() * 1000.0;
        match self.first {
            Some(f) => eprintln!(
                "streamed: first faces after {:.0} ms, result ({faces} faces) after {total:.0} ms; \
                 {} updates, the last showing {} faces of candidate {}",
                f.as_secs_f64() * 1000.0,
                self.updates,
                self.shown,
                self.candidate,
            ),
            None => eprintln!(
                "streamed: no faces generated; result ({faces} faces) after {total:.0} ms"
            ),
        }
    }
}

/// Runs an in-process operation with `--stream`: `run` gets the face callback that feeds the
/// printer through `preview`.
pub fn in_process<T>(
    mut preview: Preview,
    run: impl FnOnce(&CancelToken, &mut (dyn FnMut(FaceEvent) + Send)) -> T,
) -> (T, Printer) {
    let mut printer = Printer::start();
    let out = run(&CancelToken::new(), &mut |e| {
        if let Some(u) = preview.push(&e) {
            printer.update(&u);
        }
    });
    (out, printer)
}
