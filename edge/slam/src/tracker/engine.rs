//! The tracker: its parts, the queries on them and the entry of a frame. Its work on
//! a committed frame is in `commit.rs`, the window's sliding in `window.rs`.

use super::anchors::AnchorStore;
use super::bootstrap::FocalSweep;
use super::calibration::Calibration;
use super::config::TrackerConfig;
use super::dynamic::DynamicCells;
use super::error::TrackError;
use super::features::{KeyframeFeatures, cell_colours};
use super::frames::{FinalCursor, FramePoses, MAX_HELD_PYRAMIDS};
use super::front::{FrameBuffers, FrameFront, KeyframeSnapshot, last_keyframe};
use super::input::{FeatureFn, Frame, GRID_CELL_PX, Pixels};
use super::keyframe_window::KeyframeWindow;
use super::prior::{DepthFn, DepthPriors};
use super::refresh::EdgeRefresh;
use super::retired::RetiredKeyframe;
use super::solver::{BaBudget, SolveRequest, WindowSolve, WindowSolver};
use super::split::{Clock, KeyframeSplit, SplitTimer};
use super::state::FrameResult;
use super::stats::TrackerStats;
use crate::ba::Graph;
use crate::flow::GrayPyramid;
use crate::pca::Pca;
use crate::pool::SparePool;
use rvipe_calib::{Pinhole, StampedPose};

/// Most spare pyramids kept: the frames held for the next keyframe's edge, the
/// anchors attached for a solve, a retired keyframe's.
const SPARE_PYRAMIDS: usize = MAX_HELD_PYRAMIDS + 8;

/// The keyframe-based tracker.
#[derive(Debug)]
pub struct Tracker {
    pub(super) config: TrackerConfig,
    pub(super) width: usize,
    pub(super) height: usize,
    /// The window's keyframes, their pyramids, times and colours; the retired ones.
    pub(super) window: KeyframeWindow,
    pub(super) scratch: GrayPyramid,
    /// The flow refresh of the window's edges.
    pub(super) refresh: EdgeRefresh,
    /// The per-frame motion check and pose solve.
    pub(super) front: FrameFront,
    /// The window's BA solve.
    pub(super) solver: WindowSolver,
    pub(super) initialised: bool,
    pub(super) frames: usize,
    /// The keyframes' dense features and their PCA.
    pub(super) features: KeyframeFeatures,
    pub(super) retired_out: Vec<RetiredKeyframe>,
    /// The keyframes' depth priors.
    pub(super) priors: DepthPriors,
    /// The frames between keyframes and their poses.
    pub(super) poses: FramePoses,
    /// Pyramids for reuse (held frames', retired keyframes', detached anchors'); those
    /// idle for [`crate::pool::TRIM_PERIODS`] keyframes are dropped.
    pub(super) spare_pyramids: SparePool<GrayPyramid>,
    /// The focal sweep and the rotation check's verdict, once they ran.
    pub(super) calibration: Calibration,
    /// Co-visibility pairs linked so far.
    pub(super) covis_links: usize,
    pub(super) proximity_links: usize,
    /// Keyframes kept after leaving the window and their links (see `anchors.rs`).
    pub(super) anchors: AnchorStore,
    /// The parts of the keyframe being committed, timed (with a clock set).
    pub(super) split: SplitTimer,
    /// Per window keyframe and cell, the evidence that it moves (`dynamic.rs`).
    pub(super) dynamic: DynamicCells,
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
            window: KeyframeWindow::new(Graph {
                width: gw,
                height: gh,
                intrinsics: full.scaled(1.0 / 8.0),
                keyframes: Vec::new(),
                edges: Vec::new(),
            }),
            scratch: GrayPyramid::new(),
            refresh: EdgeRefresh::new(&config, gw * gh),
            front: FrameFront::new(&config),
            solver: WindowSolver::default(),
            initialised: false,
            frames: 0,
            features: KeyframeFeatures::new(config.features),
            retired_out: Vec::new(),
            priors: DepthPriors::new(config.ba.initial_disparity),
            poses: FramePoses::new(&config, gw * gh),
            spare_pyramids: SparePool::new(SPARE_PYRAMIDS),
            calibration: Calibration::default(),
            covis_links: 0,
            proximity_links: 0,
            anchors: AnchorStore::default(),
            split: SplitTimer::default(),
            dynamic: DynamicCells::default(),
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
    /// [`MAX_UNPOSED_HELD`](super::MAX_UNPOSED_HELD) before the warm-up, by the window after it), and pyramids
    /// (bounded per keyframe, see [`MAX_HELD_PYRAMIDS`]).
    pub fn held_frame_buffers(&self) -> (usize, usize) {
        self.poses.held_buffers()
    }

    /// The window, its refresh and the solver borrowed together for a solve.
    pub(super) fn window_solve(&mut self) -> WindowSolve<'_> {
        WindowSolve {
            window: &mut self.window,
            refresh: &mut self.refresh,
            solver: &mut self.solver,
            dynamic: &mut self.dynamic,
            config: &self.config,
            anchors: self.anchors.held(),
            initialised: self.initialised,
            width: self.width,
            height: self.height,
        }
    }

    /// The bundle adjuster's configuration for a solve of `iterations` with `fixed`
    /// keyframes held at the tracker's settings.
    pub(super) fn ba_config(&self, iterations: usize, fixed: usize) -> crate::ba::BaConfig {
        let anchors = self.anchors.held();
        SolveRequest::new(&self.config, anchors, self.initialised, iterations, fixed)
            .ba_config(&self.config)
    }

    /// One BA solve at the tracker's settings; `budgeted` lets [`BaBudget`] stop it.
    /// Returns whether it was cut.
    pub(super) fn solve(
        &mut self,
        iterations: usize,
        fixed: usize,
        budgeted: bool,
    ) -> Result<bool, TrackError> {
        let mut parts = self.window_solve();
        let request = SolveRequest {
            budgeted,
            ..parts.request(iterations, fixed)
        };
        parts.solve(request)
    }

    /// Sets (or removes) the time box of each keyframe's BA.
    pub fn set_ba_budget(&mut self, budget: Option<BaBudget>) {
        self.solver.set_budget(budget);
    }

    /// The report of the newest BA solve.
    pub fn last_ba_report(&self) -> Option<&crate::ba::BaReport> {
        self.solver.last_report()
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
            ba_cut_keyframes: self.solver.cut_keyframes(),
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
        self.split = SplitTimer::with_clock(clock);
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

impl Tracker {
    /// A copy of what the frame path needs of the newest keyframe (none before the
    /// first frame is committed).
    pub fn keyframe_snapshot(&self) -> Option<KeyframeSnapshot> {
        let kf = last_keyframe(
            &self.window.graph,
            &self.window.pyramids,
            self.window.retired.len(),
            self.initialised,
        )?;
        Some(KeyframeSnapshot {
            number: kf.number,
            pyramid: kf.pyramid.clone(),
            camera_from_world: kf.camera_from_world,
            disparity: kf.disparity.to_vec(),
            intrinsics: kf.intrinsics,
            grid_width: kf.grid_width,
            initialised: kf.initialised,
        })
    }

    /// The frame in `scratch`, measured and committed.
    pub(super) fn track(
        &mut self,
        timestamp_s: f64,
        colours: &mut dyn FnMut() -> Vec<[u8; 3]>,
        features: Option<FeatureFn>,
        depth: Option<DepthFn>,
    ) -> Result<FrameResult, TrackError> {
        let buffers = FrameBuffers {
            pyramid: std::mem::take(&mut self.scratch),
            cells: self.poses.take_cells(),
        };
        let newest = last_keyframe(
            &self.window.graph,
            &self.window.pyramids,
            self.window.retired.len(),
            self.initialised,
        );
        let measured = match newest {
            None => Ok(self.front.first(buffers, timestamp_s)),
            Some(kf) => self.front.measure_against(kf, buffers, timestamp_s),
        };
        let (result, back) = self.commit(measured?, colours, features, depth)?;
        self.scratch = back.pyramid;
        if back.cells.capacity() > 0 {
            self.poses.give_cells(back.cells);
        }
        Ok(result)
    }
}
