//! Mesh core (placeholder until the mesh issue lands).
