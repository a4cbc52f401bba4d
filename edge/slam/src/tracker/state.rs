//! What the tracker says about each frame.

/// Where tracking stands after a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingState {
    /// Keyframes are being collected; no frame has a pose yet.
    Initialising,
    /// The frame's pose was solved against the last keyframe.
    Tracking,
    /// The frame's pose could not be solved (too few confident correspondences: no
    /// texture, the view covered, motion beyond the flow's reach). It never becomes a
    /// keyframe and is counted ([`super::TrackerStats::lost_frames`]); the next frame is
    /// tried against the same keyframe.
    Lost,
}

/// What happened to one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameResult {
    /// Whether it became a keyframe.
    pub keyframe: bool,
    /// Mean flow of the confident cells against the last keyframe, grid pixels.
    pub mean_flow: f32,
    /// Cells whose flow against the last keyframe is confident on both axes.
    pub confident_cells: usize,
    /// Tracking state after it.
    pub state: TrackingState,
}
