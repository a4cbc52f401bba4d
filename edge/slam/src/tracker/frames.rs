//! Poses of the frames between keyframes (the full-rate trajectory).
//!
//! A non-keyframe is linked to its two nearest keyframes by edges from them: the last
//! keyframe before it (the confident cells its motion check found, from the identity
//! prior) and the next keyframe once that exists (flow with the forward–backward check
//! from the reprojection under the pose interpolated in time between the two
//! keyframes; the frame's pyramid is held until then). The frames after the last
//! keyframe of a sequence take the keyframe before their own as the second one
//! instead, measured from (and solved starting at) the motion between those two
//! keyframes carried on, at the rate the frame's own cells measured on arrival (see
//! `KeyframeWindow::extrapolated`). The frame's pose alone is solved against the
//! keyframes' fixed poses and disparities and the current intrinsics (Gauss–Newton
//! with LM damping, Huber-reweighted flow residuals) and kept *relative* to the first
//! keyframe, so every later BA correction of the keyframes carries the
//! frame with them. Solved when the frame arrives (after the warm-up; the warm-up's
//! frames right after its solve), again with both keyframes, and finally when its
//! keyframe leaves the window.

use super::config::TrackerConfig;
use super::correspondence::{Correspondence, MIN_WEIGHT};
use super::dynamic::DynamicCells;
use super::frame_pose::{Anchor, solve_pose};
use super::keyframe_window::{KeyframeWindow, stamped};
use super::refresh::{FlowWorker, reproject_cells};
use crate::flow::{AlignerConfig, FlowError, FlowField, FlowOperator, GrayPyramid, PatchAligner};
use crate::pool::SparePool;
use rvipe_calib::{Pinhole, Se3, StampedPose};

/// Frames at most per keyframe that hold their pyramid for the second edge. When more
/// come (a slow camera), the oldest held frame, the nearest to its keyframe, gives its
/// pyramid up and keeps only the first edge; after the warm-up, its pose is final then
/// (relative to its keyframe) and its correspondences go back to the pool as well.
/// Above the default `keyframes.max_gap` (20), so that a camera slow enough to need it
/// keeps both edges for every frame (measured: docs/design-notes.md).
pub const MAX_HELD_PYRAMIDS: usize = 24;
/// Frames per keyframe that keep their correspondences before the warm-up's solve has
/// posed anything (about 25 MB at 640×480); past it the oldest is given up, unposed.
pub const MAX_UNPOSED_HELD: usize = 256;
/// How far a reader of [`FramePoses::final_since`] has come: retired keyframes and
/// finished frames taken.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FinalCursor {
    keyframes: usize,
    frames: usize,
}

/// A frame that did not become a keyframe.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct FrameObservation {
    pub timestamp_s: f64,
    /// The last keyframe before it, by its number (0: the first keyframe).
    pub keyframe: usize,
    /// Correspondences of that keyframe's cells.
    pub cells: Vec<Correspondence>,
    /// The second keyframe (the next one, or at the end the one before), by number,
    /// and its cells' correspondences, once measured.
    pub second: Option<(usize, Vec<Correspondence>)>,
    /// The frame's pyramid, held until the next keyframe's edge is measured.
    pub pyramid: Option<GrayPyramid>,
    /// `camera_frame_from_camera_keyframe`, once solved.
    pub relative: Option<Se3>,
}

/// The confident cells (both axes above [`MIN_WEIGHT`]) of `field`, into `out` (sized
/// for every cell, so that a reused buffer never grows).
fn confident_cells(field: &FlowField, out: &mut Vec<Correspondence>) {
    out.clear();
    out.reserve(field.target.len());
    out.extend(
        field
            .target
            .iter()
            .zip(&field.weight)
            .enumerate()
            .filter(|(_, (_, w))| w[0].min(w[1]) > MIN_WEIGHT)
            .map(|(u, (t, w))| Correspondence {
                cell: u as u32,
                target: *t,
                weight: *w,
            }),
    );
}

impl FrameObservation {
    /// The frame measured against keyframe number `keyframe` by `field`; `cells` is a
    /// buffer to fill (a finished frame's, reused).
    pub fn from_field(
        timestamp_s: f64,
        keyframe: usize,
        field: &FlowField,
        mut cells: Vec<Correspondence>,
    ) -> Self {
        confident_cells(field, &mut cells);
        Self {
            timestamp_s,
            keyframe,
            cells,
            second: None,
            pyramid: None,
            relative: None,
        }
    }
}

/// The flow workers measure the held frames' edges too.
impl FlowWorker {
    /// Measures, for every frame, the edges from its keyframe (again, now from the
    /// reprojection prior and with the forward–backward check) and from its second
    /// keyframe `b` (into the buffer `frame.second` was handed with), each from the
    /// reprojection under the frame's `camera_from_world`.
    fn run_frames(
        &mut self,
        k: &Pinhole,
        grid_width: usize,
        first: KeyframeView,
        b: KeyframeView,
        frames: &mut [(Se3, &mut FrameObservation)],
    ) -> Result<(), FlowError> {
        for (pose, frame) in frames.iter_mut() {
            let (Some(pyramid), Some((_, second))) = (&frame.pyramid, &mut frame.second) else {
                continue;
            };
            self.measure(k, grid_width, b, pose, pyramid, second)?;
            self.measure(k, grid_width, first, pose, pyramid, &mut frame.cells)?;
        }
        Ok(())
    }

    fn measure(
        &mut self,
        k: &Pinhole,
        grid_width: usize,
        (camera_from_world, disparity, source): KeyframeView,
        pose: &Se3,
        pyramid: &GrayPyramid,
        out: &mut Vec<Correspondence>,
    ) -> Result<(), FlowError> {
        let frame_from_keyframe = *pose * camera_from_world.inverse();
        reproject_cells(
            k,
            grid_width,
            &frame_from_keyframe,
            disparity,
            &mut self.prior,
        );
        self.aligner
            .flow(source, pyramid, &self.prior, &mut self.field)?;
        confident_cells(&self.field, out);
        Ok(())
    }
}

/// Frames measured against the same two keyframes (window indices), with their poses.
type FrameGroup<'a> = (usize, usize, Vec<(Se3, &'a mut FrameObservation)>);

/// A keyframe's pose, disparity and pyramid.
type KeyframeView<'a> = (&'a Se3, &'a [f64], &'a GrayPyramid);

/// Most spare correspondence buffers kept: two per frame of the two keyframes whose
/// frames are measured or finished at a keyframe.
const SPARE_CELLS: usize = 4 * MAX_HELD_PYRAMIDS;

/// What a frame's pose solve reads: the window's keyframes, the dynamic signal (when
/// `ba.dynamic_cells` is on) and the solve's convergence step.
pub(super) struct PoseContext<'a> {
    window: &'a KeyframeWindow,
    dynamic: Option<&'a DynamicCells>,
    /// The solve stops once a step moves the cells less than this, grid pixels.
    frame_delta_px: f64,
}

impl<'a> PoseContext<'a> {
    /// The context of `window` under `config`, with `dynamic`'s evidence where the
    /// config weighs cells by it.
    pub fn new(
        window: &'a KeyframeWindow,
        dynamic: &'a DynamicCells,
        config: &TrackerConfig,
    ) -> Self {
        Self {
            window,
            dynamic: config.ba.dynamic_cells.then_some(dynamic),
            frame_delta_px: config.ba.frame_delta_px,
        }
    }

    /// Solves the pose of `frame` against its keyframe (which must be in the window)
    /// and the second one where that edge was measured and the keyframe is in the
    /// window, starting from its last solution, else from `previous` (relative to the
    /// same keyframe), else at the keyframe.
    pub fn solve(&self, frame: &mut FrameObservation, previous: Option<Se3>) {
        let graph = &self.window.graph;
        let Some(a) = self.window.index(frame.keyframe) else {
            return;
        };
        let kf = &graph.keyframes[a];
        let evidence = |k: usize| self.dynamic.and_then(|d| d.of(k));
        let first = Anchor {
            camera_from_world: kf.camera_from_world,
            disparity: &kf.disparity,
            cells: &frame.cells,
            evidence: evidence(a),
        };
        let mut anchors = [first; 2];
        let mut used = 1;
        if let Some((number, cells)) = &frame.second
            && let Some(b) = self.window.index(*number)
        {
            let kf = &graph.keyframes[b];
            anchors[1] = Anchor {
                camera_from_world: kf.camera_from_world,
                disparity: &kf.disparity,
                cells,
                evidence: evidence(b),
            };
            used = 2;
        }
        let anchors = &anchors[..used];
        let start = frame.relative.or(previous).unwrap_or_else(Se3::identity);
        if let Some(pose) = solve_pose(
            &graph.intrinsics,
            graph.width,
            anchors,
            start * kf.camera_from_world,
            self.frame_delta_px,
        ) {
            frame.relative = Some(pose * kf.camera_from_world.inverse());
        }
    }

    fn interpolated(&self, f: &FrameObservation) -> Option<Se3> {
        self.window.interpolated(f.keyframe, f.timestamp_s)
    }
}

/// The frames between keyframes: held while their keyframe is in the window, finished
/// with their final pose when it leaves; counted where they got none.
#[derive(Debug)]
pub(super) struct FramePoses {
    /// Frames whose keyframe is still in the window, in time order.
    pending: Vec<FrameObservation>,
    /// Final poses of the frames whose keyframe left the window.
    finished: Vec<StampedPose>,
    /// Frames left without a pose (too few confident correspondences, or given up).
    unposed: usize,
    /// Frames whose motion check lost track on arrival.
    lost: usize,
    /// Two flow workers for the next keyframe's edges to the frames before it.
    workers: [FlowWorker; 2],
    /// Correspondence buffers of finished frames, for reuse.
    spare_cells: SparePool<Vec<Correspondence>>,
}

impl FramePoses {
    /// Frames of a tracker with `config` on a grid of `cells` cells.
    pub fn new(config: &TrackerConfig, cells: usize) -> Self {
        let keyframes = &config.keyframes;
        Self {
            // Frames wait until their keyframe leaves the window: room for a window of
            // keyframes as far apart as the gaps let them be (a still camera's), so that
            // the frame path does not grow it mid-run.
            pending: Vec::with_capacity(
                config.window.size * keyframes.max_gap.max(keyframes.still_gap).max(4),
            ),
            finished: Vec::new(),
            unposed: 0,
            lost: 0,
            workers: std::array::from_fn(|_| {
                let aligner = PatchAligner::new(AlignerConfig {
                    top_level: config.flow.levels - 1,
                    fill_radius: 0,
                    cell_stride: config.flow.motion_stride,
                    ..AlignerConfig::default()
                });
                FlowWorker::new(aligner, cells)
            }),
            spare_cells: SparePool::new(SPARE_CELLS),
        }
    }

    /// A correspondence buffer for the next frame (a spare one where there is one).
    pub fn take_cells(&mut self) -> Vec<Correspondence> {
        self.spare_cells.take_or_default()
    }

    /// `cells` back for reuse.
    pub fn give_cells(&mut self, cells: Vec<Correspondence>) {
        self.spare_cells.give(cells);
    }

    /// Drops the spare buffers idle for a while, keeping `margin` (see
    /// [`SparePool::trim`]).
    pub fn trim_spares(&mut self, margin: usize) {
        self.spare_cells.trim(margin);
    }

    /// The second edges align with `fine` and `coarse` Gauss–Newton iterations.
    pub fn set_flow_iterations(&mut self, fine: usize, coarse: usize) {
        for w in &mut self.workers {
            w.set_iterations(fine, coarse);
        }
    }

    /// Counts a frame left without a pose.
    pub fn count_unposed(&mut self) {
        self.unposed += 1;
    }

    /// Counts a frame whose motion check lost track.
    pub fn count_lost(&mut self) {
        self.lost += 1;
    }

    /// The newest held frame's pose relative to keyframe number `keyframe`, if it was
    /// measured against it and solved.
    pub fn last_relative_to(&self, keyframe: usize) -> Option<Se3> {
        self.pending
            .last()
            .filter(|f| f.keyframe == keyframe)
            .and_then(|f| f.relative)
    }

    /// Before a frame of keyframe number `keyframe` is held: when
    /// [`MAX_HELD_PYRAMIDS`] of them hold their pyramid already, the oldest gives it up
    /// (and, once solved, its correspondences too).
    pub fn make_room(&mut self, keyframe: usize, spare_pyramids: &mut SparePool<GrayPyramid>) {
        let mut holding = self
            .pending
            .iter_mut()
            .filter(|f| f.keyframe == keyframe && f.pyramid.is_some());
        if let (Some(oldest), MAX_HELD_PYRAMIDS..) = (holding.next(), 1 + holding.count())
            && let Some(p) = oldest.pyramid.take()
        {
            spare_pyramids.give(p);
            // Its pose, once solved, stays as it is (relative to the keyframe): its
            // correspondences go back too, so that a camera standing still holds a
            // bounded number of them.
            if oldest.relative.is_some() {
                self.spare_cells.give(std::mem::take(&mut oldest.cells));
            }
        }
    }

    /// Before the warm-up's solve, a frame of keyframe `number` about to be held: if
    /// [`MAX_UNPOSED_HELD`] of them hold correspondences already (a camera standing
    /// still from the start), the oldest is dropped and counted unposed, its buffers
    /// kept for reuse, so memory stays bounded however long it stands.
    pub fn cap_unposed(&mut self, number: usize, spare_pyramids: &mut SparePool<GrayPyramid>) {
        let mut held =
            self.pending.iter().enumerate().filter(|(_, f)| {
                f.keyframe == number && f.relative.is_none() && !f.cells.is_empty()
            });
        let (Some((oldest, _)), MAX_UNPOSED_HELD..) = (held.next(), 1 + held.count()) else {
            return;
        };
        let mut f = self.pending.remove(oldest);
        self.spare_cells.give(std::mem::take(&mut f.cells));
        if let Some(p) = f.pyramid.take() {
            spare_pyramids.give(p);
        }
        self.unposed += 1;
    }

    /// Holds `frame` until its keyframe leaves the window.
    pub fn hold(&mut self, frame: FrameObservation) {
        self.pending.push(frame);
    }

    /// Measures the second keyframe's edge to every frame that holds its pyramid and
    /// has a pose, where that keyframe exists: the next one, or with `at_end` (no more
    /// keyframes will come) the one before. The frames are split between two workers;
    /// each is solved again with both edges and its pyramid returns to the pool.
    pub fn bracket(
        &mut self,
        ctx: &PoseContext,
        at_end: bool,
        spare_pyramids: &mut SparePool<GrayPyramid>,
    ) -> Result<(), FlowError> {
        let result = self.measure_second_edges(ctx, at_end);
        for f in self.pending.iter_mut() {
            if f.second.is_none() || f.pyramid.is_none() {
                continue;
            }
            f.relative = ctx.interpolated(f).or(f.relative);
            ctx.solve(f, None);
            if let Some(p) = f.pyramid.take() {
                spare_pyramids.give(p);
            }
        }
        result
    }

    fn measure_second_edges(&mut self, ctx: &PoseContext, at_end: bool) -> Result<(), FlowError> {
        let window = ctx.window;
        let offset = window.retired.len();
        let n = window.graph.keyframes.len();
        // Frames grouped by their keyframes' window indices.
        let mut groups: Vec<FrameGroup> = Vec::new();
        for f in self.pending.iter_mut() {
            let Some(a) = window.index(f.keyframe) else {
                continue;
            };
            let second = if a + 1 < n {
                a + 1
            } else if at_end && a > 0 {
                a - 1
            } else {
                continue;
            };
            let (Some(relative), Some(_)) = (f.relative, f.pyramid.as_ref()) else {
                continue;
            };
            // Not the frame's own pose, which lags behind an orbiting camera
            // (docs/design-notes.md).
            let relative = match (ctx.interpolated(f), at_end) {
                (Some(r), _) => r,
                // After the last keyframe: measured and then solved from here (the
                // arrival cells that set its rate are re-measured next).
                (None, true) => {
                    let r = window
                        .extrapolated(f.keyframe, f.timestamp_s, &f.cells)
                        .unwrap_or(relative);
                    f.relative = Some(r);
                    r
                }
                (None, false) => relative,
            };
            let pose = relative * window.graph.keyframes[a].camera_from_world;
            let buffer = self.spare_cells.take_or_default();
            f.second = Some((offset + second, buffer));
            match groups.last_mut() {
                Some((first, b, g)) if (*first, *b) == (a, second) => g.push((pose, f)),
                _ => groups.push((a, second, vec![(pose, f)])),
            }
        }
        let (k, gw) = (window.graph.intrinsics, window.graph.width);
        let [w0, w1] = &mut self.workers;
        let view = |k: usize| {
            let kf = &window.graph.keyframes[k];
            (
                &kf.camera_from_world,
                &kf.disparity[..],
                &window.pyramids[k],
            )
        };
        for (a, b, group) in groups.iter_mut() {
            let (first, second) = (view(*a), view(*b));
            let half = group.len().div_ceil(2);
            let (left, right) = group.split_at_mut(half);
            let (x, y) = rayon::join(
                || w0.run_frames(&k, gw, first, second, left),
                || w1.run_frames(&k, gw, first, second, right),
            );
            x.and(y)?;
        }
        Ok(())
    }

    /// Solves every frame that has no pose yet (the warm-up's frames).
    pub fn solve_unsolved(&mut self, ctx: &PoseContext) {
        let mut previous: Option<(usize, Se3)> = None;
        for f in self.pending.iter_mut() {
            if f.relative.is_none() {
                let start = previous.filter(|p| p.0 == f.keyframe).map(|p| p.1);
                ctx.solve(f, start);
            }
            previous = f.relative.map(|r| (f.keyframe, r));
        }
    }

    /// Re-solves, finally, the frames measured against window keyframe `k` (about to
    /// leave; every older keyframe has left) and moves their poses into the finished
    /// trajectory.
    pub fn finish_of(
        &mut self,
        ctx: &PoseContext,
        k: usize,
        spare_pyramids: &mut SparePool<GrayPyramid>,
    ) {
        let window = ctx.window;
        let Some(kf) = window.graph.keyframes.get(k) else {
            return;
        };
        let (number, keyframe_pose) = (window.retired.len() + k, kf.camera_from_world);
        let split = self
            .pending
            .iter()
            .position(|f| f.keyframe != number)
            .unwrap_or(self.pending.len());
        for mut f in self.pending.drain(..split) {
            ctx.solve(&mut f, None);
            if let Some(p) = f.pyramid.take() {
                spare_pyramids.give(p);
            }
            match f.relative {
                Some(relative) => self
                    .finished
                    .push(stamped(f.timestamp_s, &(relative * keyframe_pose))),
                None => self.unposed += 1,
            }
            // (A frame that gave its correspondences up early has none to return.)
            let first = std::mem::take(&mut f.cells);
            let second = f.second.take().map(|(_, cells)| cells);
            for cells in std::iter::once(first).chain(second) {
                if cells.capacity() > 0 {
                    self.spare_cells.give(cells);
                }
            }
        }
    }

    /// The poses that will not change again — `window`'s retired keyframes and the
    /// frames finished with them — from `cursor` on, in time order; `cursor` moves past
    /// them.
    pub fn final_since(
        &self,
        window: &KeyframeWindow,
        cursor: &mut FinalCursor,
    ) -> Vec<StampedPose> {
        let retired = &window.retired;
        let keyframes = retired[cursor.keyframes.min(retired.len())..]
            .iter()
            .map(|(t, camera_from_world)| stamped(*t, camera_from_world));
        let frames = &self.finished[cursor.frames.min(self.finished.len())..];
        let mut poses: Vec<StampedPose> = keyframes.chain(frames.iter().copied()).collect();
        poses.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        *cursor = FinalCursor {
            keyframes: retired.len(),
            frames: self.finished.len(),
        };
        poses
    }

    /// The poses `window` may still move — its keyframes and the frames measured
    /// against them — in time order.
    pub fn live(&self, window: &KeyframeWindow) -> Vec<StampedPose> {
        let mut poses: Vec<StampedPose> = window
            .live_poses()
            .chain(self.pending.iter().filter_map(|f| pending_pose(window, f)))
            .collect();
        poses.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        poses
    }

    /// The pose of the newest frame (a keyframe's, or a frame's between keyframes once
    /// solved; the newest keyframe's when its own is not known).
    pub fn latest(&self, window: &KeyframeWindow) -> Option<StampedPose> {
        let newest = self.pending.last().and_then(|f| pending_pose(window, f));
        match (window.newest_pose(), newest) {
            (Some(k), Some(f)) if f.timestamp_s > k.timestamp_s => Some(f),
            (k, _) => k,
        }
    }

    /// Frames left without a pose.
    pub fn unposed(&self) -> usize {
        self.unposed
    }

    /// Frames whose motion check lost track.
    pub fn lost(&self) -> usize {
        self.lost
    }

    /// Frames between keyframes still holding correspondences (bounded per keyframe by
    /// [`MAX_UNPOSED_HELD`] before the warm-up, by the window after it), and pyramids
    /// (bounded per keyframe, see [`MAX_HELD_PYRAMIDS`]).
    pub fn held_buffers(&self) -> (usize, usize) {
        let cells = self.pending.iter().filter(|f| !f.cells.is_empty());
        let pyramids = self.pending.iter().filter(|f| f.pyramid.is_some());
        (cells.count(), pyramids.count())
    }
}

/// The current pose of a frame whose keyframe is in `window`, once solved.
fn pending_pose(window: &KeyframeWindow, f: &FrameObservation) -> Option<StampedPose> {
    let relative = f.relative?;
    let kf = &window.graph.keyframes[window.index(f.keyframe)?];
    Some(stamped(f.timestamp_s, &(relative * kf.camera_from_world)))
}
