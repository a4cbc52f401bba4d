//! Reading ahead: a source read on a thread of its own, so that decoding or rendering
//! the next frames overlaps the work on the current one. Frame buffers circulate
//! between the two threads (swapped, never copied or reallocated after the start).

use crate::{CaptureError, FrameMeta, FrameSource};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

type Filled = (Result<Option<FrameMeta>, CaptureError>, Vec<u8>);

/// A [`FrameSource`] read up to `depth` frames ahead on its own thread.
#[derive(Debug)]
pub struct ReadAhead {
    size: (usize, usize),
    total: Option<usize>,
    filled: Receiver<Filled>,
    empty: SyncSender<Vec<u8>>,
    /// The source said it has no more frames (or failed for good).
    ended: bool,
}

impl ReadAhead {
    /// Starts reading `source` on a new thread, at most `depth` (at least 1) frames
    /// ahead of the caller.
    pub fn new(mut source: Box<dyn FrameSource>, depth: usize) -> Self {
        let depth = depth.max(1);
        let size = source.frame_size();
        let total = source.total_frames();
        let (filled_tx, filled) = sync_channel::<Filled>(depth);
        let (empty, empty_rx) = sync_channel::<Vec<u8>>(depth + 1);
        for _ in 0..depth {
            // Cannot fail: the channel has room for every buffer and its receiver lives.
            let _ = empty.send(vec![0u8; 3 * size.0 * size.1]);
        }
        std::thread::spawn(move || {
            // Ends when the consumer is gone (a channel closes) or the source is done.
            while let Ok(mut buf) = empty_rx.recv() {
                let result = source.next_frame(&mut buf);
                let last = match &result {
                    Ok(meta) => meta.is_none(),
                    Err(e) => !e.is_transient(),
                };
                if filled_tx.send((result, buf)).is_err() || last {
                    return;
                }
            }
        });
        Self {
            size,
            total,
            filled,
            empty,
            ended: false,
        }
    }

    /// `(width, height)` of every frame.
    pub fn frame_size(&self) -> (usize, usize) {
        self.size
    }

    /// The source's frame count, if it knows it.
    pub fn total_frames(&self) -> Option<usize> {
        self.total
    }

    /// The next frame, swapped into `buf` (which must hold `3·w·h` bytes: its old
    /// buffer goes back to the reader); what the source said, in order: a transient
    /// error is followed by more frames, a lasting one or the end by `Ok(None)`.
    pub fn next_into(&mut self, buf: &mut Vec<u8>) -> Result<Option<FrameMeta>, CaptureError> {
        let expected = 3 * self.size.0 * self.size.1;
        if buf.len() != expected {
            return Err(CaptureError::BadDestination {
                expected,
                got: buf.len(),
            });
        }
        if self.ended {
            return Ok(None);
        }
        let Ok((result, mut frame)) = self.filled.recv() else {
            // The reader stopped without saying why: only a panic in the source does.
            self.ended = true;
            return Err(CaptureError::ReaderStopped);
        };
        match &result {
            Ok(Some(_)) => {
                std::mem::swap(buf, &mut frame);
            }
            Ok(None) => self.ended = true,
            Err(e) => self.ended = !e.is_transient(),
        }
        // The reader may be gone already (the end); the buffer is then dropped.
        let _ = self.empty.send(frame);
        result
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Frames `0..n` (every byte the frame number), a transient error before frame
    /// `flaky`, and a lasting one at `fail` if given.
    #[derive(Debug)]
    struct Counting {
        next: u64,
        n: u64,
        flaky: u64,
        fail: Option<u64>,
        flaked: bool,
    }

    impl FrameSource for Counting {
        fn frame_size(&self) -> (usize, usize) {
            (4, 2)
        }
        fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
            if self.next == self.flaky && !self.flaked {
                self.flaked = true;
                return Err(CaptureError::CameraUnavailable {
                    device: "fake".into(),
                    reason: "unplugged".into(),
                    waited: std::time::Duration::ZERO,
                });
            }
            if Some(self.next) == self.fail {
                return Err(CaptureError::Empty("fake".into()));
            }
            if self.next == self.n {
                return Ok(None);
            }
            dst.fill(self.next as u8);
            self.next += 1;
            Ok(Some(FrameMeta {
                seq: self.next - 1,
                timestamp_s: (self.next - 1) as f64 * 0.1,
            }))
        }
    }

    fn source(n: u64, flaky: u64, fail: Option<u64>) -> Box<dyn FrameSource> {
        Box::new(Counting {
            next: 0,
            n,
            flaky,
            fail,
            flaked: false,
        })
    }

    #[test]
    fn every_frame_arrives_in_order_and_the_end_is_said_once_and_kept() {
        let mut r = ReadAhead::new(source(20, 7, None), 2);
        let mut buf = vec![0u8; 24];
        let mut seen = Vec::new();
        let mut transient = 0;
        loop {
            match r.next_into(&mut buf) {
                Ok(Some(meta)) => {
                    assert!(
                        buf.iter().all(|&b| b == meta.seq as u8),
                        "frame {}",
                        meta.seq
                    );
                    seen.push(meta.seq);
                }
                Ok(None) => break,
                Err(e) => {
                    assert!(e.is_transient());
                    transient += 1;
                }
            }
        }
        assert_eq!(seen, (0..20).collect::<Vec<_>>());
        assert_eq!(transient, 1);
        assert!(r.next_into(&mut buf).unwrap().is_none());
    }

    #[test]
    fn a_lasting_error_ends_the_stream_and_a_bad_buffer_is_refused() {
        let mut r = ReadAhead::new(source(20, 99, Some(3)), 3);
        let mut small = vec![0u8; 5];
        assert!(matches!(
            r.next_into(&mut small),
            Err(CaptureError::BadDestination {
                expected: 24,
                got: 5
            })
        ));
        let mut buf = vec![0u8; 24];
        for k in 0..3 {
            assert_eq!(r.next_into(&mut buf).unwrap().unwrap().seq, k);
        }
        assert!(matches!(r.next_into(&mut buf), Err(CaptureError::Empty(_))));
        assert!(r.next_into(&mut buf).unwrap().is_none());
    }
}
