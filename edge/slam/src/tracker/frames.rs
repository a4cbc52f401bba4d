//! Poses of the frames between keyframes (the full-rate trajectory).
//!
//! A non-keyframe keeps the correspondences its motion check found against the last
//! keyframe (the confident cells of the strided flow from the identity prior). Its pose
//! alone is solved against that keyframe's fixed disparities and the current
//! intrinsics (Gauss–Newton with LM damping, Huber-reweighted flow residuals) and kept
//! *relative* to the keyframe, so every later BA correction of the keyframe carries the
//! frame with it. Solved once when the frame arrives (after the warm-up; the warm-up's
//! frames right after its solve) and again, finally, when its keyframe leaves the
//! window with its final disparities.

use super::Tracker;
use crate::ba::project::{EdgeFrame, reproject_point, reproject_with_jacobians};
use crate::flow::FlowField;
use crate::kernel::huber_weight;
use nalgebra::{Matrix6, Vector6};
use rvipe_calib::{Pinhole, Se3, StampedPose};

/// Minimum depth (map units × disparity) a reprojected point must keep in front of the
/// frame.
const MIN_DEPTH: f64 = 0.05;
/// Gauss–Newton iterations per frame solve.
const ITERATIONS: usize = 10;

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

/// A frame that did not become a keyframe.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct FrameObservation {
    pub timestamp_s: f64,
    /// The keyframe it was measured against, by its number (0: the first keyframe).
    pub keyframe: usize,
    pub cells: Vec<Correspondence>,
    /// `camera_frame_from_camera_keyframe`, once solved.
    pub relative: Option<Se3>,
}

impl FrameObservation {
    /// The confident cells (both axes above `min_weight`) of `field`.
    pub fn from_field(
        timestamp_s: f64,
        keyframe: usize,
        field: &FlowField,
        min_weight: f32,
    ) -> Self {
        let cells = field
            .target
            .iter()
            .zip(&field.weight)
            .enumerate()
            .filter(|(_, (_, w))| w[0].min(w[1]) > min_weight)
            .map(|(u, (t, w))| Correspondence {
                cell: u as u32,
                target: *t,
                weight: *w,
            })
            .collect();
        Self {
            timestamp_s,
            keyframe,
            cells,
            relative: None,
        }
    }
}

/// The weighted, Huber-reweighted squared flow error of `relative` and its normal
/// equations (`H`, `g` with the step `H⁻¹g`); `None` when too few cells project.
fn linearize(
    k: &Pinhole,
    grid_width: usize,
    disparity: &[f64],
    cells: &[Correspondence],
    relative: &Se3,
    delta_px: f64,
) -> Option<(f64, Matrix6<f64>, Vector6<f64>)> {
    let frame = EdgeFrame::new(relative);
    let (mut h, mut g, mut energy, mut used) = (Matrix6::zeros(), Vector6::zeros(), 0.0, 0);
    for c in cells {
        let u = c.cell as usize;
        let Some(&d) = disparity.get(u) else { continue };
        let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
        let Some(p) = reproject_with_jacobians(k, &frame, x, y, d, MIN_DEPTH) else {
            continue;
        };
        let r = [
            f64::from(c.target[0]) - p.mu[0],
            f64::from(c.target[1]) - p.mu[1],
        ];
        let robust = huber_weight(r[0].hypot(r[1]), delta_px);
        for axis in 0..2 {
            let w = robust * f64::from(c.weight[axis]);
            let j = Vector6::from_row_slice(&p.jj[axis]);
            h += w * j * j.transpose();
            g += w * r[axis] * j;
            energy += w * r[axis] * r[axis];
        }
        used += 1;
    }
    (used >= 12).then_some((energy, h, g))
}

/// The energy of `relative` with the same robust weights as [`linearize`].
fn energy(
    k: &Pinhole,
    grid_width: usize,
    disparity: &[f64],
    cells: &[Correspondence],
    relative: &Se3,
    delta_px: f64,
) -> f64 {
    let frame = EdgeFrame::new(relative);
    let mut e = 0.0;
    for c in cells {
        let u = c.cell as usize;
        let Some(&d) = disparity.get(u) else { continue };
        let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
        let Some(mu) = reproject_point(k, &frame, x, y, d, MIN_DEPTH) else {
            // A point that leaves the frame costs what an outlier costs.
            e += 4.0 * delta_px * delta_px;
            continue;
        };
        let r = [
            f64::from(c.target[0]) - mu[0],
            f64::from(c.target[1]) - mu[1],
        ];
        let robust = huber_weight(r[0].hypot(r[1]), delta_px);
        e += robust * (f64::from(c.weight[0]) * r[0] * r[0] + f64::from(c.weight[1]) * r[1] * r[1]);
    }
    e
}

/// Solves `camera_frame_from_camera_keyframe` from `start`: the correspondences of the
/// keyframe's cells (disparity per cell, grid intrinsics `k`) in the frame. `None`
/// when too few cells give a constraint.
pub(super) fn solve_relative_pose(
    k: &Pinhole,
    grid_width: usize,
    disparity: &[f64],
    cells: &[Correspondence],
    start: Se3,
    delta_px: f64,
) -> Option<Se3> {
    let mut pose = start;
    let mut lambda = 1e-4;
    for _ in 0..ITERATIONS {
        let (e0, h, g) = linearize(k, grid_width, disparity, cells, &pose, delta_px)?;
        let mut accepted = false;
        for _ in 0..6 {
            let mut damped = h;
            for i in 0..6 {
                damped[(i, i)] += lambda * (h[(i, i)] + 1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = Se3::exp(&step) * pose;
            if energy(k, grid_width, disparity, cells, &candidate, delta_px) <= e0 {
                pose = candidate;
                lambda = (lambda * 0.3).max(1e-7);
                accepted = true;
                if step.norm() < 1e-8 {
                    return Some(pose);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    pose.translation
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite())
        .then_some(pose)
}

impl Tracker {
    /// The window index of keyframe number `keyframe`, if it is still in the window.
    fn window_index(&self, keyframe: usize) -> Option<usize> {
        keyframe
            .checked_sub(self.retired.len())
            .filter(|&k| k < self.graph.keyframes.len())
    }

    /// Solves the pose of `frame` against its keyframe (which must be in the window),
    /// starting from its last solution, else from the previous frame's.
    pub(super) fn solve_frame(&self, frame: &mut FrameObservation, previous: Option<Se3>) {
        let Some(k) = self.window_index(frame.keyframe) else {
            return;
        };
        let kf = &self.graph.keyframes[k];
        let start = frame.relative.or(previous).unwrap_or_else(Se3::identity);
        if let Some(pose) = solve_relative_pose(
            &self.graph.intrinsics,
            self.graph.width,
            &kf.disparity,
            &frame.cells,
            start,
            self.config.frame_delta_px,
        ) {
            frame.relative = Some(pose);
        }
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
            match f.relative {
                Some(relative) => self.finished_frames.push(StampedPose {
                    timestamp_s: f.timestamp_s,
                    world_from_camera: (relative * keyframe_pose).inverse(),
                }),
                None => self.unposed_frames += 1,
            }
        }
    }

    /// The pose of every frame so far that has one (keyframes and the frames between
    /// them), `world_from_camera`, in time order. Frames whose pose could not be
    /// solved are left out and counted ([`Self::unposed_frames`]).
    pub fn trajectory(&self) -> Vec<StampedPose> {
        let mut all = self.keyframe_trajectory();
        all.extend_from_slice(&self.finished_frames);
        all.extend(
            self.pending_frames
                .iter()
                .filter_map(|f| self.pending_pose(f)),
        );
        all.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
        all
    }

    /// The pose of the newest frame (a keyframe's, or a frame's between keyframes once
    /// solved; the newest keyframe's when its own is not known).
    pub fn latest_pose(&self) -> Option<StampedPose> {
        let newest = match (self.graph.keyframes.last(), self.timestamps.last()) {
            (Some(kf), Some(&t)) => Some(StampedPose {
                timestamp_s: t,
                world_from_camera: kf.camera_from_world.inverse(),
            }),
            _ => self.retired.last().map(|&(t, pose)| StampedPose {
                timestamp_s: t,
                world_from_camera: pose.inverse(),
            }),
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
        Some(StampedPose {
            timestamp_s: f.timestamp_s,
            world_from_camera: (relative * kf.camera_from_world).inverse(),
        })
    }

    /// Frames between keyframes whose pose could not be solved (too few confident
    /// correspondences), left out of [`Self::trajectory`].
    pub fn unposed_frames(&self) -> usize {
        self.unposed_frames
    }
}
