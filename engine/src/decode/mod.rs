//! Decoding the addition model: the [`grammar`] mask and its coordinate [`constraint`],
//! [`sampling`], the step-level [`batch`] for continuous batching, the one loop that drives it
//! ([`queue`]), and the blocking [`generate`] of one request on top.

pub mod batch;
pub mod constraint;
pub mod generate;
pub mod grammar;
pub mod queue;
pub mod sampling;
