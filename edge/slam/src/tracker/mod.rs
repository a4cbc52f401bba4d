//! A first tracking loop: keyframe selection by mean flow against the last keyframe, a
//! sliding window of keyframes linked to their nearest neighbours (and, with features,
//! to co-visible older ones: `covis.rs`; and to older ones it sees from nearby:
//! `proximity.rs`; and to anchors, keyframes kept after they left the window, when the
//! camera comes back to them: `anchors.rs`), flow targets from the built-in operator
//! started at the current reprojection, and dense BA after every new keyframe.
//! Monocular and calibration-free: poses start at the identity, disparities at a
//! constant, and the focal length comes from a sweep over the warm-up window (the
//! principal point at the image centre), then the same score refines both
//! ([`FocalSweep`]); they are fixed after it.
//!
//! Dense features (a model's embeddings, or SIMULATED ones) may be handed in for the
//! frames that become keyframes ([`Frame::features`]): they are kept raw through
//! the warm-up, a PCA is fitted on them when the warm-up solve runs, and from then on
//! every keyframe stores them compressed (leading components first). With them the ARK
//! kernel gets its stability signal. Keyframes leaving the window are handed out
//! ([`Tracker::take_retired`]) with disparity, colour, features and stability, for the
//! map.
//!
//! Pure: frames (RGB) and timestamps in, poses out.

mod anchors;
mod bootstrap;
mod calibration;
mod commit;
mod config;
mod correspondence;
mod covis;
pub mod dynamic;
mod engine;
mod error;
mod features;
mod frame_pose;
mod frames;
mod front;
mod input;
mod keyframe_window;
mod lines;
mod observability;
mod prior;
mod proximity;
mod refresh;
mod retired;
mod rotation;
mod search;
mod solver;
mod split;
mod state;
mod stats;
mod window;

pub use bootstrap::{FocalSweep, SWEEP_FOV_DEG};
pub use config::{
    AnchorConfig, CalibrationConfig, FeatureConfig, FlowConfig, KeyframeConfig, PriorConfig,
    SolveConfig, TrackerConfig, WindowConfig,
};
pub use engine::Tracker;
pub use error::TrackError;
pub use features::cell_colours;
pub use frames::{FinalCursor, MAX_HELD_PYRAMIDS, MAX_UNPOSED_HELD};
pub use front::{FrameBuffers, FrameFront, KeyframeSnapshot, Measurement};
pub use input::{FeatureFn, Frame, GRID_CELL_PX, Pixels};
pub use observability::{MAX_LOG_FOCAL_SIGMA, ObservedBy, PRIOR_LOG_FOCAL_SIGMA, Unobserved};
pub use prior::{DepthFn, DepthPriorKind, disparity_prior};
pub use retired::RetiredKeyframe;
pub use rotation::RotationCheck;
pub use solver::BaBudget;
pub use split::{Clock, KeyframePart, KeyframeSplit};
pub use state::{FrameResult, TrackingState};
pub use stats::TrackerStats;
