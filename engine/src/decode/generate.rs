//! Blocking generation of one request on top of [`DecodeBatch`], with cancellation checked
//! between steps.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::backend::Backend;
use crate::decode::batch::{AdditionRequest, DecodeBatch, SeqEvent};
use crate::decode::grammar::FinishReason;
use crate::error::DecodeError;
use crate::models::addition::AdditionModel;

/// A cancellation flag shared between a request's owner and its decoder.
#[derive(Debug, Clone, Default)]
pub struct CancelToken(Arc<AtomicBool>);

impl CancelToken {
    /// A token not yet cancelled.
    pub fn new() -> Self {
        Self::default()
    }

    /// Requests cancellation; the decoder stops before its next step.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Release);
    }

    /// True once [`Self::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }
}

/// The result of [`generate`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Generation {
    /// The generated body `S_r` (coordinates and `&`, no bos/eos).
    pub tokens: Vec<u16>,
    /// Faces completed.
    pub faces: usize,
    /// Why it stopped.
    pub finish: FinishReason,
}

/// Generates one request to the end, calling `on_event` after every step. Returns
/// [`DecodeError::Cancelled`] if `cancel` fires first.
pub fn generate<B: Backend>(
    model: &Arc<AdditionModel<B>>,
    request: &AdditionRequest,
    cancel: &CancelToken,
    mut on_event: impl FnMut(&SeqEvent),
) -> Result<Generation, DecodeError> {
    let mut batch = DecodeBatch::new(Arc::clone(model), 1);
    let id = batch.add(request)?;
    let mut tokens = Vec::with_capacity(model.config().max_seq_len);
    let mut faces = 0;
    loop {
        if cancel.is_cancelled() {
            batch.remove(id)?;
            return Err(DecodeError::Cancelled);
        }
        let events = batch.step();
        let Some(ev) = events.iter().find(|e| e.id == id) else {
            return Err(DecodeError::UnknownSequence(id));
        };
        tokens.extend_from_slice(ev.tokens());
        faces += usize::from(ev.face.is_some());
        on_event(ev);
        if let Some(finish) = ev.finished {
            return Ok(Generation {
                tokens,
                faces,
                finish,
            });
        }
    }
}
