//! The focal length the warm-up window's straight lines give (the single-image prior
//! for man-made scenes): segments on each sampled keyframe's half-resolution level,
//! pooled by [`rvipe_calib::focal_from_lines`]. Asked for only where the motion leaves
//! the focal length unobserved.

use super::keyframe_window::KeyframeWindow;
use rvipe_calib::{
    Gradients, LineFocal, LineFocalConfig, Segment, SegmentConfig, SegmentDetector,
    focal_from_lines,
};

/// Keyframes of the window whose lines are pooled, at most (spread over the window).
const LINE_KEYFRAMES: usize = 4;
/// The pyramid level the segments are found on (1: half resolution, where the
/// textures' fine detail no longer breaks edges into short pieces).
const LINE_LEVEL: usize = 1;

/// What the lines of up to [`LINE_KEYFRAMES`] of `window`'s keyframes say of the
/// focal length of its `width × height` images.
pub(super) fn window_lines(window: &KeyframeWindow, width: usize, height: usize) -> LineFocal {
    let n = window.pyramids.len();
    let take = n.min(LINE_KEYFRAMES);
    let mut detector = SegmentDetector::new(SegmentConfig::default());
    let mut found = Vec::new();
    let mut images: Vec<Vec<Segment>> = Vec::with_capacity(take);
    let scale = (1usize << LINE_LEVEL) as f64;
    for k in 0..take {
        let index = if take > 1 {
            k * (n - 1) / (take - 1)
        } else {
            0
        };
        let Some(level) = window.pyramids[index].levels.get(LINE_LEVEL) else {
            continue;
        };
        detector.detect(
            Gradients {
                width: level.width,
                height: level.height,
                gx: &level.gx,
                gy: &level.gy,
            },
            &mut found,
        );
        // Level pixel x covers full pixels [2x, 2x + 1]: its centre is 2x + 0.5.
        images.push(
            found
                .iter()
                .map(|s| s.scaled(scale, 0.5 * (scale - 1.0)))
                .collect(),
        );
    }
    focal_from_lines(&images, width, height, &LineFocalConfig::default())
}
