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
//! `Tracker::extrapolated`). The frame's pose alone is solved against the
//! keyframes' fixed poses and disparities and the current intrinsics (Gauss–Newton
//! with LM damping, Huber-reweighted flow residuals) and kept *relative* to the first
//! keyframe, so every later BA correction of the keyframes carries the
//! frame with them. Solved when the frame arrives (after the warm-up; the warm-up's
//! frames right after its solve), again with both keyframes, and finally when its
//! keyframe leaves the window.

use super::Tracker;
use super::correspondence::{Correspondence, MIN_WEIGHT};
use super::frame_pose::{Anchor, solve_pose};
use super::refresh::{FlowWorker, reproject_cells};
use crate::flow::{FlowError, FlowField, FlowOperator, GrayPyramid};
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
/// The camera-to-world pose at `timestamp_s` of a `camera_from_world` estimate, as the
/// trajectory holds it.
pub(super) fn stamped(timestamp_s: f64, camera_from_world: &Se3) -> StampedPose {
    StampedPose {
        timestamp_s,
        world_from_camera: camera_from_world.inverse(),
    }
}

/// How far a reader of [`Tracker::final_poses_since`] has come: retired keyframes and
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

impl Tracker {
    /// The window index of keyframe number `keyframe`, if it is still in the window.
    pub(super) fn window_index(&self, keyframe: usize) -> Option<usize> {
        keyframe
            .checked_sub(self.retired.len())
            .filter(|&k| k < self.graph.keyframes.len())
    }

    /// Solves the pose of `frame` against its keyframe (which must be in the window)
    /// and the second one where that edge was measured and the keyframe is in the
    /// window, starting from its last solution, else from `previous` (relative to the
    /// same keyframe), else at the keyframe.
    pub(super) fn solve_frame(&self, frame: &mut FrameObservation, previous: Option<Se3>) {
        let Some(a) = self.window_index(frame.keyframe) else {
            return;
        };
        let kf = &self.graph.keyframes[a];
        let evidence = |k: usize| self.dynamic.of(k).filter(|_| self.config.ba.dynamic_cells);
        let first = Anchor {
            camera_from_world: kf.camera_from_world,
            disparity: &kf.disparity,
            cells: &frame.cells,
            evidence: evidence(a),
        };
        let mut anchors = [first; 2];
        let mut used = 1;
        if let Some((number, cells)) = &frame.second
            && let Some(b) = self.window_index(*number)
        {
            let kf = &self.graph.keyframes[b];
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
            &self.graph.intrinsics,
            self.graph.width,
            anchors,
            start * kf.camera_from_world,
            self.config.ba.frame_delta_px,
        ) {
            frame.relative = Some(pose * kf.camera_from_world.inverse());
        }
    }

    /// Measures the second keyframe's edge to every frame that holds its pyramid and
    /// has a pose, where that keyframe exists: the next one, or with `at_end` (no more
    /// keyframes will come) the one before. The frames are split between two workers;
    /// each is solved again with both edges and its pyramid returns to the pool.
    pub(super) fn bracket_frames(&mut self, at_end: bool) -> Result<(), FlowError> {
        let mut frames = std::mem::take(&mut self.pending_frames);
        let result = self.bracket(&mut frames, at_end);
        for f in frames.iter_mut() {
            if f.second.is_none() || f.pyramid.is_none() {
                continue;
            }
            f.relative = self.interpolated(f).or(f.relative);
            self.solve_frame(f, None);
            if let Some(p) = f.pyramid.take() {
                self.spare_pyramids.give(p);
            }
        }
        self.pending_frames = frames;
        result
    }

    fn bracket(&mut self, frames: &mut [FrameObservation], at_end: bool) -> Result<(), FlowError> {
        let offset = self.retired.len();
        let n = self.graph.keyframes.len();
        // Frames grouped by their keyframes' window indices.
        let mut groups: Vec<FrameGroup> = Vec::new();
        for f in frames.iter_mut() {
            let Some(a) = self.window_index(f.keyframe) else {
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
            let relative = match (self.interpolated(f), at_end) {
                (Some(r), _) => r,
                // After the last keyframe: measured and then solved from here (the
                // arrival cells that set its rate are re-measured next).
                (None, true) => {
                    let r = self.extrapolated(f).unwrap_or(relative);
                    f.relative = Some(r);
                    r
                }
                (None, false) => relative,
            };
            let pose = relative * self.graph.keyframes[a].camera_from_world;
            let buffer = self.spare_cells.take_or_default();
            f.second = Some((offset + second, buffer));
            match groups.last_mut() {
                Some((first, b, g)) if (*first, *b) == (a, second) => g.push((pose, f)),
                _ => groups.push((a, second, vec![(pose, f)])),
            }
        }
        let (k, gw) = (self.graph.intrinsics, self.graph.width);
        let [w0, w1] = &mut self.frame_workers;
        let view = |k: usize| {
            let kf = &self.graph.keyframes[k];
            (&kf.camera_from_world, &kf.disparity[..], &self.pyramids[k])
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
    pub(super) fn solve_unsolved_frames(&mut self) {
        let mut frames = std::mem::take(&mut self.pending_frames);
        let mut previous: Option<(usize, Se3)> = None;
        for f in frames.iter_mut() {
            if f.relative.is_none() {
                let start = previous.filter(|p| p.0 == f.keyframe).map(|p| p.1);
                self.solve_frame(f, start);
            }
            previous = f.relative.map(|r| (f.keyframe, r));
        }
        self.pending_frames = frames;
    }

    /// Re-solves, finally, the frames measured against window keyframe `k` (about to
    /// leave; every older keyframe has left) and moves their poses into the finished
    /// trajectory.
    pub(super) fn finish_frames_of(&mut self, k: usize) {
        let Some(kf) = self.graph.keyframes.get(k) else {
            return;
        };
        let (number, keyframe_pose) = (self.retired.len() + k, kf.camera_from_world);
        let split = self
            .pending_frames
            .iter()
            .position(|f| f.keyframe != number)
            .unwrap_or(self.pending_frames.len());
        let mut done: Vec<FrameObservation> = self.pending_frames.drain(..split).collect();
        for f in done.iter_mut() {
            self.solve_frame(f, None);
            if let Some(p) = f.pyramid.take() {
                self.spare_pyramids.give(p);
            }
            match f.relative {
                Some(relative) => self
                    .finished_frames
                    .push(stamped(f.timestamp_s, &(relative * keyframe_pose))),
                None => self.unposed_frames += 1,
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

    /// The pose of every frame so far that has one (keyframes and the frames between
    /// them), `world_from_camera`, in time order. Frames whose pose could not be
    /// solved are left out and counted ([`Self::unposed_frames`]).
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
        let keyframes = self.retired[cursor.keyframes.min(self.retired.len())..]
            .iter()
            .map(|(t, camera_from_world)| stamped(*t, camera_from_world));
        let frames = &self.finished_frames[cursor.frames.min(self.finished_frames.len())..];
        let mut poses: Vec<StampedPose> = keyframes.chain(frames.iter().copied()).collect();
        poses.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        *cursor = FinalCursor {
            keyframes: self.retired.len(),
            frames: self.finished_frames.len(),
        };
        poses
    }

    /// The poses the window may still move — its keyframes and the frames measured
    /// against them — in time order.
    pub fn live_poses(&self) -> Vec<StampedPose> {
        let keyframes = self.timestamps.iter().zip(&self.graph.keyframes);
        let mut poses: Vec<StampedPose> = keyframes
            .map(|(&t, kf)| stamped(t, &kf.camera_from_world))
            .chain(
                self.pending_frames
                    .iter()
                    .filter_map(|f| self.pending_pose(f)),
            )
            .collect();
        poses.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        poses
    }

    /// The pose of the newest frame (a keyframe's, or a frame's between keyframes once
    /// solved; the newest keyframe's when its own is not known).
    pub fn latest_pose(&self) -> Option<StampedPose> {
        let newest = match (self.graph.keyframes.last(), self.timestamps.last()) {
            (Some(kf), Some(&t)) => Some(stamped(t, &kf.camera_from_world)),
            _ => self.retired.last().map(|(t, pose)| stamped(*t, pose)),
        };
        match (
            newest,
            self.pending_frames
                .last()
                .and_then(|f| self.pending_pose(f)),
        ) {
            (Some(k), Some(f)) if f.timestamp_s > k.timestamp_s => Some(f),
            (k, _) => k,
        }
    }

    /// The current pose of a frame whose keyframe is in the window, once solved.
    fn pending_pose(&self, f: &FrameObservation) -> Option<StampedPose> {
        let relative = f.relative?;
        let kf = &self.graph.keyframes[self.window_index(f.keyframe)?];
        Some(stamped(f.timestamp_s, &(relative * kf.camera_from_world)))
    }

    /// Frames between keyframes whose pose could not be solved (too few confident
    /// correspondences), left out of [`Self::trajectory`].
    pub fn unposed_frames(&self) -> usize {
        self.unposed_frames
    }

    /// Frames between keyframes still holding correspondences (bounded per keyframe by
    /// [`MAX_UNPOSED_HELD`] before the warm-up, by the window after it), and pyramids
    /// (bounded per keyframe, see [`MAX_HELD_PYRAMIDS`]).
    pub fn held_frame_buffers(&self) -> (usize, usize) {
        let cells = self.pending_frames.iter().filter(|f| !f.cells.is_empty());
        let pyramids = self.pending_frames.iter().filter(|f| f.pyramid.is_some());
        (cells.count(), pyramids.count())
    }
}
