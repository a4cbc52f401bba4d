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

use crate::ba::{BaConfig, BaError, BundleAdjuster, Embeddings, Graph};
use crate::flow::{FlowError, GrayPyramid, PyramidError};
use crate::pca::{Pca, PcaError};
use crate::pool::SparePool;
use rvipe_calib::{Pinhole, Se3, StampedPose};

mod anchors;
mod bootstrap;
mod calibration;
mod commit;
mod config;
mod correspondence;
mod covis;
pub mod dynamic;
mod features;
mod frame_pose;
mod frames;
mod front;
mod input;
mod keyframe_window;
mod observability;
mod prior;
mod proximity;
mod refresh;
mod rotation;
mod search;
mod split;
mod state;
mod stats;
mod window;

pub use bootstrap::{FocalSweep, SWEEP_FOV_DEG};
pub use config::{
    AnchorConfig, CalibrationConfig, FeatureConfig, FlowConfig, KeyframeConfig, PriorConfig,
    SolveConfig, TrackerConfig, WindowConfig,
};
pub use features::cell_colours;
pub use frames::{FinalCursor, MAX_HELD_PYRAMIDS, MAX_UNPOSED_HELD};
pub use front::{FrameBuffers, FrameFront, KeyframeSnapshot, Measurement};
pub use input::{FeatureFn, Frame, Pixels};
pub use observability::{MAX_LOG_FOCAL_SIGMA, ObservedBy, PRIOR_LOG_FOCAL_SIGMA, Unobserved};
pub use prior::{DepthFn, DepthPriorKind, disparity_prior};
pub use rotation::RotationCheck;
pub use split::{Clock, KeyframePart, KeyframeSplit};
pub use state::{FrameResult, TrackingState};
pub use stats::TrackerStats;

/// Side of a flow grid cell in input pixels: grid intrinsics scaled by this are the
/// input frames'.
pub const GRID_CELL_PX: f64 = 8.0;

/// Why a frame could not be processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// The frame does not match the tracker's size or is unreadable.
    #[error(transparent)]
    Image(#[from] PyramidError),
    /// The flow operator failed.
    #[error(transparent)]
    Flow(#[from] FlowError),
    /// BA failed.
    #[error(transparent)]
    Ba(#[from] BaError),
    /// The PCA of the warm-up features failed.
    #[error("PCA of the keyframe features: {0}")]
    Pca(#[from] PcaError),
    /// A frame came to be measured before the first keyframe came back.
    #[error("no keyframe to measure against yet")]
    NoKeyframe,
    /// A measured frame came after a newer keyframe than the one it was measured
    /// against was committed, or a first frame came to a tracker that has keyframes.
    #[error(
        "a measured frame came out of order (measured against keyframe {measured}, newest {newest})"
    )]
    OutOfOrder {
        /// The keyframe number it was measured against.
        measured: usize,
        /// The newest keyframe's number.
        newest: usize,
    },
}

/// A keyframe that left the window, with what a map needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RetiredKeyframe {
    /// Timestamp, seconds.
    pub timestamp_s: f64,
    /// Final pose estimate.
    pub world_from_camera: Se3,
    /// Cells per grid row.
    pub grid_width: usize,
    /// Disparity per grid cell (1/m in the map's units), row-major: the BA's, or the
    /// depth prior's where `priors.map_prior` takes it.
    pub disparity: Vec<f64>,
    /// Mean RGB of each grid cell.
    pub colour: Vec<[u8; 3]>,
    /// Features per cell: PCA-compressed once the PCA exists (see [`Tracker::pca`]).
    pub features: Option<Embeddings>,
    /// Stability `S(u)` per cell (paper Eq. 8); 0.5 where unknown; NaN where no edge
    /// of the keyframe weighed the cell when it left the window and no depth prior
    /// gave it a disparity (its disparity is the one it started from, not estimated).
    pub stability: Vec<f64>,
    /// Evidence per cell in `[0, 1]` that it moved against the camera
    /// (`ba.dynamic_cells`; `None` when off).
    pub dynamic: Option<Vec<f32>>,
}

/// Says when the caller's time for the current keyframe's BA is spent (the backend
/// checks a clock; the tracker itself has none). Asked before every GN iteration after
/// a solve's first and before the second flow refresh of a keyframe, so each keyframe
/// gets at least one refresh and one iteration. The warm-up solve is never cut.
pub struct BaBudget(pub Box<dyn FnMut() -> bool + Send>);

impl std::fmt::Debug for BaBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BaBudget(..)")
    }
}

/// Most spare pyramids kept: the frames held for the next keyframe's edge, the
/// anchors attached for a solve, a retired keyframe's.
const SPARE_PYRAMIDS: usize = MAX_HELD_PYRAMIDS + 8;

/// The keyframe-based tracker.
#[derive(Debug)]
pub struct Tracker {
    config: TrackerConfig,
    width: usize,
    height: usize,
    /// The window's keyframes, their pyramids, times and colours; the retired ones.
    window: keyframe_window::KeyframeWindow,
    scratch: GrayPyramid,
    /// The flow refresh of the window's edges.
    refresh: refresh::EdgeRefresh,
    /// The per-frame motion check and pose solve.
    front: FrameFront,
    ba: BundleAdjuster,
    initialised: bool,
    frames: usize,
    /// The keyframes' dense features and their PCA.
    features: features::KeyframeFeatures,
    retired_out: Vec<RetiredKeyframe>,
    /// The keyframes' depth priors.
    priors: prior::DepthPriors,
    last_report: Option<crate::ba::BaReport>,
    budget: Option<BaBudget>,
    ba_cut: usize,
    /// The frames between keyframes and their poses.
    poses: frames::FramePoses,
    /// Pyramids for reuse (held frames', retired keyframes', detached anchors'); those
    /// idle for [`crate::pool::TRIM_PERIODS`] keyframes are dropped.
    spare_pyramids: SparePool<GrayPyramid>,
    /// The focal sweep and the rotation check's verdict, once they ran.
    calibration: calibration::Calibration,
    /// Co-visibility pairs linked so far.
    covis_links: usize,
    proximity_links: usize,
    /// Keyframes kept after leaving the window and their links (see `anchors.rs`).
    anchors: anchors::AnchorStore,
    /// The parts of the keyframe being committed, timed (with a clock set).
    split: split::SplitTimer,
    /// Per window keyframe and cell, the evidence that it moves (`dynamic.rs`).
    dynamic: dynamic::DynamicCells,
    /// The BA's cell weights from it, reused between solves.
    cell_weights: Vec<Vec<f32>>,
}

impl Tracker {
    /// A tracker for `width × height` RGB frames.
    pub fn new(config: TrackerConfig, width: usize, height: usize) -> Self {
        let (gw, gh) = (width / 8, height / 8);
        let f = 0.5 * width as f64 / (0.5 * config.calibration.initial_fov_deg.to_radians()).tan();
        let full = config
            .calibration
            .intrinsics
            .or(config.calibration.initial_intrinsics)
            .unwrap_or(Pinhole::new(
                f,
                f,
                0.5 * (width as f64 - 1.0),
                0.5 * (height as f64 - 1.0),
            ));
        Self {
            window: keyframe_window::KeyframeWindow::new(Graph {
                width: gw,
                height: gh,
                intrinsics: full.scaled(1.0 / 8.0),
                keyframes: Vec::new(),
                edges: Vec::new(),
            }),
            scratch: GrayPyramid::new(),
            refresh: refresh::EdgeRefresh::new(&config, gw * gh),
            front: FrameFront::new(&config),
            ba: BundleAdjuster::new(BaConfig::default()),
            initialised: false,
            frames: 0,
            features: features::KeyframeFeatures::new(config.features),
            retired_out: Vec::new(),
            priors: prior::DepthPriors::new(config.ba.initial_disparity),
            last_report: None,
            budget: None,
            ba_cut: 0,
            poses: frames::FramePoses::new(&config, gw * gh),
            spare_pyramids: SparePool::new(SPARE_PYRAMIDS),
            calibration: calibration::Calibration::default(),
            covis_links: 0,
            proximity_links: 0,
            anchors: anchors::AnchorStore::default(),
            split: split::SplitTimer::default(),
            dynamic: dynamic::DynamicCells::default(),
            cell_weights: Vec::new(),
            config,
            width,
            height,
        }
    }

    /// The parameters it runs with.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The current intrinsics at the grid's resolution (cell `(x, y)` at pixel `(x, y)`),
    /// as BA and the map use them.
    pub fn grid_intrinsics(&self) -> Pinhole {
        self.window.graph.intrinsics
    }

    /// The current intrinsics at full resolution.
    pub fn intrinsics(&self) -> Pinhole {
        self.window.graph.intrinsics.scaled(GRID_CELL_PX)
    }

    /// What the warm-up's focal sweep tried and chose, once it ran.
    pub fn focal_sweep(&self) -> Option<&FocalSweep> {
        self.calibration.sweep()
    }

    /// The dynamic signal's disagreement threshold at its last update, grid pixels (0
    /// before one; see `ba.dynamic_cells`).
    pub fn dynamic_threshold_px(&self) -> f64 {
        self.dynamic.threshold_px()
    }

    /// Whether the warm-up has run (the focal length swept, the window solved): until
    /// then frames are tracked against unsolved keyframes at the starting intrinsics.
    pub fn initialised(&self) -> bool {
        self.initialised
    }

    /// `Some(k)` when the input ended during the warm-up and [`Self::finish`] ran it on
    /// the `k` keyframes there were (fewer than `window.warmup`).
    pub fn short_warm_up(&self) -> Option<usize> {
        self.calibration.short_warm_up()
    }

    /// Frames processed.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The PCA of the keyframe features, once fitted (end of the warm-up).
    pub fn pca(&self) -> Option<&Pca> {
        self.features.pca()
    }

    /// Keyframes that left the window since the last call, oldest first.
    pub fn take_retired(&mut self) -> Vec<RetiredKeyframe> {
        std::mem::take(&mut self.retired_out)
    }

    /// Keyframes so far.
    pub fn keyframe_count(&self) -> usize {
        self.window.count()
    }

    /// Keyframe `n`'s timestamp (numbered from the first, retired ones included).
    pub fn keyframe_stamp(&self, n: usize) -> Option<f64> {
        self.window.stamp(n)
    }

    /// Every keyframe's `world_from_camera`, oldest first.
    pub fn keyframe_trajectory(&self) -> Vec<StampedPose> {
        self.window.trajectory()
    }

    /// The pose of every frame so far that has one (keyframes and the frames between
    /// them), `world_from_camera`, in time order. Frames whose pose could not be
    /// solved are left out and counted ([`TrackerStats::unposed_frames`]).
    pub fn trajectory(&self) -> Vec<StampedPose> {
        let mut all = self.final_poses_since(&mut FinalCursor::default());
        all.extend(self.live_poses());
        all.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        all
    }

    /// The poses that will not change again — keyframes that left the window and the
    /// frames finished with them — from `cursor` on, in time order; `cursor` moves past
    /// them. Together with [`Self::live_poses`] they are [`Self::trajectory`], so a
    /// writer can keep what it wrote of them and rewrite only the rest.
    pub fn final_poses_since(&self, cursor: &mut FinalCursor) -> Vec<StampedPose> {
        self.poses.final_since(&self.window, cursor)
    }

    /// The poses the window may still move — its keyframes and the frames measured
    /// against them — in time order.
    pub fn live_poses(&self) -> Vec<StampedPose> {
        self.poses.live(&self.window)
    }

    /// The pose of the newest frame (a keyframe's, or a frame's between keyframes once
    /// solved; the newest keyframe's when its own is not known).
    pub fn latest_pose(&self) -> Option<StampedPose> {
        self.poses.latest(&self.window)
    }

    /// Frames between keyframes still holding correspondences (bounded per keyframe by
    /// [`MAX_UNPOSED_HELD`] before the warm-up, by the window after it), and pyramids
    /// (bounded per keyframe, see [`MAX_HELD_PYRAMIDS`]).
    pub fn held_frame_buffers(&self) -> (usize, usize) {
        self.poses.held_buffers()
    }

    fn ba_config(&self, iterations: usize, fixed: usize) -> BaConfig {
        BaConfig {
            iterations,
            // Anchors in front of the window are held, pose and disparities.
            fixed_poses: fixed + self.anchors.held(),
            frozen_disparities: self.anchors.held(),
            gamma_embed: self.config.ba.embed_weight,
            // The warm-up calibrates without the priors (a metric prior there pulls the
            // focal length with the scale); they are adopted after it.
            alpha_disp: if self.initialised {
                self.config.priors.weight
            } else {
                0.0
            },
            prior_huber: self.config.priors.huber,
            prior_min_stability: self.config.priors.min_stability,
            prior_min_agreement: self.config.priors.min_agreement,
            prior_agreement_px: self.config.priors.agreement_px,
            kernel: self.config.ba.kernel,
            min_relative_decrease: self.config.ba.min_decrease,
            ..BaConfig::default()
        }
    }

    /// One BA solve; `budgeted` lets [`BaBudget`] stop it. Returns whether it was cut.
    fn solve(
        &mut self,
        iterations: usize,
        fixed: usize,
        budgeted: bool,
    ) -> Result<bool, TrackError> {
        self.ba.set_config(self.ba_config(iterations, fixed));
        let offset = self.anchors.held();
        let ark = matches!(self.config.ba.kernel, crate::kernel::Kernel::Ark(_));
        if self.config.ba.dynamic_cells && ark {
            // ARK takes its shape per cell from the signal instead of weights.
            let field = self.dynamic.stability(&self.window.graph, offset);
            self.ba.set_stability(Some(field));
        } else if self.config.ba.dynamic_cells {
            let mut weights = std::mem::take(&mut self.cell_weights);
            self.dynamic
                .weights_into(&self.window.graph, offset, &mut weights);
            self.ba.set_cell_weights(Some(weights));
        }
        let report = match (&mut self.budget, budgeted) {
            (Some(BaBudget(exhausted)), true) => self
                .ba
                .optimize_within(&mut self.window.graph, exhausted.as_mut()),
            _ => self.ba.optimize(&mut self.window.graph),
        };
        if let Some(weights) = self.ba.take_cell_weights() {
            self.cell_weights = weights;
        }
        if self.config.ba.dynamic_cells {
            self.dynamic.update(&self.window.graph, offset);
        }
        let report = report?;
        let cut = report.cut;
        self.last_report = Some(report);
        Ok(cut)
    }

    /// Sets (or removes) the time box of each keyframe's BA.
    pub fn set_ba_budget(&mut self, budget: Option<BaBudget>) {
        self.budget = budget;
    }

    /// The report of the newest BA solve.
    pub fn last_ba_report(&self) -> Option<&crate::ba::BaReport> {
        self.last_report.as_ref()
    }

    /// Every counter at once.
    pub fn stats(&self) -> TrackerStats {
        let (refreshed_cells, refresh_kept_cells) = self.refresh.cells();
        TrackerStats {
            frames: self.frames,
            keyframes: self.keyframe_count(),
            unposed_frames: self.poses.unposed(),
            lost_frames: self.poses.lost(),
            feature_failures: self.features.failures(),
            prior_failures: self.priors.failures(),
            covisibility_links: self.covis_links,
            proximity_links: self.proximity_links,
            anchor_links: self.anchors.linked(),
            anchors: self.anchors.stored(),
            refreshed_cells,
            refresh_kept_cells,
            ba_cut_keyframes: self.ba_cut,
        }
    }

    /// Per keyframe that left the window with a metric depth prior, in order, the
    /// median over its estimated cells of the map's disparity over the prior's: 1 where
    /// the map has the prior's metric scale, above 1 where it is smaller. It measures
    /// the scale where the trajectory cannot (a camera turning in place).
    pub fn prior_scales(&self) -> &[f64] {
        self.priors.scales()
    }

    /// Sets (or removes) the clock that times the parts of each keyframe's commit
    /// ([`Self::keyframe_split`]).
    pub fn set_clock(&mut self, clock: Option<Clock>) {
        self.split = split::SplitTimer::with_clock(clock);
    }

    /// How the newest keyframe's commit split into parts (with a clock set, once a
    /// keyframe after the first was committed).
    pub fn keyframe_split(&self) -> Option<KeyframeSplit> {
        self.split.done()
    }

    /// Tracks one frame (see [`Frame`]): its pose against the newest keyframe, a new
    /// keyframe when the flow says so, and the window's work that a keyframe brings.
    pub fn process(&mut self, frame: Frame<'_>) -> Result<FrameResult, TrackError> {
        let Frame {
            pixels,
            timestamp_s,
            features,
            depth,
        } = frame;
        let (w, h, levels) = (self.width, self.height, self.config.flow.levels);
        match pixels {
            Pixels::Rgb(rgb) => {
                self.scratch.build(rgb, w, h, levels)?;
                self.track(
                    timestamp_s,
                    &mut || cell_colours(rgb, w, h),
                    features,
                    depth,
                )
            }
            Pixels::Intensity { intensity, colours } => {
                self.scratch.build_from_intensity(intensity, w, h, levels)?;
                self.track(timestamp_s, colours, features, depth)
            }
        }
    }
}
