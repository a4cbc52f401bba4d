//! What `rvipe-bench accuracy` and `rvipe-bench pipeline` print as their last line, typed:
//! `rvipe-bench report` reads them back to write `docs/numbers.md`.

use serde::{Deserialize, Serialize};

/// `x` where finite (JSON has no NaN).
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `rvipe-bench accuracy`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AccuracyResult {
    /// Always `accuracy`.
    pub bench: String,
    /// Keyframe features, as `rvipe run --features`.
    pub features: String,
    /// Frames per run.
    pub frames: usize,
    /// Image size, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// One row per scene, seed and kernel.
    pub rows: Vec<AccuracyRow>,
}

/// One `rvipe run`'s figures against the simulator's ground truth.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AccuracyRow {
    /// Simulator scene.
    pub scene: String,
    /// Simulator seed (camera path phases, people, textures).
    pub seed: u64,
    /// Robust kernel.
    pub kernel: String,
    /// Keyframes made.
    pub keyframes: usize,
    /// Sim(3) ATE RMSE of every frame, metres.
    pub ate_sim3_m: f64,
    /// Sim(3) ATE RMSE of the keyframes, metres (null with fewer than three).
    pub ate_sim3_keyframes_m: Option<f64>,
    /// The keyframes' ATE under the full-rate trajectory's alignment, metres.
    pub ate_keyframes_under_full_alignment_m: Option<f64>,
    /// Frames tracked per second.
    pub fps: f64,
    /// The focal length's error against the truth, percent.
    pub focal_error_pct: f64,
    /// The Sim(3) ATE the run's intrinsics alone leave (`eval::at_intrinsics`), metres.
    pub intrinsics_floor_sim3_m: f64,
    /// Largest orientation drift from the first frame, degrees.
    pub rotation_drift_max_deg: f64,
    /// The same run with the SIMULATED oracle depth prior (first kernel only).
    pub with_oracle_depth: Option<PriorRow>,
}

/// A run with the SIMULATED oracle depth prior.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PriorRow {
    /// SE(3) ATE RMSE, metres (the prior makes the scale metric).
    pub ate_se3_m: f64,
    /// Sim(3) ATE RMSE, metres.
    pub ate_sim3_m: f64,
    /// The Sim(3) alignment's scale (1: metric).
    pub sim3_scale: f64,
    /// The map's median disparity over the prior's (1: metric).
    pub map_scale_vs_prior: Option<f64>,
    /// Frames tracked per second.
    pub fps: f64,
    /// The focal length's error, percent.
    pub focal_error_pct: f64,
    /// Largest orientation drift from the first frame, degrees.
    pub rotation_drift_max_deg: f64,
}

/// `rvipe-bench pipeline`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PipelineResult {
    /// Always `pipeline`.
    pub bench: String,
    /// The capture's input.
    pub input: String,
    /// Features, as `rvipe infer --features`.
    pub features: String,
    /// Frames the capture publishes per run.
    pub frames: usize,
    /// `rvipe run` on the same input, frames per second.
    pub single_process_fps: f64,
    /// One row per input rate and mapping mode.
    pub rates: Vec<PipelineRow>,
}

/// The three processes at one input rate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PipelineRow {
    /// Input rate, frames per second.
    pub rate: f64,
    /// The backend's keyframe work: `thread` or `inline`.
    pub mapping: String,
    /// Frames the backend tracked.
    pub tracked: usize,
    /// Frames with a pose in `trajectory.txt` (absent from results saved before it was
    /// counted).
    #[serde(default)]
    pub poses: Option<usize>,
    /// Frames lost before the backend (sequence gaps).
    pub dropped: u64,
    /// Frames skipped as too old.
    pub stale: u64,
    /// Frames the mapping thread's full queue dropped (none inline).
    pub mapping_dropped: u64,
    /// Keyframe proposals the mapping thread deferred: as many keyframes in flight as
    /// it allows (none inline; absent from results saved before it was counted).
    #[serde(default)]
    pub deferred_keyframes: u64,
    /// Poses per second of input.
    pub poses_per_s: f64,
    /// Keyframes made.
    pub keyframes: usize,
    /// Keyframes whose BA the budget cut.
    pub ba_cut_keyframes: usize,
    /// Capture → pose age, median and 99th percentile, milliseconds.
    pub capture_to_pose_p50_ms: Option<f64>,
    /// 99th percentile of the capture → pose age, milliseconds.
    pub capture_to_pose_p99_ms: Option<f64>,
    /// A keyframe's work on the mapping thread, median and 99th percentile, ms.
    pub keyframe_work_p50_ms: Option<f64>,
    /// 99th percentile of a keyframe's work, milliseconds.
    pub keyframe_work_p99_ms: Option<f64>,
    /// Sim(3) ATE of the backend's trajectory, metres.
    pub ate_sim3_m: Option<f64>,
}
