//! Arguments of the backend operations that every backend reads the same way.

/// The activation fused into [`Backend::linear`](super::Backend::linear).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    /// None.
    Identity,
    /// GELU (tanh approximation).
    Gelu,
}

/// One sequence's rows in an attention call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttnSeq {
    /// Cache slot.
    pub slot: usize,
    /// First row of this sequence in `qkv` / `out`.
    pub row0: usize,
    /// Row count.
    pub rows: usize,
    /// Cache position of the first row.
    pub pos0: usize,
    /// Positions below this are visible to every row (the bidirectional prefix); a row at
    /// position `p >= prefix` sees positions `<= p`.
    pub prefix: usize,
}
