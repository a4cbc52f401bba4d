//! The tracker's parameters and their defaults.

use crate::kernel::Kernel;
use rvipe_calib::Pinhole;

/// Parameters of the [`Tracker`](super::Tracker).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Pyramid levels of the flow operator.
    pub levels: usize,
    /// A frame becomes a keyframe when the mean flow of the confident cells against the
    /// last keyframe exceeds this many grid pixels (1/8 resolution).
    pub keyframe_flow: f32,
    /// Keyframes in the sliding window.
    pub window: usize,
    /// Each keyframe is linked (both ways) to this many previous keyframes.
    pub neighbours: usize,
    /// Keyframes collected before the first (initialising) solve.
    pub warmup: usize,
    /// Initial horizontal field of view, degrees (principal point at the image centre).
    pub initial_fov_deg: f64,
    /// Known intrinsics at full resolution: used as given and never optimised (the
    /// field of view guess and the warm-up's calibration are skipped).
    pub intrinsics: Option<Pinhole>,
    /// Initial disparity (1/m).
    pub initial_disparity: f64,
    /// Robust kernel of the BA.
    pub kernel: Kernel,
    /// GN iterations per solve after the warm-up.
    pub iterations: usize,
    /// PCA components stored per keyframe (capped at the features' dimension).
    pub feature_components: usize,
    /// Samples the PCA fit uses at most.
    pub pca_samples: usize,
    /// Weight γ_embed of the BA's embedding term (0: features feed the stability and
    /// the map only).
    pub embed_weight: f64,
    /// The per-frame motion check aligns every `motion_stride`-th cell in each direction
    /// (its mean flow needs no dense field; 1: every cell).
    pub motion_stride: usize,
    /// Weight α_disp of the BA's disparity prior (where keyframes have one).
    pub prior_weight: f64,
    /// Huber threshold (grid pixels) of the pose solve of the frames between keyframes.
    pub frame_delta_px: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            levels: 4,
            keyframe_flow: 2.0,
            window: 10,
            neighbours: 2,
            warmup: 6,
            initial_fov_deg: 60.0,
            intrinsics: None,
            initial_disparity: 0.5,
            kernel: Kernel::Huber { delta_px: 0.5 },
            iterations: 6,
            feature_components: 256,
            pca_samples: 16384,
            embed_weight: 0.0,
            motion_stride: 2,
            frame_delta_px: 0.05,
            prior_weight: 1.0,
        }
    }
}
