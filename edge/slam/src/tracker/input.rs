//! What [`super::Tracker::process`] takes: a frame's pixels, its time stamp, and what
//! it is asked for only when it becomes a keyframe.

use super::prior::DepthFn;

/// Computes a keyframe's dense features: fills the buffer with `dim` values per grid
/// cell (pixel-major, `width/8 · height/8` cells) and returns `dim`, or says why not.
pub type FeatureFn<'a> = &'a mut dyn FnMut(&mut Vec<f32>) -> Result<usize, String>;

/// A frame's pixels as [`Tracker::process`](crate::tracker::Tracker::process) takes them.
pub enum Pixels<'a> {
    /// RGB, 8 bits per channel, `width·height·3` bytes.
    Rgb(&'a [u8]),
    /// What [`GrayPyramid::build`](crate::flow::GrayPyramid::build) makes of the pixels (intensity in `[0, 1]`,
    /// `width·height` values) and the mean colour per grid cell, asked for only when the
    /// frame becomes a keyframe: for a backend that receives the frame prepared by
    /// another process (the same result as the RGB).
    Intensity {
        /// Intensity per pixel, 0–1.
        intensity: &'a [f32],
        /// The frame's mean colour per 8×8 cell.
        colours: &'a mut dyn FnMut() -> Vec<[u8; 3]>,
    },
}

/// One frame for [`Tracker::process`](crate::tracker::Tracker::process): its pixels, its time stamp (seconds) and what
/// the tracker asks for only when it becomes a keyframe (dense features, a depth prior).
pub struct Frame<'a> {
    /// The pixels.
    pub pixels: Pixels<'a>,
    /// Time stamp, seconds.
    pub timestamp_s: f64,
    /// Asked for the frame's dense features if it becomes a keyframe.
    pub features: Option<FeatureFn<'a>>,
    /// Asked for the frame's depth prediction if it becomes a keyframe.
    pub depth: Option<DepthFn<'a>>,
}

impl<'a> Frame<'a> {
    /// An RGB frame at `timestamp_s` seconds.
    pub fn rgb(rgb: &'a [u8], timestamp_s: f64) -> Self {
        Self::of(Pixels::Rgb(rgb), timestamp_s)
    }

    /// A frame of `pixels` at `timestamp_s` seconds.
    pub fn of(pixels: Pixels<'a>, timestamp_s: f64) -> Self {
        Self {
            pixels,
            timestamp_s,
            features: None,
            depth: None,
        }
    }

    /// `features` is asked for the frame's dense features if it becomes a keyframe.
    pub fn features(mut self, features: Option<FeatureFn<'a>>) -> Self {
        self.features = features;
        self
    }

    /// `depth` is asked for the frame's depth prediction if it becomes a keyframe
    /// (see [`DepthPriorKind`](crate::tracker::DepthPriorKind)).
    pub fn depth(mut self, depth: Option<DepthFn<'a>>) -> Self {
        self.depth = depth;
        self
    }
}

/// Side of a flow grid cell in input pixels: grid intrinsics scaled by this are the
/// input frames'.
pub const GRID_CELL_PX: f64 = 8.0;
