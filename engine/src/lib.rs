//! Model execution engine (placeholder until the engine issue lands).
