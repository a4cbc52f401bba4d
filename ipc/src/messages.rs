//! Wire types: `#[repr(C)]`, `ZeroCopySend`, fixed size, with explicit type names so
//! every process agrees on them whichever crate path defines them.
//!
//! A sample's header is checked against its payload before anything reads the payload
//! ([`Header::validate`]): a publisher that sends garbage of the right type (a rogue or
//! a buggy process) has its samples rejected and counted, never trusted.

use crate::error::IpcError;
use iceoryx2::prelude::ZeroCopySend;

/// Largest accepted image side, pixels.
pub const MAX_SIDE: u32 = 8192;
/// Largest accepted feature dimension per cell.
pub const MAX_FEATURE_DIM: u32 = 4096;

/// A header that describes a slice payload.
pub trait Header: Copy + Default + std::fmt::Debug + ZeroCopySend + 'static {
    /// Elements of payload the header describes.
    fn payload_len(&self) -> usize;
    /// Whether the header is self-consistent and describes exactly `payload_len`
    /// elements.
    fn validate(&self, payload_len: usize) -> Result<(), IpcError>;
}

fn reject(why: String) -> Result<(), IpcError> {
    Err(IpcError::Rejected(why))
}

fn check_size(width: u32, height: u32, min: u32) -> Result<(), IpcError> {
    if width < min || height < min || width > MAX_SIDE || height > MAX_SIDE {
        return reject(format!(
            "image size {width}×{height} outside {min}..={MAX_SIDE}"
        ));
    }
    Ok(())
}

fn check_len(expected: usize, got: usize) -> Result<(), IpcError> {
    if expected != got {
        return Err(IpcError::HeaderMismatch { expected, got });
    }
    Ok(())
}

/// Pixel layouts a frame can carry.
pub mod pixel_format {
    /// 8-bit RGB, interleaved.
    pub const RGB8: u32 = 1;
    /// 8-bit grey.
    pub const GRAY8: u32 = 2;

    /// Bytes per pixel of `format`, `None` when unknown.
    pub fn bytes_per_pixel(format: u32) -> Option<u32> {
        match format {
            RGB8 => Some(3),
            GRAY8 => Some(1),
            _ => None,
        }
    }
}

/// The header of a frame; the pixels follow as the sample's `[u8]` payload.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rvipe::FrameHeader.v2")]
pub struct FrameHeader {
    /// Frame number from the source, increasing.
    pub seq: u64,
    /// When the frame was captured, nanoseconds on the host's monotonic clock
    /// ([`crate::clock::monotonic_ns`]).
    pub capture_time_ns: u64,
    /// The source's own time stamp (file name, sequence, simulator), seconds.
    pub timestamp_s: f64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// One of [`pixel_format`].
    pub pixel_format: u32,
    /// Bytes per row.
    pub stride: u32,
}

impl Header for FrameHeader {
    fn payload_len(&self) -> usize {
        self.stride as usize * self.height as usize
    }

    fn validate(&self, payload_len: usize) -> Result<(), IpcError> {
        check_size(self.width, self.height, 1)?;
        let Some(bpp) = pixel_format::bytes_per_pixel(self.pixel_format) else {
            return reject(format!("unknown pixel format {}", self.pixel_format));
        };
        if self.stride < self.width * bpp {
            return reject(format!(
                "stride {} below {} bytes per row",
                self.stride,
                self.width * bpp
            ));
        }
        check_len(self.payload_len(), payload_len)
    }
}

/// Whether a [`FeaturesHeader`] carries dense features.
pub mod feature_status {
    /// Features present (`dim` per cell).
    pub const OK: u32 = 0;
    /// No feature model configured.
    pub const NONE: u32 = 1;
    /// The model failed on this frame (counted by the inference stage).
    pub const FAILED: u32 = 2;
}

/// What made a [`FeaturesHeader`]'s features (maps keep it: text queries need
/// language-aligned features).
pub mod feature_source {
    /// No features.
    pub const NONE: u32 = 0;
    /// The built-in descriptor (not language-aligned).
    pub const DESCRIPTOR: u32 = 1;
    /// SIMULATED oracle embeddings.
    pub const ORACLE: u32 = 2;
    /// A dense model named by the inference stage's manifest.
    pub const MODEL: u32 = 3;
}

/// What the inference stage derived from one frame: the tracking image at the working
/// size and, per 8×8 cell, the mean colour and the dense features. The payload is
/// `[f32]`: intensity (`width·height`, in `[0, 1]`), colours (`3·cells`, 0–255), then
/// features (`dim·cells`, pixel-major); `cells = (width/8)·(height/8)`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rvipe::FeaturesHeader.v2")]
pub struct FeaturesHeader {
    /// The frame's sequence number.
    pub seq: u64,
    /// The frame's capture time, nanoseconds (monotonic).
    pub capture_time_ns: u64,
    /// The source's time stamp, seconds.
    pub timestamp_s: f64,
    /// Working width, pixels.
    pub width: u32,
    /// Working height, pixels.
    pub height: u32,
    /// Feature values per cell (0 without features).
    pub dim: u32,
    /// One of [`feature_status`].
    pub status: u32,
    /// Time the inference stage spent on the frame, milliseconds.
    pub infer_ms: f32,
    /// What made the features: one of [`feature_source`].
    pub source: u32,
    /// An intrinsics model's estimate for the stream `[fx, fy, cx, cy]` (pixels of the
    /// working size), from the first frame the stage saw; all zero without one.
    pub intrinsics: [f32; 4],
}

impl FeaturesHeader {
    /// Grid cells.
    pub fn cells(&self) -> usize {
        (self.width as usize / 8) * (self.height as usize / 8)
    }

    fn split(&self) -> [usize; 3] {
        let n = self.width as usize * self.height as usize;
        let c = self.cells();
        [n, n + 3 * c, n + 3 * c + self.dim as usize * c]
    }

    /// The intensity image inside `payload`.
    pub fn intensity<'a>(&self, payload: &'a [f32]) -> &'a [f32] {
        &payload[..self.split()[0]]
    }

    /// The cell colours (`3·cells`) inside `payload`.
    pub fn colours<'a>(&self, payload: &'a [f32]) -> &'a [f32] {
        let [a, b, _] = self.split();
        &payload[a..b]
    }

    /// The features (`dim·cells`) inside `payload`.
    pub fn features<'a>(&self, payload: &'a [f32]) -> &'a [f32] {
        let [_, b, c] = self.split();
        &payload[b..c]
    }

    /// The three parts of a mutable payload: intensity, colours, features.
    pub fn parts_mut<'a>(
        &self,
        payload: &'a mut [f32],
    ) -> (&'a mut [f32], &'a mut [f32], &'a mut [f32]) {
        let [a, b, _] = self.split();
        let (intensity, rest) = payload.split_at_mut(a);
        let (colours, features) = rest.split_at_mut(b - a);
        (intensity, colours, features)
    }
}

impl Header for FeaturesHeader {
    fn payload_len(&self) -> usize {
        self.split()[2]
    }

    fn validate(&self, payload_len: usize) -> Result<(), IpcError> {
        check_size(self.width, self.height, 8)?;
        if self.dim > MAX_FEATURE_DIM {
            return reject(format!(
                "feature dimension {} over {MAX_FEATURE_DIM}",
                self.dim
            ));
        }
        match self.status {
            feature_status::OK if self.dim == 0 => {
                return reject("features marked present with dimension 0".into());
            }
            feature_status::OK | feature_status::NONE | feature_status::FAILED => {}
            s => return reject(format!("unknown feature status {s}")),
        }
        if self.status != feature_status::OK && self.dim != 0 {
            return reject("features marked absent with a dimension".into());
        }
        let [fx, fy, cx, cy] = self.intrinsics;
        let camera = fx > 0.0 && fy > 0.0 && [fx, fy, cx, cy].iter().all(|v| v.is_finite());
        if self.intrinsics != [0.0; 4] && !camera {
            return reject(format!("intrinsics {:?} are no camera", self.intrinsics));
        }
        check_len(self.payload_len(), payload_len)
    }
}

/// Tracking state of a pose estimate.
pub mod tracking_state {
    /// Still initialising.
    pub const INITIALISING: u32 = 0;
    /// Tracking.
    pub const TRACKING: u32 = 1;
    /// Lost.
    pub const LOST: u32 = 2;
}

/// A pose estimate of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rvipe::PoseMessage.v2")]
pub struct PoseMessage {
    /// The frame's sequence number.
    pub seq: u64,
    /// The frame's capture time, nanoseconds (monotonic).
    pub capture_time_ns: u64,
    /// The source's time stamp, seconds.
    pub timestamp_s: f64,
    /// `world_from_camera` translation, metres (map units).
    pub translation: [f64; 3],
    /// `world_from_camera` rotation as `(qx, qy, qz, qw)`.
    pub rotation_xyzw: [f64; 4],
    /// One of [`tracking_state`].
    pub state: u32,
    /// Zero.
    pub reserved: u32,
    /// The keyframe this frame became, or −1.
    pub keyframe: i64,
}

/// Length of [`StatsMessage::stage`].
pub const STAGE_NAME_LEN: usize = 16;

/// One stage's counters and latencies, published about once a second.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("rvipe::StatsMessage.v1")]
pub struct StatsMessage {
    /// Stage name, UTF-8, zero-padded.
    pub stage: [u8; STAGE_NAME_LEN],
    /// Process id.
    pub pid: u32,
    /// Messages waiting in the stage's input queue when last looked at.
    pub queue_depth: u32,
    /// When this was published, monotonic nanoseconds.
    pub time_ns: u64,
    /// Seconds since the stage started.
    pub uptime_s: f64,
    /// Inputs fully processed.
    pub processed: u64,
    /// Inputs skipped because they were older than the stage's budget.
    pub skipped_stale: u64,
    /// Inputs lost before the stage saw them (overwritten in a full queue, newest-wins).
    pub dropped: u64,
    /// Inputs rejected as malformed.
    pub rejected: u64,
    /// Inputs that failed inside the stage (counted, the stage went on).
    pub errors: u64,
    /// Keyframes (backend only).
    pub keyframes: u64,
    /// Processed inputs per second over the last period.
    pub fps: f32,
    /// Work per input, milliseconds, over the last period: median.
    pub work_p50_ms: f32,
    /// Work per input: 99th percentile.
    pub work_p99_ms: f32,
    /// Input age (now − capture time) when the work finished: median, milliseconds.
    pub age_p50_ms: f32,
    /// Input age: 99th percentile.
    pub age_p99_ms: f32,
    /// Frames waiting for the backend's mapping thread (queued or being committed) when
    /// last looked at; 0 for the other stages and an inline backend.
    pub mapping_queue_depth: u32,
}

impl StatsMessage {
    /// A message for `stage` (cut at [`STAGE_NAME_LEN`] bytes).
    pub fn named(stage: &str) -> Self {
        let mut name = [0u8; STAGE_NAME_LEN];
        let n = stage.len().min(STAGE_NAME_LEN);
        name[..n].copy_from_slice(&stage.as_bytes()[..n]);
        Self {
            stage: name,
            ..Self::default()
        }
    }

    /// The stage name ("?" when not UTF-8).
    pub fn stage_name(&self) -> &str {
        let n = self
            .stage
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(STAGE_NAME_LEN);
        std::str::from_utf8(&self.stage[..n]).unwrap_or("?")
    }
}
