//! Poses of the frames between keyframes (the full-rate trajectory).
//!
//! A non-keyframe is linked to its two nearest keyframes by edges from them: the last
//! keyframe before it (the confident cells its motion check found, from the identity
//! prior) and the next keyframe once that exists (flow with the forward–backward check
//! from the reprojection under the pose interpolated in time between the two
//! keyframes; the frame's pyramid is held until then). The frames after the last keyframe of a sequence take the keyframe
//! before their own as the second one instead. The frame's pose alone is solved
//! against the keyframes' fixed poses and disparities and the current intrinsics
//! (Gauss–Newton with LM damping, Huber-reweighted flow residuals) and kept *relative*
//! to the first keyframe, so every later BA correction of the keyframes carries the
//! frame with them. Solved when the frame arrives (after the warm-up; the warm-up's
//! frames right after its solve), again with both keyframes, and finally when its
//! keyframe leaves the window.

use super::Tracker;
use super::refresh::{FlowWorker, reproject_cells};
use crate::ba::project::{EdgeFrame, reproject_point, reproject_with_jacobians};
use crate::flow::{FlowError, FlowField, FlowOperator, GrayPyramid};
use crate::kernel::huber_weight;
use nalgebra::{Matrix6, Vector6};
use rvipe_calib::{Pinhole, Se3, StampedPose};

/// Minimum depth (map units × disparity) a reprojected point must keep in front of the
/// frame.
const MIN_DEPTH: f64 = 0.05;
/// Gauss–Newton iterations per frame solve.
const ITERATIONS: usize = 10;
/// Frames at most per keyframe that hold their pyramid for the second edge. When more
/// come (a slow camera), the oldest held frame, the nearest to its keyframe, gives its
/// pyramid up and keeps only the first edge; after the warm-up, its pose is final then
/// (relative to its keyframe) and its correspondences go back to the pool as well.
pub(super) const MAX_HELD_PYRAMIDS: usize = 16;
/// Frames per keyframe that keep their correspondences before the warm-up's solve has
/// posed anything (about 25 MB at 640×480); past it the oldest is given up, unposed.
pub const MAX_UNPOSED_HELD: usize = 256;
/// Confidence both axes of a correspondence must exceed to be kept.
pub(super) const MIN_WEIGHT: f32 = 0.5;
/// Fewest confident cells a frame's pose is solved from, and that a frame needs to
/// become a keyframe.
pub(super) const MIN_CELLS: usize = 12;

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

/// One keyframe's fixed state as a frame's pose solve sees it.
#[derive(Debug, Clone, Copy)]
struct Anchor<'a> {
    camera_from_world: Se3,
    disparity: &'a [f64],
    cells: &'a [Correspondence],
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

/// Calls `visit` with each anchor's frame-from-keyframe transform and every
/// correspondence whose cell has a disparity, as `(x, y, d, correspondence)`.
fn for_each_cell(
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    mut visit: impl FnMut(&EdgeFrame, f64, f64, f64, &Correspondence),
) {
    for a in anchors {
        let frame = EdgeFrame::new(&(*camera_from_world * a.camera_from_world.inverse()));
        for c in a.cells {
            let u = c.cell as usize;
            if let Some(&d) = a.disparity.get(u) {
                let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
                visit(&frame, x, y, d, c);
            }
        }
    }
}

/// The residual `target − μ` of `c` and its Huber weight.
fn residual(c: &Correspondence, mu: [f64; 2], delta_px: f64) -> ([f64; 2], f64) {
    let r = [
        f64::from(c.target[0]) - mu[0],
        f64::from(c.target[1]) - mu[1],
    ];
    (r, huber_weight(r[0].hypot(r[1]), delta_px))
}

/// The weighted, Huber-reweighted squared flow error of the frame pose
/// `camera_from_world` and its normal equations (`H`, `g` with the step `H⁻¹g`, left
/// perturbation); `None` when too few cells project.
fn linearize(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    delta_px: f64,
) -> Option<(f64, Matrix6<f64>, Vector6<f64>)> {
    let (mut h, mut g, mut energy, mut used) = (Matrix6::zeros(), Vector6::zeros(), 0.0, 0);
    for_each_cell(
        grid_width,
        anchors,
        camera_from_world,
        |frame: &EdgeFrame, x, y, d, c: &Correspondence| {
            let Some(p) = reproject_with_jacobians(k, frame, x, y, d, MIN_DEPTH) else {
                return;
            };
            let (r, robust) = residual(c, p.mu, delta_px);
            for ((r, jacobian), weight) in r.iter().zip(&p.jj).zip(c.weight) {
                let w = robust * f64::from(weight);
                let j = Vector6::from_row_slice(jacobian);
                h += w * j * j.transpose();
                g += w * r * j;
                energy += w * r * r;
            }
            used += 1;
        },
    );
    (used >= MIN_CELLS).then_some((energy, h, g))
}

/// The energy of `camera_from_world` with the same robust weights as [`linearize`].
fn energy(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    delta_px: f64,
) -> f64 {
    let mut e = 0.0;
    for_each_cell(
        grid_width,
        anchors,
        camera_from_world,
        |frame: &EdgeFrame, x, y, d, c: &Correspondence| {
            let Some(mu) = reproject_point(k, frame, x, y, d, MIN_DEPTH) else {
                // A point that leaves the frame costs what an outlier costs.
                e += 4.0 * delta_px * delta_px;
                return;
            };
            let (r, robust) = residual(c, mu, delta_px);
            e += robust
                * (f64::from(c.weight[0]) * r[0] * r[0] + f64::from(c.weight[1]) * r[1] * r[1]);
        },
    );
    e
}

/// Solves a frame's `camera_from_world` from `start` against the fixed keyframes in
/// `anchors` (grid intrinsics `k`). `None` when too few cells give a constraint.
fn solve_pose(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    start: Se3,
    delta_px: f64,
) -> Option<Se3> {
    let mut pose = start;
    let mut lambda = 1e-4;
    for _ in 0..ITERATIONS {
        let (e0, h, g) = linearize(k, grid_width, anchors, &pose, delta_px)?;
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
            if energy(k, grid_width, anchors, &candidate, delta_px) <= e0 {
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
        let first = Anchor {
            camera_from_world: kf.camera_from_world,
            disparity: &kf.disparity,
            cells: &frame.cells,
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
            self.config.frame_delta_px,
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
                self.spare_pyramids.push(p);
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
            // Not the frame's own pose, which lags on walking_halfsphere's orbit (300
            // frames, ARK: 1.98 cm from it, 1.64 cm from the interpolated one).
            let relative = self.interpolated(f).unwrap_or(relative);
            let pose = relative * self.graph.keyframes[a].camera_from_world;
            let buffer = self.spare_cells.pop().unwrap_or_default();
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
                self.spare_pyramids.push(p);
            }
            match f.relative {
                Some(relative) => self.finished_frames.push(StampedPose {
                    timestamp_s: f.timestamp_s,
                    world_from_camera: (relative * keyframe_pose).inverse(),
                }),
                None => self.unposed_frames += 1,
            }
            // (A frame that gave its correspondences up early has none to return.)
            let first = std::mem::take(&mut f.cells);
            let second = f.second.take().map(|(_, cells)| cells);
            for cells in std::iter::once(first).chain(second) {
                if cells.capacity() > 0 {
                    self.spare_cells.push(cells);
                }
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

    /// Frames reported [`TrackingState::Lost`](super::TrackingState::Lost) on arrival
    /// (after the warm-up). The next keyframe's flow may still give one a pose; those it
    /// cannot are in [`Self::unposed_frames`] too.
    pub fn lost_frames(&self) -> usize {
        self.lost_frames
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Correspondences of a 40×30 grid with disparities 0.2–0.7 seen from `truth`
    /// (`camera_from_world` of the frame; the keyframe at the identity); every 5th one
    /// moved 6 px away when `outliers`.
    fn cells(k: &Pinhole, disparity: &[f64], truth: &Se3, outliers: bool) -> Vec<Correspondence> {
        let frame = EdgeFrame::new(truth);
        (0..disparity.len())
            .filter_map(|u| {
                let (x, y) = ((u % 40) as f64, (u / 40) as f64);
                let mu = reproject_point(k, &frame, x, y, disparity[u], 0.0)?;
                let off = if outliers && u % 5 == 0 { 6.0 } else { 0.0 };
                Some(Correspondence {
                    cell: u as u32,
                    target: [(mu[0] + off) as f32, mu[1] as f32],
                    weight: [1.0, 1.0],
                })
            })
            .collect()
    }

    #[test]
    fn a_frame_pose_is_recovered_from_its_keyframes_correspondences() {
        let k = Pinhole::new(35.0, 35.0, 19.5, 14.5);
        let disparity: Vec<f64> = (0..1200)
            .map(|u| 0.2 + 0.5 * ((u * 37) % 101) as f64 / 100.0)
            .collect();
        let truth = Se3::exp(&Vector6::new(0.05, -0.03, 0.08, 0.02, -0.03, 0.01));
        for outliers in [false, true] {
            let c = cells(&k, &disparity, &truth, outliers);
            let anchors = [Anchor {
                camera_from_world: Se3::identity(),
                disparity: &disparity,
                cells: &c,
            }];
            let pose = solve_pose(&k, 40, &anchors, Se3::identity(), 0.05).unwrap();
            let error = (pose * truth.inverse()).log().norm();
            // f32 targets: ~1e-6 px; outliers are held off by the Huber weights.
            let bound = if outliers { 1e-3 } else { 1e-5 };
            assert!(error < bound, "outliers {outliers}: error {error}");
        }
        // Too few cells: no pose.
        let c = cells(&k, &disparity, &truth, false);
        let few = [Anchor {
            camera_from_world: Se3::identity(),
            disparity: &disparity,
            cells: &c[..5],
        }];
        assert!(solve_pose(&k, 40, &few, Se3::identity(), 0.05).is_none());
    }
}
