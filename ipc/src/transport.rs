//! Transports behind one interface, with two implementations: iceoryx2 shared memory
//! between processes ([`crate::shm`]) and an in-process twin ([`crate::local`]).
//!
//! Slice messages (frames, features) are a [`Header`] plus a slice payload. Producers
//! write straight into the transport's buffer (`fill` receives the loaned memory);
//! consumers read in place, either the newest message (frames: a slow consumer skips
//! frames instead of queueing them) or the oldest one still held (features: a small
//! ordered queue whose oldest entry is overwritten when it is full). A message whose
//! header does not describe its payload is dropped and counted ([`SliceSubscriber::rejected`]).

pub use crate::error::IpcError;
use crate::messages::{FeaturesHeader, FrameHeader, Header};

/// Publishes header + slice messages.
pub trait SlicePublisher<H: Header, E> {
    /// Loans `len` elements and lets `fill` write them and return their header (`None`:
    /// nothing to send, the loan is given back); publishes the message when the header
    /// describes `len` elements (else `HeaderMismatch`, nothing sent). Returns whether
    /// a message was sent.
    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [E]) -> Option<H>,
    ) -> Result<bool, IpcError>;

    /// Loans `header.payload_len()` elements, lets `fill` write them and publishes the
    /// message.
    fn publish(&mut self, header: H, fill: &mut dyn FnMut(&mut [E])) -> Result<(), IpcError> {
        self.publish_with(header.payload_len(), &mut |payload| {
            fill(payload);
            Some(header)
        })
        .map(|_| ())
    }
}

/// Receives header + slice messages.
pub trait SliceSubscriber<H, E> {
    /// Calls `read` with the newest valid message that arrived since the last call,
    /// skipping older ones; returns how many were skipped, or `None` when none arrived.
    fn newest(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<Option<usize>, IpcError>;

    /// Calls `read` with the oldest valid message still held; `false` when none is.
    fn next(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<bool, IpcError>;

    /// Messages dropped because their header did not describe their payload.
    fn rejected(&self) -> u64;
}

/// Publishes frames.
pub trait FramePublisher: SlicePublisher<FrameHeader, u8> {}
impl<T: SlicePublisher<FrameHeader, u8> + ?Sized> FramePublisher for T {}

/// Receives frames.
pub trait FrameSubscriber: SliceSubscriber<FrameHeader, u8> {}
impl<T: SliceSubscriber<FrameHeader, u8> + ?Sized> FrameSubscriber for T {}

/// Publishes features.
pub trait FeaturesPublisher: SlicePublisher<FeaturesHeader, f32> {}
impl<T: SlicePublisher<FeaturesHeader, f32> + ?Sized> FeaturesPublisher for T {}

/// Receives features.
pub trait FeaturesSubscriber: SliceSubscriber<FeaturesHeader, f32> {}
impl<T: SliceSubscriber<FeaturesHeader, f32> + ?Sized> FeaturesSubscriber for T {}

/// Publishes fixed-size messages (poses, stats).
pub trait MessagePublisher<T> {
    /// Sends a copy of `message`.
    fn send(&mut self, message: &T) -> Result<(), IpcError>;
}

/// Receives fixed-size messages in order.
pub trait MessageSubscriber<T> {
    /// Calls `read` with every message that arrived since the last call, oldest first;
    /// returns how many.
    fn drain(&mut self, read: &mut dyn FnMut(&T)) -> Result<usize, IpcError>;
}
