//! A camera that plays a script: frames from a list of raw buffers, damaged buffers,
//! lost streams and refused restarts. No hardware, no clock: the tests drive it.

use super::{CameraDevice, CameraFormat, CameraSpec, DeviceError, StreamFormat};
use std::collections::VecDeque;

/// One step of a fake camera's script.
#[derive(Debug, Clone, PartialEq)]
pub enum FakeStep {
    /// The next of the camera's buffers (they repeat in turn).
    Frame,
    /// A buffer cut to this many bytes.
    Truncated(usize),
    /// The stream breaks (unplugged, a read error, no frame in time).
    Lose,
    /// The next this many start attempts fail as if the node were gone.
    RefuseStarts(usize),
}

/// A scripted camera; once the script has run out it streams its buffers forever.
#[derive(Debug, Clone)]
pub struct FakeCamera {
    format: StreamFormat,
    buffers: Vec<Vec<u8>>,
    script: VecDeque<FakeStep>,
    next_buffer: usize,
    refuse: usize,
    streaming: bool,
    /// Successful starts so far.
    pub starts: usize,
    /// Refused starts so far.
    pub refused: usize,
}

impl FakeCamera {
    /// A camera streaming `buffers` (raw YUYV or JPEG bytes) in `format`, following `script`.
    pub fn new(format: StreamFormat, buffers: Vec<Vec<u8>>, script: Vec<FakeStep>) -> Self {
        Self {
            format,
            buffers,
            script: script.into(),
            next_buffer: 0,
            refuse: 0,
            streaming: false,
            starts: 0,
            refused: 0,
        }
    }

    /// A YUYV camera of `width × height` at 30 FPS with tight lines.
    pub fn yuyv(width: usize, height: usize, buffers: Vec<Vec<u8>>, script: Vec<FakeStep>) -> Self {
        let format = StreamFormat {
            width,
            height,
            stride: 2 * width,
            format: CameraFormat::Yuyv,
            fps: 30.0,
        };
        Self::new(format, buffers, script)
    }
}

impl CameraDevice for FakeCamera {
    fn start(&mut self, _spec: &CameraSpec) -> Result<StreamFormat, DeviceError> {
        if let Some(FakeStep::RefuseStarts(n)) = self.script.front() {
            self.refuse += n;
            self.script.pop_front();
        }
        if self.refuse > 0 {
            self.refuse -= 1;
            self.refused += 1;
            return Err(DeviceError::Open("No such device (fake)".into()));
        }
        self.streaming = true;
        self.starts += 1;
        Ok(self.format)
    }

    fn read(&mut self, consume: &mut dyn FnMut(&[u8], Option<f64>)) -> Result<(), DeviceError> {
        if !self.streaming {
            return Err(DeviceError::Lost("not started".into()));
        }
        let step = self.script.pop_front().unwrap_or(FakeStep::Frame);
        let buffer: &[u8] = self
            .buffers
            .get(self.next_buffer % self.buffers.len().max(1))
            .map_or(&[], |b| b);
        match step {
            FakeStep::Frame => consume(buffer, None),
            FakeStep::Truncated(n) => consume(&buffer[..n.min(buffer.len())], None),
            FakeStep::Lose => {
                self.streaming = false;
                return Err(DeviceError::Lost(
                    "VIDIOC_DQBUF: No such device (fake)".into(),
                ));
            }
            FakeStep::RefuseStarts(n) => {
                // A refusal scripted mid-stream: the stream breaks and restarts fail.
                self.refuse += n;
                self.streaming = false;
                return Err(DeviceError::Lost("unplugged (fake)".into()));
            }
        }
        self.next_buffer += 1;
        Ok(())
    }

    fn stop(&mut self) {
        self.streaming = false;
    }
}
