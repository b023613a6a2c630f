//! Sketch pipeline (placeholder until the sketch issue lands).
