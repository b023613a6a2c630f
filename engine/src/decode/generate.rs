//! Blocking generation of one request through [`decode_all`], with cancellation checked
//! between steps.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::backend::Backend;
use crate::decode::batch::{AdditionRequest, SeqEvent};
use crate::decode::grammar::FinishReason;
use crate::decode::queue::decode_all;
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
    let (mut out, _) = decode_all(
        model,
        1,
        |_| request.clone(),
        1,
        cancel,
        |_, ev| on_event(ev),
    );
    let d = out.pop().unwrap_or_default();
    if let Some(e) = d.error {
        return Err(e);
    }
    match d.finish {
        Some(finish) => Ok(Generation {
            tokens: d.tokens,
            faces: d.faces,
            finish,
        }),
        None => Err(DecodeError::Cancelled),
    }
}
