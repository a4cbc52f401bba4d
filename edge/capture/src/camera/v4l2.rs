//! The real camera: a V4L2 capture node through the `v4l` crate, mmap streaming with
//! four driver buffers. YUYV is asked for first, MJPG next; the size and rate are the
//! driver's nearest to the request. A read that fails or waits longer than the time-out
//! is a lost stream (the source restarts it with back-off).

use super::{CameraDevice, CameraFormat, CameraSpec, DeviceError, StreamFormat};
use std::time::Duration;
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::video::capture::Parameters;
use v4l::{Device, Format, FourCC};

/// A V4L2 device node; started by [`CameraDevice::start`].
pub struct V4l2Device {
    /// How long a read waits for a frame before the stream counts as lost.
    pub timeout: Duration,
    stream: Option<Stream<'static>>,
    device: Option<Device>,
}

impl Default for V4l2Device {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(2),
            stream: None,
            device: None,
        }
    }
}

impl std::fmt::Debug for V4l2Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Device")
            .field("timeout", &self.timeout)
            .field("streaming", &self.stream.is_some())
            .finish()
    }
}

fn open_err(what: &str, e: std::io::Error) -> DeviceError {
    DeviceError::Open(format!("{what}: {e}"))
}

/// Asks for each pixel format in turn; the first the driver keeps wins.
fn negotiate(device: &Device, spec: &CameraSpec) -> Result<(Format, CameraFormat), DeviceError> {
    let mut offered = Vec::new();
    for (code, format) in [(b"YUYV", CameraFormat::Yuyv), (b"MJPG", CameraFormat::Mjpg)] {
        let want = Format::new(spec.width, spec.height, FourCC::new(code));
        let got = device
            .set_format(&want)
            .map_err(|e| open_err("VIDIOC_S_FMT", e))?;
        if got.fourcc == want.fourcc {
            return Ok((got, format));
        }
        offered.push(got.fourcc.to_string());
    }
    Err(DeviceError::Unsupported(format!(
        "the driver answered {}",
        offered.join(", ")
    )))
}

impl CameraDevice for V4l2Device {
    fn start(&mut self, spec: &CameraSpec) -> Result<StreamFormat, DeviceError> {
        self.stop();
        let device = Device::with_path(&spec.path).map_err(|e| open_err("open", e))?;
        let caps = device
            .query_caps()
            .map_err(|e| open_err("VIDIOC_QUERYCAP", e))?;
        let flags = caps.capabilities;
        if !flags.contains(v4l::capability::Flags::VIDEO_CAPTURE)
            || !flags.contains(v4l::capability::Flags::STREAMING)
        {
            return Err(DeviceError::Unsupported(format!(
                "{} ({}) is not a streaming capture device",
                spec.path.display(),
                caps.card
            )));
        }
        let (format, kind) = negotiate(&device, spec)?;
        let fps = match device.set_params(&Parameters::with_fps(spec.fps)) {
            Ok(p) if p.interval.numerator > 0 => {
                f64::from(p.interval.denominator) / f64::from(p.interval.numerator)
            }
            // Some drivers have no rate control: they stream at their own pace.
            _ => f64::from(spec.fps),
        };
        let mut stream = Stream::with_buffers(&device, Type::VideoCapture, 4)
            .map_err(|e| open_err("VIDIOC_REQBUFS", e))?;
        stream.set_timeout(self.timeout);
        self.stream = Some(stream);
        self.device = Some(device);
        Ok(StreamFormat {
            width: format.width as usize,
            height: format.height as usize,
            stride: match kind {
                CameraFormat::Yuyv => (format.stride as usize).max(2 * format.width as usize),
                CameraFormat::Mjpg => 0,
            },
            format: kind,
            fps,
        })
    }

    fn read(&mut self, consume: &mut dyn FnMut(&[u8], Option<f64>)) -> Result<(), DeviceError> {
        let stream = self
            .stream
            .as_mut()
            .ok_or_else(|| DeviceError::Lost("not started".into()))?;
        let (buffer, meta) = stream
            .next()
            .map_err(|e| DeviceError::Lost(format!("VIDIOC_DQBUF: {e}")))?;
        let used = (meta.bytesused as usize).min(buffer.len());
        let t = meta.timestamp;
        let stamp = (t.sec != 0 || t.usec != 0).then_some(t.sec as f64 + t.usec as f64 * 1e-6);
        consume(&buffer[..used], stamp);
        Ok(())
    }

    fn stop(&mut self) {
        // The stream (its buffers and STREAMOFF) goes before the node.
        self.stream = None;
        self.device = None;
    }
}
