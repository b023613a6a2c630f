//! Decoding the addition model: the [`grammar`] mask, [`sampling`], the step-level
//! [`batch`] for continuous batching, and the blocking [`generate`] on top.

pub mod batch;
pub mod generate;
pub mod grammar;
pub mod sampling;
