//! Decoding many addition requests at once through the engine's step-level [`DecodeBatch`]:
//! up to `max_batch` sequences advance together (the weights are read once per step for all
//! of them), and a finished sequence's place is refilled from the queue before the next step.
//! Every request carries its sketch's camera view ([`view_angles`]): the networks of schema
//! version 2 are camera-conditioned (engine/MODEL_SPEC.md section 2.4).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use meshpad_engine::{
    AdditionModel, AdditionRequest, Backend, DecodeBatch, DecodeError, FinishReason, SeqId,
    ViewAngles,
};
use meshpad_sketch::Camera;

/// The engine's view of a sketch camera: its azimuth and elevation in degrees.
pub fn view_angles(camera: &Camera) -> ViewAngles {
    ViewAngles {
        azimuth_deg: camera.azimuth_deg(),
        elevation_deg: camera.elevation_deg(),
    }
}

/// What decoding one request gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// Generated tokens (coordinates and `&`, no bos/eos).
    pub tokens: Vec<u16>,
    /// Faces the grammar saw completed.
    pub faces: usize,
    /// Why it stopped; `None` when the engine refused the request (see `error`).
    pub finish: Option<FinishReason>,
    /// The engine's refusal, if it refused.
    pub error: Option<DecodeError>,
}

/// Totals of one [`decode_all`] call.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DecodeStats {
    /// Tokens generated over all requests.
    pub tokens: usize,
    /// Decoder steps taken.
    pub steps: usize,
    /// Wall time including prefill, seconds.
    pub seconds: f64,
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

    /// Adds another run's totals.
    pub fn merge(&mut self, other: &DecodeStats) {
        self.tokens += other.tokens;
        self.steps += other.steps;
        self.seconds += other.seconds;
    }
}

/// Decodes requests `0..count`, `max_batch` at a time, in order; `request(i)` builds request
/// `i` when it joins the batch (so thousands of queued requests do not each hold a sketch).
/// Results come back in request order. A request the engine refuses is reported in its
/// [`Decoded`] and does not stop the others.
pub fn decode_all<B: Backend>(
    model: &Arc<AdditionModel<B>>,
    count: usize,
    mut request: impl FnMut(usize) -> AdditionRequest,
    max_batch: usize,
) -> (Vec<Decoded>, DecodeStats) {
    let start = Instant::now();
    let max_batch = max_batch.max(1);
    let mut out: Vec<Decoded> = (0..count)
        .map(|_| Decoded {
            tokens: Vec::new(),
            faces: 0,
            finish: None,
            error: None,
        })
        .collect();
    let mut batch = DecodeBatch::new(Arc::clone(model), max_batch.min(count).max(1));
    let mut live: HashMap<SeqId, usize> = HashMap::new();
    let mut next = 0;
    let mut stats = DecodeStats::default();
    loop {
        while live.len() < max_batch && next < count {
            match batch.add(&request(next)) {
                Ok(id) => {
                    live.insert(id, next);
                }
                Err(e) => out[next].error = Some(e),
            }
            next += 1;
        }
        if live.is_empty() {
            break;
        }
        let events = batch.step();
        stats.steps += 1;
        if events.is_empty() {
            // Cannot happen with live sequences; stop rather than spin.
            break;
        }
        for ev in events {
            let Some(&i) = live.get(&ev.id) else { continue };
            let o = &mut out[i];
            o.tokens.extend_from_slice(ev.tokens());
            stats.tokens += ev.tokens().len();
            o.faces += usize::from(ev.face.is_some());
            if let Some(f) = ev.finished {
                o.finish = Some(f);
                live.remove(&ev.id);
            }
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    (out, stats)
}
