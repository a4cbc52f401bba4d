//! Why a transport operation or a message failed.

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A message larger than the transport was set up for.
    #[error("message of {len} elements exceeds the transport's {max}")]
    TooLarge {
        /// Elements asked for.
        len: usize,
        /// Elements available.
        max: usize,
    },
    /// The header's size does not match the payload length.
    #[error("header describes {expected} elements, payload has {got}")]
    HeaderMismatch {
        /// From the header.
        expected: usize,
        /// Payload length.
        got: usize,
    },
    /// A header that is not self-consistent.
    #[error("malformed message: {0}")]
    Rejected(String),
    /// The shared-memory layer failed (service creation, loan, send, receive).
    #[error("shared memory: {0}")]
    Shm(String),
}

impl IpcError {
    /// `Err(TooLarge)` when a `len`-element message does not fit `max` elements.
    pub fn check_len(len: usize, max: usize) -> Result<(), IpcError> {
        if len > max {
            Err(IpcError::TooLarge { len, max })
        } else {
            Ok(())
        }
    }
}
