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
    /// Ended unfinished (or never started) because its [`Group`] had enough finished members;
    /// `tokens` then hold what it decoded before it left.
    pub dropped: bool,
    /// The decode steps of the call it was live in: `steps.start` the first it took part in,
    /// `steps.end` one past its last (an empty range when it never stepped).
    pub steps: std::ops::Range<usize>,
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
    request: impl FnMut(usize) -> AdditionRequest,
    options: impl Into<BatchOptions>,
    cancel: &CancelToken,
    on_event: impl FnMut(usize, &SeqEvent),
) -> (Vec<Decoded>, DecodeStats) {
    decode_groups(
        model,
        &[Group::every(count)],
        request,
        options,
        cancel,
        on_event,
    )
}

/// Requests decoded as one unit by [`decode_groups`]: `members` requests, of which the group
/// needs `enough` to finish. At most `enough` of them decode at once; the others join as
/// those finish, in order, and once `enough` have finished the group is done: members still
/// decoding leave the batch and members not started never start, both [`Decoded::dropped`].
/// A request's candidates are such a group: sampling more seeds than are reranked keeps the
/// batch full while the slowest candidates would otherwise decode alone, and ends the request
/// when enough candidates are ready instead of when the longest one is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Group {
    /// Requests in the group (contiguous in request order).
    pub members: usize,
    /// Finished requests that complete the group, at most `members` (a larger number is read
    /// as `members`).
    pub enough: usize,
}

impl Group {
    /// A group whose every member runs to its end.
    pub fn every(members: usize) -> Group {
        Group {
            members,
            enough: members,
        }
    }

    // At least one, so that a group always has a member decoding until it is done.
    fn needed(&self) -> usize {
        self.enough.clamp(1, self.members.max(1))
    }
}

#[derive(Debug, Default, Clone, Copy)]
struct GroupState {
    live: usize,
    finished: usize,
    done: bool,
}

/// [`decode_all`] over groups of requests (see [`Group`]): request `i` of the flattened order
/// belongs to the group whose range holds it. Groups that need every member behave exactly as
/// [`decode_all`]; a member's tokens never depend on its group (only whether it runs to its
/// end does).
pub fn decode_groups<B: Backend>(
    model: &Arc<AdditionModel<B>>,
    groups: &[Group],
    mut request: impl FnMut(usize) -> AdditionRequest,
    options: impl Into<BatchOptions>,
    cancel: &CancelToken,
    mut on_event: impl FnMut(usize, &SeqEvent),
) -> (Vec<Decoded>, DecodeStats) {
    let start = Instant::now();
    let options = options.into();
    let max_batch = options.max_batch.max(1);
    let group_of: Vec<usize> = groups
        .iter()
        .enumerate()
        .flat_map(|(g, gr)| std::iter::repeat_n(g, gr.members))
        .collect();
    let count = group_of.len();
    let mut state = vec![GroupState::default(); groups.len()];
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
    // Requests not started yet, in order; a request waits while its group has `enough` live.
    let mut pending: std::collections::VecDeque<usize> = (0..count).collect();
    loop {
        if cancel.is_cancelled() {
            for (_, i) in live.drain() {
                out[i].error = Some(DecodeError::Cancelled);
            }
            for i in pending.drain(..) {
                out[i].error = Some(DecodeError::Cancelled);
            }
            break;
        }
        let joining = Instant::now();
        let mut waiting = std::collections::VecDeque::new();
        while live.len() < max_batch {
            let Some(i) = pending.pop_front() else { break };
            let g = group_of[i];
            let st = &mut state[g];
            if st.done {
                out[i].dropped = true;
                continue;
            }
            if st.live >= groups[g].needed() {
                waiting.push_back(i);
                continue;
            }
            match batch.add(&request(i)) {
                Ok(id) => {
                    live.insert(id, i);
                    st.live += 1;
                    out[i].steps = stats.steps..stats.steps;
                }
                // A refused request counts as ended, so its group does not wait for it.
                Err(e) => {
                    out[i].error = Some(e);
                    st.finished += 1;
                }
            }
        }
        while let Some(i) = waiting.pop_back() {
            pending.push_front(i);
        }
        stats.prefill_seconds += joining.elapsed().as_secs_f64();
        // Nothing live means nothing waits either: a member waits only while its group has
        // live members.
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
                    let st = &mut state[group_of[i]];
                    st.live -= 1;
                    st.finished += 1;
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
        let mut completed = Vec::new();
        for ev in events {
            let Some(&i) = live.get(&ev.id) else { continue };
            let o = &mut out[i];
            o.steps.end = stats.steps;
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
                let g = group_of[i];
                let st = &mut state[g];
                st.live -= 1;
                st.finished += 1;
                if !st.done && st.finished >= groups[g].needed() {
                    st.done = true;
                    completed.push(g);
                }
            }
        }
        // Every member that finished in this step counts (a group may end with more than
        // `enough`); the ones still decoding leave now.
        for g in completed {
            let leaving: Vec<(SeqId, usize)> = live
                .iter()
                .filter(|(_, &i)| group_of[i] == g)
                .map(|(&id, &i)| (id, i))
                .collect();
            for (id, i) in leaving {
                live.remove(&id);
                // The sequence is known to the batch: it was live until now.
                let _ = batch.remove(id);
                out[i].dropped = true;
                state[g].live -= 1;
            }
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    stats.prefills = batch.prefills();
    (out, stats)
}
