//! Wire types: `#[repr(C)]`, `ZeroCopySend`, fixed size, with explicit type names so
//! every process agrees on them whichever crate path defines them.

use iceoryx2::prelude::ZeroCopySend;

/// Pixel layouts a frame can carry.
pub mod pixel_format {
    /// 8-bit RGB, interleaved.
    pub const RGB8: u32 = 1;
    /// 8-bit grey.
    pub const GRAY8: u32 = 2;
}

/// The header of a frame; the pixels follow as the sample's `[u8]` payload.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("rvipe::FrameHeader")]
pub struct FrameHeader {
    /// Frame number from the source, increasing.
    pub seq: u64,
    /// When the frame was captured, nanoseconds on the capture host's monotonic clock.
    pub capture_time_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// One of [`pixel_format`].
    pub pixel_format: u32,
    /// Bytes per row.
    pub stride: u32,
}

impl FrameHeader {
    /// Bytes of pixel payload the header describes.
    pub fn payload_len(&self) -> usize {
        self.stride as usize * self.height as usize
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
#[type_name("rvipe::PoseMessage")]
pub struct PoseMessage {
    /// The frame's sequence number.
    pub seq: u64,
    /// The frame's capture time, nanoseconds.
    pub capture_time_ns: u64,
    /// `camera_from_world` translation, metres.
    pub translation: [f64; 3],
    /// `camera_from_world` rotation as `(qx, qy, qz, qw)`.
    pub rotation_xyzw: [f64; 4],
    /// One of [`tracking_state`].
    pub state: u32,
    /// The keyframe this frame became, or −1.
    pub keyframe: i64,
}
