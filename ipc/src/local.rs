//! The in-process twin of the shared-memory transport: the same latest-wins semantics
//! over buffers allocated once, for single-process runs and tests.

use crate::messages::FrameHeader;
use crate::transport::{FramePublisher, FrameSubscriber, IpcError};
use std::sync::{Arc, Mutex};

#[derive(Debug)]
struct Slots {
    buffers: Vec<Vec<u8>>,
    headers: Vec<Option<FrameHeader>>,
    /// Index of the newest unread frame.
    newest: Option<usize>,
    /// Frames published since the last read.
    unread: usize,
    next: usize,
}

/// Creates a connected publisher/subscriber pair for frames of at most `max_len` bytes,
/// with `slots` buffers (at least 2: one being read, one being written).
pub fn channel(max_len: usize, slots: usize) -> (LocalPublisher, LocalSubscriber) {
    let n = slots.max(2);
    let shared = Arc::new(Mutex::new(Slots {
        buffers: (0..n).map(|_| vec![0u8; max_len]).collect(),
        headers: vec![None; n],
        newest: None,
        unread: 0,
        next: 0,
    }));
    (
        LocalPublisher {
            shared: Arc::clone(&shared),
            max_len,
        },
        LocalSubscriber { shared },
    )
}

/// Publishing end of [`channel`].
#[derive(Debug, Clone)]
pub struct LocalPublisher {
    shared: Arc<Mutex<Slots>>,
    max_len: usize,
}

/// Receiving end of [`channel`].
#[derive(Debug)]
pub struct LocalSubscriber {
    shared: Arc<Mutex<Slots>>,
}

fn lock(m: &Mutex<Slots>) -> std::sync::MutexGuard<'_, Slots> {
    // A panic while holding the lock leaves the slots consistent (plain data).
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl FramePublisher for LocalPublisher {
    fn publish(
        &mut self,
        header: FrameHeader,
        fill: &mut dyn FnMut(&mut [u8]),
    ) -> Result<(), IpcError> {
        let len = header.payload_len();
        IpcError::check_len(len, self.max_len)?;
        let mut s = lock(&self.shared);
        let slot = s.next;
        s.next = (slot + 1) % s.buffers.len();
        fill(&mut s.buffers[slot][..len]);
        s.headers[slot] = Some(header);
        s.newest = Some(slot);
        s.unread += 1;
        Ok(())
    }
}

impl FrameSubscriber for LocalSubscriber {
    fn newest(
        &mut self,
        read: &mut dyn FnMut(&FrameHeader, &[u8]),
    ) -> Result<Option<usize>, IpcError> {
        let mut s = lock(&self.shared);
        let Some(slot) = s.newest.take() else {
            return Ok(None);
        };
        let skipped = s.unread.saturating_sub(1);
        s.unread = 0;
        if let Some(h) = s.headers[slot] {
            read(&h, &s.buffers[slot][..h.payload_len()]);
        }
        Ok(Some(skipped))
    }
}
