//! What a frame's pose is solved from: the correspondences of a keyframe's cells in
//! it, and the thresholds that keep them.

/// Confidence both axes of a correspondence must exceed to be kept.
pub(super) const MIN_WEIGHT: f32 = 0.5;
/// Fewest confident cells a frame's pose is solved from, and that a frame needs to
/// become a keyframe.
pub(super) const MIN_CELLS: usize = 12;

/// One correspondence of a keyframe cell in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Correspondence {
    /// Cell index in the keyframe's grid.
    pub cell: u32,
    /// Where the cell is seen in the frame, grid pixels.
    pub target: [f32; 2],
    /// Confidence per axis.
    pub weight: [f32; 2],
}
