//! The one loop that drives [`DecodeBatch`]: requests `0..count` join as places free up, every
//! step advances all live ones, and each step's events go to the caller as they happen.
//! Batched callers (the pipeline's candidates, the evaluation) and the blocking [`generate`]
//! (one request) all decode through [`decode_all`].
//!
//! [`generate`]: crate::decode::generate::generate

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crate::backend::Backend;
use crate::decode::batch::{AdditionRequest, DecodeBatch, SeqEvent, SeqId};
use crate::decode::generate::CancelToken;
use crate::decode::grammar::FinishReason;
use crate::error::DecodeError;
use crate::models::addition::AdditionModel;

/// What decoding one request gave.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Decoded {
    /// Generated tokens (coordinates and `&`, no bos/eos).
    pub tokens: Vec<u16>,
    /// Faces the grammar saw completed.
    pub faces: usize,
    /// Why it stopped; `None` when the engine refused the request or it was cancelled (see
    /// `error`).
    pub finish: Option<FinishReason>,
    /// The engine's refusal, or [`DecodeError::Cancelled`].
    pub error: Option<DecodeError>,
}

/// How [`decode_all`] batches: at most `max_batch` sequences at once, and whether requests
/// with the same prefix prefill it once ([`DecodeBatch::set_prefix_sharing`]). A bare
/// `usize` is `max_batch` with sharing on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchOptions {
    /// Most sequences decoding together.
    pub max_batch: usize,
    /// Share prefilled prefixes between sequences.
    pub share_prefixes: bool,
}

impl From<usize> for BatchOptions {
    fn from(max_batch: usize) -> Self {
        BatchOptions {
            max_batch,
            share_prefixes: true,
        }
    }
}

/// Occupancy bins of [`DecodeStats::occupancy`]: steps with 1, 2, ... sequences; the last
/// bin also counts steps with more.
pub const OCCUPANCY_BINS: usize = 32;

/// The decode steps taken with one number of live sequences.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Occupancy {
    /// Steps.
    pub steps: usize,
    /// Tokens they generated.
    pub tokens: usize,
    /// Their wall time, seconds.
    pub seconds: f64,
}

/// Totals of one [`decode_all`] call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeStats {
    /// Tokens generated over all requests.
    pub tokens: usize,
    /// Decoder steps taken.
    pub steps: usize,
    /// Wall time including prefill, seconds.
    pub seconds: f64,
    /// Of which prefill (requests joining the batch), seconds.
    pub prefill_seconds: f64,
    /// Seconds from the start to the first completed face of any request (0 if none).
    pub first_face_seconds: f64,
    /// Prefills run (requests that joined without a prefix shared with another).
    pub prefills: usize,
    /// Decode steps by the sequences they advanced: `occupancy[n - 1]` holds the steps of
    /// `n` live sequences (the last bin `OCCUPANCY_BINS` or more).
    pub occupancy: [Occupancy; OCCUPANCY_BINS],
}

impl Default for DecodeStats {
    fn default() -> Self {
        DecodeStats {
            tokens: 0,
            steps: 0,
            seconds: 0.0,
            prefill_seconds: 0.0,
            first_face_seconds: 0.0,
            prefills: 0,
            occupancy: [Occupancy::default(); OCCUPANCY_BINS],
        }
    }
}

impl DecodeStats {
    /// Generated tokens per second of wall time (0 without time).
    pub fn tokens_per_s(&self) -> f64 {
        if self.seconds > 0.0 {
            self.tokens as f64 / self.seconds
        } else {
            0.0
        }
    }

    /// Adds another run's totals (the first-face time of the first run is kept).
    pub fn merge(&mut self, other: &DecodeStats) {
        self.tokens += other.tokens;
        self.steps += other.steps;
        self.seconds += other.seconds;
        self.prefill_seconds += other.prefill_seconds;
        self.prefills += other.prefills;
        for (a, b) in self.occupancy.iter_mut().zip(&other.occupancy) {
            a.steps += b.steps;
            a.tokens += b.tokens;
            a.seconds += b.seconds;
        }
        if self.first_face_seconds == 0.0 {
            self.first_face_seconds = other.first_face_seconds;
        }
    }
}

/// Decodes requests `0..count`, `max_batch` at a time (see [`BatchOptions`]), in order. `request(i)` builds request
/// `i` when it joins the batch (so thousands of queued requests do not each hold a sketch);
/// `on_event(i, event)` sees every step's event of request `i`. Results come back in request
/// order. A request the engine refuses is reported in its [`Decoded`] and does not stop the
/// others; a failed step ends the requests in the batch with its error. Once `cancel` fires, no further step runs: unfinished requests end with
/// [`DecodeError::Cancelled`].
pub fn decode_all<B: Backend>(
    model: &Arc<AdditionModel<B>>,
    count: usize,
    mut request: impl FnMut(usize) -> AdditionRequest,
    options: impl Into<BatchOptions>,
    cancel: &CancelToken,
    mut on_event: impl FnMut(usize, &SeqEvent),
) -> (Vec<Decoded>, DecodeStats) {
    let start = Instant::now();
    let options = options.into();
    let max_batch = options.max_batch.max(1);
    let mut out: Vec<Decoded> = vec![Decoded::default(); count];
    let mut stats = DecodeStats::default();
    let mut batch = match DecodeBatch::new(Arc::clone(model), max_batch.min(count).max(1)) {
        Ok(b) => b,
        Err(e) => {
            for o in &mut out {
                o.error = Some(e.clone());
            }
            stats.seconds = start.elapsed().as_secs_f64();
            return (out, stats);
        }
    };
    batch.set_prefix_sharing(options.share_prefixes);
    let mut live: HashMap<SeqId, usize> = HashMap::new();
    let mut next = 0;
    loop {
        if cancel.is_cancelled() {
            for (_, i) in live.drain() {
                out[i].error = Some(DecodeError::Cancelled);
            }
            for o in &mut out[next..] {
                o.error = Some(DecodeError::Cancelled);
            }
            break;
        }
        let joining = Instant::now();
        while live.len() < max_batch && next < count {
            match batch.add(&request(next)) {
                Ok(id) => {
                    live.insert(id, next);
                }
                Err(e) => out[next].error = Some(e),
            }
            next += 1;
        }
        stats.prefill_seconds += joining.elapsed().as_secs_f64();
        if live.is_empty() {
            break;
        }
        let stepping = Instant::now();
        let width = live.len().min(OCCUPANCY_BINS);
        let events = match batch.step() {
            Ok(events) => events,
            // The batch dropped its sequences; later requests still get their own try.
            Err(e) => {
                for (_, i) in live.drain() {
                    out[i].error = Some(e.clone());
                }
                continue;
            }
        };
        stats.steps += 1;
        let bin = &mut stats.occupancy[width - 1];
        bin.steps += 1;
        bin.seconds += stepping.elapsed().as_secs_f64();
        bin.tokens += events.iter().map(|e| e.tokens().len()).sum::<usize>();
        if events.is_empty() {
            // Cannot happen with live sequences; stop rather than spin.
            break;
        }
        for ev in events {
            let Some(&i) = live.get(&ev.id) else { continue };
            let o = &mut out[i];
            o.tokens.extend_from_slice(ev.tokens());
            stats.tokens += ev.tokens().len();
            if ev.face.is_some() {
                o.faces += 1;
                if stats.first_face_seconds == 0.0 {
                    stats.first_face_seconds = start.elapsed().as_secs_f64();
                }
            }
            on_event(i, ev);
            if let Some(f) = ev.finished {
                o.finish = Some(f);
                live.remove(&ev.id);
            }
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    stats.prefills = batch.prefills();
    (out, stats)
}
