//! Decoding the addition model: the [`grammar`] mask, [`sampling`], the step-level
//! [`batch`] for continuous batching, the one loop that drives it ([`queue`]), and the
//! blocking [`generate`] of one request on top.

pub mod batch;
pub mod generate;
pub mod grammar;
pub mod queue;
pub mod sampling;
