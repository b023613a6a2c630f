//! Why a backend operation failed: the device, not the input (sizes are the engine's to get
//! right, see [`Backend`](super::Backend)).

/// A failure of the device a backend runs on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum BackendError {
    /// The device stopped answering (driver reset, GPU fault); nothing on it can be used again.
    #[error("device lost: {0}")]
    DeviceLost(String),
    /// An allocation of `bytes` did not fit in the device's memory.
    #[error("out of device memory allocating {bytes} bytes")]
    OutOfMemory {
        /// The size asked for.
        bytes: u64,
    },
    /// The backend cannot run on this machine (no loader, no usable device).
    #[error("backend unavailable: {0}")]
    Unavailable(String),
    /// Any other error the device's API reported.
    #[error("device error: {0}")]
    Device(String),
}

impl BackendError {
    /// True where retrying on a fresh backend (or another replica) may succeed.
    pub fn is_transient(&self) -> bool {
        matches!(self, Self::DeviceLost(_) | Self::OutOfMemory { .. })
    }
}

/// The result of a backend operation.
pub type BackendResult<T> = Result<T, BackendError>;
