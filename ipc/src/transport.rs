//! Frame transport behind one interface, with two implementations: iceoryx2 shared
//! memory between processes ([`crate::shm`]) and an in-process twin ([`crate::local`]).
//!
//! Producers write pixels straight into the transport's buffer (`fill` receives the
//! loaned memory); consumers read the newest frame in place. Frames are latest-wins:
//! a slow consumer skips frames instead of queueing them.

use crate::messages::FrameHeader;

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A frame larger than the transport was set up for.
    #[error("frame of {len} bytes exceeds the transport's {max} bytes")]
    TooLarge {
        /// Bytes asked for.
        len: usize,
        /// Bytes available.
        max: usize,
    },
    /// The header's size does not match the payload length.
    #[error("header describes {expected} bytes, payload has {got}")]
    HeaderMismatch {
        /// From the header.
        expected: usize,
        /// Payload length.
        got: usize,
    },
    /// The shared-memory layer failed (service creation, loan, send, receive).
    #[error("shared memory: {0}")]
    Shm(String),
}

impl IpcError {
    /// `Err(TooLarge)` when a `len`-byte frame does not fit `max` bytes.
    pub fn check_len(len: usize, max: usize) -> Result<(), IpcError> {
        if len > max {
            Err(IpcError::TooLarge { len, max })
        } else {
            Ok(())
        }
    }
}

/// Publishes frames.
pub trait FramePublisher {
    /// Loans `header.payload_len()` bytes, lets `fill` write the pixels into them and
    /// publishes the frame.
    fn publish(
        &mut self,
        header: FrameHeader,
        fill: &mut dyn FnMut(&mut [u8]),
    ) -> Result<(), IpcError>;
}

/// Receives frames, newest first.
pub trait FrameSubscriber {
    /// Calls `read` with the newest frame that arrived since the last call, skipping
    /// older ones; returns how many frames were skipped, or `None` when none arrived.
    fn newest(
        &mut self,
        read: &mut dyn FnMut(&FrameHeader, &[u8]),
    ) -> Result<Option<usize>, IpcError>;
}
