//! The in-process twin of the shared-memory transport: the same semantics (newest or
//! oldest-first reads, the oldest message overwritten when the ring is full, malformed
//! headers rejected and counted) over buffers allocated once, for single-process runs
//! and tests.

use crate::messages::Header;
use crate::transport::{
    IpcError, MessagePublisher, MessageSubscriber, SlicePublisher, SliceSubscriber,
};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

#[derive(Debug)]
struct Ring<H, E> {
    buffers: Vec<Vec<E>>,
    headers: Vec<H>,
    lens: Vec<usize>,
    /// Messages ever published; the next one goes into slot `written % slots`.
    written: u64,
    /// Messages consumed or overwritten.
    read: u64,
    rejected: u64,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the lock leaves plain data behind: still consistent.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A connected publisher/subscriber pair for messages of at most `max_len` elements,
/// holding the newest `slots` of them (at least 2).
pub fn slice_channel<H: Header, E: Copy + Default>(
    max_len: usize,
    slots: usize,
) -> (LocalPublisher<H, E>, LocalSubscriber<H, E>) {
    let n = slots.max(2);
    let shared = Arc::new(Mutex::new(Ring {
        buffers: (0..n).map(|_| vec![E::default(); max_len]).collect(),
        headers: vec![H::default(); n],
        lens: vec![0; n],
        written: 0,
        read: 0,
        rejected: 0,
    }));
    (
        LocalPublisher {
            shared: Arc::clone(&shared),
            max_len,
        },
        LocalSubscriber { shared },
    )
}

/// A frame channel (`u8` pixels): see [`slice_channel`].
pub fn channel(
    max_len: usize,
    slots: usize,
) -> (
    LocalPublisher<crate::FrameHeader, u8>,
    LocalSubscriber<crate::FrameHeader, u8>,
) {
    slice_channel(max_len, slots)
}

/// Publishing end of [`slice_channel`].
#[derive(Debug, Clone)]
pub struct LocalPublisher<H, E> {
    shared: Arc<Mutex<Ring<H, E>>>,
    max_len: usize,
}

/// Receiving end of [`slice_channel`].
#[derive(Debug)]
pub struct LocalSubscriber<H, E> {
    shared: Arc<Mutex<Ring<H, E>>>,
}

impl<H: Header, E: Copy> LocalPublisher<H, E> {
    /// Publishes `len` elements under `header` without checking that they agree (for
    /// tests of the consumers' checks).
    pub fn publish_unchecked(
        &mut self,
        header: H,
        len: usize,
        fill: &mut dyn FnMut(&mut [E]),
    ) -> Result<(), IpcError> {
        self.send(len, false, &mut |payload| {
            fill(payload);
            Some(header)
        })
        .map(|_| ())
    }

    fn send(
        &mut self,
        len: usize,
        check: bool,
        fill: &mut dyn FnMut(&mut [E]) -> Option<H>,
    ) -> Result<bool, IpcError> {
        IpcError::check_len(len, self.max_len)?;
        let mut r = lock(&self.shared);
        let slots = r.buffers.len() as u64;
        let slot = (r.written % slots) as usize;
        // The slot may hold the oldest unread message: `fill` overwrites it either way.
        let Some(header) = fill(&mut r.buffers[slot][..len]) else {
            if r.written - r.read == slots {
                r.read += 1;
            }
            return Ok(false);
        };
        if check && header.payload_len() != len {
            return Err(IpcError::HeaderMismatch {
                expected: header.payload_len(),
                got: len,
            });
        }
        r.headers[slot] = header;
        r.lens[slot] = len;
        r.written += 1;
        if r.written - r.read > slots {
            r.read = r.written - slots;
        }
        Ok(true)
    }
}

impl<H: Header, E: Copy> SlicePublisher<H, E> for LocalPublisher<H, E> {
    fn publish_with(
        &mut self,
        len: usize,
        fill: &mut dyn FnMut(&mut [E]) -> Option<H>,
    ) -> Result<bool, IpcError> {
        self.send(len, true, fill)
    }
}

impl<H: Header, E> LocalSubscriber<H, E> {
    /// Reads message `index` (a count of published messages) if its header holds.
    fn read_at(r: &mut Ring<H, E>, index: u64, read: &mut dyn FnMut(&H, &[E])) -> bool {
        let slot = (index % r.buffers.len() as u64) as usize;
        let (h, len) = (r.headers[slot], r.lens[slot]);
        if h.validate(len).is_err() {
            r.rejected += 1;
            return false;
        }
        read(&h, &r.buffers[slot][..len]);
        true
    }
}

impl<H: Header, E> SliceSubscriber<H, E> for LocalSubscriber<H, E> {
    fn newest(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<Option<usize>, IpcError> {
        let mut r = lock(&self.shared);
        let mut skipped = 0;
        while r.read < r.written {
            let newest = r.written - 1;
            skipped += (newest - r.read) as usize;
            r.read = r.written;
            if Self::read_at(&mut r, newest, read) {
                return Ok(Some(skipped));
            }
        }
        Ok(None)
    }

    fn next(&mut self, read: &mut dyn FnMut(&H, &[E])) -> Result<bool, IpcError> {
        let mut r = lock(&self.shared);
        while r.read < r.written {
            let index = r.read;
            r.read += 1;
            if Self::read_at(&mut r, index, read) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    fn rejected(&self) -> u64 {
        lock(&self.shared).rejected
    }
}

/// A bounded in-process queue of fixed-size messages: the oldest is dropped when full.
pub fn message_channel<T: Copy>(capacity: usize) -> (LocalSender<T>, LocalReceiver<T>) {
    let shared = Arc::new(Mutex::new(VecDeque::with_capacity(capacity.max(1))));
    (
        LocalSender {
            shared: Arc::clone(&shared),
            capacity: capacity.max(1),
        },
        LocalReceiver { shared },
    )
}

/// Sending end of [`message_channel`].
#[derive(Debug, Clone)]
pub struct LocalSender<T> {
    shared: Arc<Mutex<VecDeque<T>>>,
    capacity: usize,
}

/// Receiving end of [`message_channel`].
#[derive(Debug)]
pub struct LocalReceiver<T> {
    shared: Arc<Mutex<VecDeque<T>>>,
}

impl<T: Copy> MessagePublisher<T> for LocalSender<T> {
    fn send(&mut self, message: &T) -> Result<(), IpcError> {
        let mut q = lock(&self.shared);
        if q.len() == self.capacity {
            q.pop_front();
        }
        q.push_back(*message);
        Ok(())
    }
}

impl<T: Copy> MessageSubscriber<T> for LocalReceiver<T> {
    fn drain(&mut self, read: &mut dyn FnMut(&T)) -> Result<usize, IpcError> {
        let mut q = lock(&self.shared);
        let n = q.len();
        q.drain(..).for_each(|m| read(&m));
        Ok(n)
    }
}
