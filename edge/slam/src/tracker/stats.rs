//! The tracker's counters in one place ([`super::Tracker::stats`]).

/// What the tracker has counted so far (since it was created).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TrackerStats {
    /// Frames processed.
    pub frames: usize,
    /// Keyframes so far, retired ones included.
    pub keyframes: usize,
    /// Frames without a pose (before the warm-up's solve, or lost and never recovered).
    pub unposed_frames: usize,
    /// Frames reported lost on arrival (after the warm-up).
    pub lost_frames: usize,
    /// Keyframes whose features could not be computed or were rejected (kept without).
    pub feature_failures: usize,
    /// Keyframes whose depth prior could not be computed or was rejected.
    pub prior_failures: usize,
    /// Keyframe pairs linked by co-visibility (both ways each).
    pub covisibility_links: usize,
    /// Keyframe pairs linked by proximity (flow distance; both ways each).
    pub proximity_links: usize,
    /// Keyframes linked to an anchor (a keyframe stored after it left the window).
    pub anchor_links: usize,
    /// Anchors stored now.
    pub anchors: usize,
    /// Cells the keyframe edges' flow refreshes covered.
    pub refreshed_cells: usize,
    /// Of those, the cells that kept their previous target.
    pub refresh_kept_cells: usize,
    /// Keyframes whose BA the budget cut short.
    pub ba_cut_keyframes: usize,
}
