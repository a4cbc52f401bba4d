//! Live cameras: `v4l2:/dev/videoN[:WxH[@FPS]]`.
//!
//! A [`CameraDevice`] streams raw buffers (YUYV or MJPG); [`CameraSource`] turns them
//! into RGB frames written straight into the caller's buffer (a loaned sample) and keeps
//! going when the device goes away: every read on a lost device waits the current back-off
//! (doubling from `initial` to `max`), tries to start the device again and, until it
//! succeeds, reports [`CaptureError::CameraUnavailable`] — a transient error the capture
//! stage logs and counts, never a crash. The real device is [`V4l2Device`] (the `v4l`
//! crate, mmap streaming); [`FakeCamera`] plays a script of frames, time-outs, damaged
//! buffers and disconnects for the tests.

mod convert;
mod fake;
mod v4l2;

pub use convert::{ConvertError, mjpg_to_rgb, rgb_to_yuyv, yuyv_to_rgb};
pub use fake::{FakeCamera, FakeStep};
pub use v4l2::V4l2Device;

use crate::{CaptureError, FrameMeta, FrameSource};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Which camera, at which size and rate.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// The device node, e.g. `/dev/video0`.
    pub path: PathBuf,
    /// Requested width (the device may pick the nearest it has).
    pub width: u32,
    /// Requested height.
    pub height: u32,
    /// Requested frames per second.
    pub fps: u32,
}

impl CameraSpec {
    /// Parses `PATH[:WxH[@FPS]]` (default 640×480 at 30 FPS).
    pub fn parse(text: &str) -> Option<Self> {
        let (path, mode) = match text.split_once(':') {
            Some((p, m)) => (p, Some(m)),
            None => (text, None),
        };
        if path.is_empty() {
            return None;
        }
        let mut spec = Self {
            path: PathBuf::from(path),
            width: 640,
            height: 480,
            fps: 30,
        };
        if let Some(mode) = mode {
            let (size, fps) = match mode.split_once('@') {
                Some((s, f)) => (s, Some(f)),
                None => (mode, None),
            };
            let (w, h) = size.split_once('x')?;
            spec.width = w.parse().ok()?;
            spec.height = h.parse().ok()?;
            if let Some(fps) = fps {
                spec.fps = fps.parse().ok()?;
            }
        }
        (spec.width >= 2 && spec.height >= 1 && spec.fps >= 1).then_some(spec)
    }
}

/// The pixel formats a camera may stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFormat {
    /// YUV 4:2:2, `Y0 U Y1 V`.
    Yuyv,
    /// Motion JPEG, one JPEG per buffer.
    Mjpg,
}

/// What a started device streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamFormat {
    /// Width in pixels (even for YUYV).
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Bytes per line (YUYV; 0 for MJPG).
    pub stride: usize,
    /// Pixel format.
    pub format: CameraFormat,
    /// Frames per second the driver agreed to.
    pub fps: f64,
}

/// What a device reports when it cannot stream.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The device cannot be opened or started (absent, busy, unplugged): retried.
    #[error("cannot start: {0}")]
    Open(String),
    /// The device streams none of the formats handled here: not retried.
    #[error("offers neither YUYV nor MJPG ({0})")]
    Unsupported(String),
    /// The stream broke (a read failed, no frame in time, unplugged): restarted.
    #[error("lost: {0}")]
    Lost(String),
}

/// A camera that streams raw buffers.
pub trait CameraDevice: Send + std::fmt::Debug {
    /// Opens the device, negotiates the format nearest `spec` (YUYV first, MJPG next) and
    /// starts streaming.
    fn start(&mut self, spec: &CameraSpec) -> Result<StreamFormat, DeviceError>;
    /// Waits for the next buffer and gives its used bytes and the driver's time stamp
    /// (seconds, if it has one) to `consume`.
    fn read(&mut self, consume: &mut dyn FnMut(&[u8], Option<f64>)) -> Result<(), DeviceError>;
    /// Stops streaming and closes the device.
    fn stop(&mut self);
}

/// How long a lost camera waits between attempts to start it again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    /// The first wait.
    pub initial: Duration,
    /// The longest wait (each failed attempt doubles it up to this).
    pub max: Duration,
}

impl Default for Backoff {
    fn default() -> Self {
        Self {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(2),
        }
    }
}

/// What a camera source has been through.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraCounts {
    /// Frames written.
    pub frames: u64,
    /// Times the stream was lost.
    pub lost: u64,
    /// Times it was started again.
    pub restarts: u64,
    /// Failed attempts to start it again.
    pub failed_starts: u64,
    /// Buffers that did not convert (short, undecodable, wrong size): skipped.
    pub bad_buffers: u64,
}

/// A camera as a [`FrameSource`] of one fixed size, with reconnection.
#[derive(Debug)]
pub struct CameraSource<D: CameraDevice> {
    device: D,
    spec: CameraSpec,
    name: String,
    format: StreamFormat,
    streaming: bool,
    backoff: Backoff,
    wait: Duration,
    seq: u64,
    opened: Instant,
    first_stamp: Option<f64>,
    counts: CameraCounts,
}

impl<D: CameraDevice> CameraSource<D> {
    /// Starts `device`: a camera that cannot be started now is an error (a supervisor may
    /// start the stage again later); once it has streamed, losses are retried.
    pub fn open(mut device: D, spec: CameraSpec, backoff: Backoff) -> Result<Self, CaptureError> {
        let name = spec.path.display().to_string();
        let format = device.start(&spec).map_err(|source| CaptureError::Camera {
            device: name.clone(),
            source,
        })?;
        if format.width == 0 || format.height == 0 || format.width % 2 == 1 {
            return Err(CaptureError::Camera {
                device: name,
                source: DeviceError::Unsupported(format!(
                    "{}×{} is not a usable frame size",
                    format.width, format.height
                )),
            });
        }
        Ok(Self {
            device,
            spec,
            name,
            format,
            streaming: true,
            backoff,
            wait: backoff.initial,
            seq: 0,
            opened: Instant::now(),
            first_stamp: None,
            counts: CameraCounts::default(),
        })
    }

    /// The format the device streams.
    pub fn stream_format(&self) -> StreamFormat {
        self.format
    }

    /// What happened so far.
    pub fn counts(&self) -> CameraCounts {
        self.counts
    }

    /// The lost device's next attempt: waits, starts it; on failure doubles the wait.
    fn restart(&mut self) -> Result<(), CaptureError> {
        let wait = self.wait;
        std::thread::sleep(wait);
        match self.device.start(&self.spec) {
            Ok(f)
                if (f.width, f.height, f.format)
                    == (self.format.width, self.format.height, self.format.format) =>
            {
                self.format = f;
                self.streaming = true;
                self.wait = self.backoff.initial;
                self.counts.restarts += 1;
                Ok(())
            }
            Ok(f) => {
                self.device.stop();
                Err(CaptureError::Camera {
                    device: self.name.clone(),
                    source: DeviceError::Unsupported(format!(
                        "came back streaming {:?} {}×{}, not {:?} {}×{}",
                        f.format,
                        f.width,
                        f.height,
                        self.format.format,
                        self.format.width,
                        self.format.height
                    )),
                })
            }
            Err(e @ DeviceError::Unsupported(_)) => Err(CaptureError::Camera {
                device: self.name.clone(),
                source: e,
            }),
            Err(e) => {
                self.counts.failed_starts += 1;
                self.wait = (self.wait * 2).min(self.backoff.max);
                Err(CaptureError::CameraUnavailable {
                    device: self.name.clone(),
                    reason: e.to_string(),
                    waited: wait,
                })
            }
        }
    }
}

impl<D: CameraDevice> FrameSource for CameraSource<D> {
    fn frame_size(&self) -> (usize, usize) {
        (self.format.width, self.format.height)
    }

    fn paces_itself(&self) -> bool {
        true
    }

    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
        crate::check_dst(dst, self.format.width, self.format.height)?;
        if !self.streaming {
            self.restart()?;
        }
        let format = self.format;
        let mut converted = None;
        let mut stamp = None;
        let read = self.device.read(&mut |bytes, t| {
            stamp = t;
            converted = Some(match format.format {
                CameraFormat::Yuyv => {
                    yuyv_to_rgb(bytes, format.width, format.height, format.stride, dst)
                }
                CameraFormat::Mjpg => mjpg_to_rgb(bytes, format.width, format.height, dst),
            });
        });
        match read {
            Err(e @ DeviceError::Unsupported(_)) => {
                return Err(CaptureError::Camera {
                    device: self.name.clone(),
                    source: e,
                });
            }
            Err(e) => {
                self.device.stop();
                self.streaming = false;
                self.counts.lost += 1;
                return Err(CaptureError::CameraUnavailable {
                    device: self.name.clone(),
                    reason: e.to_string(),
                    waited: Duration::ZERO,
                });
            }
            Ok(()) => {}
        }
        // A read that handed over no buffer counts as an empty one.
        if let Err(e) = converted.unwrap_or(Err(ConvertError::NoBuffer)) {
            self.counts.bad_buffers += 1;
            return Err(CaptureError::BadBuffer {
                device: self.name.clone(),
                source: e,
            });
        }
        // The driver's clock when it has one (monotonic, survives restarts), else ours.
        let t = stamp.unwrap_or_else(|| self.opened.elapsed().as_secs_f64());
        let t0 = *self.first_stamp.get_or_insert(t);
        let meta = FrameMeta {
            seq: self.seq,
            timestamp_s: (t - t0).max(0.0),
        };
        self.seq += 1;
        self.counts.frames += 1;
        Ok(Some(meta))
    }
}

/// Opens `v4l2:PATH[:WxH[@FPS]]` on the real device.
pub fn open_v4l2(rest: &str) -> Result<CameraSource<V4l2Device>, CaptureError> {
    let spec =
        CameraSpec::parse(rest).ok_or_else(|| CaptureError::BadSpec(format!("v4l2:{rest}")))?;
    CameraSource::open(V4l2Device::default(), spec, Backoff::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_defaults() {
        let s = CameraSpec::parse("/dev/video2").unwrap();
        assert_eq!((s.width, s.height, s.fps), (640, 480, 30));
        assert_eq!(s.path, PathBuf::from("/dev/video2"));
        let s = CameraSpec::parse("/dev/video0:1280x720@15").unwrap();
        assert_eq!((s.width, s.height, s.fps), (1280, 720, 15));
        let s = CameraSpec::parse("/dev/video0:320x240").unwrap();
        assert_eq!((s.width, s.height, s.fps), (320, 240, 30));
        for bad in [
            "",
            ":640x480",
            "/dev/video0:640",
            "/dev/video0:axb",
            "/dev/video0:640x480@0",
        ] {
            assert!(CameraSpec::parse(bad).is_none(), "{bad}");
        }
    }
}
