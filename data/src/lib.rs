//! Procedural corpus (placeholder until the data issue lands).
