//! The frame path, apart from the keyframe work.
//!
//! Each frame is first *measured* against the newest keyframe ([`FrameFront::measure`]:
//! the motion check from the identity prior, the mean flow, and after the warm-up the
//! frame's pose against that keyframe alone) and then *committed* to the tracker
//! ([`Tracker::commit`](crate::tracker::Tracker::commit)): held for the full-rate trajectory, or made a keyframe, which
//! runs the flow refresh and BA. [`Tracker::process`](crate::tracker::Tracker::process) does both in turn. A caller that
//! wants a pose per frame without waiting for the keyframe work measures on its own
//! thread against a [`KeyframeSnapshot`] and commits on another: frames measured
//! against a keyframe that is no longer the newest when they are committed stay frames
//! (their edge is to that keyframe; the next keyframe's edge comes as for any frame).

use super::config::{KeyframeConfig, TrackerConfig};
use super::correspondence::{Correspondence, MIN_CELLS, MIN_WEIGHT};
use super::error::TrackError;
use super::frame_pose::{Anchor, solve_pose};
use super::frames::FrameObservation;
use super::state::{FrameResult, TrackingState};
use crate::ba::Graph;
use crate::flow::{AlignerConfig, FlowField, FlowOperator, GrayPyramid, PatchAligner};
use rvipe_calib::{Pinhole, Se3};

/// What a frame is measured against: the newest keyframe, copied out of the tracker.
#[derive(Debug, Clone)]
pub struct KeyframeSnapshot {
    /// Keyframe number (0: the first keyframe).
    pub number: usize,
    /// Its pyramid.
    pub pyramid: GrayPyramid,
    /// Its pose when copied.
    pub camera_from_world: Se3,
    /// Its disparity per grid cell when copied.
    pub disparity: Vec<f64>,
    /// The intrinsics at grid resolution when copied.
    pub intrinsics: Pinhole,
    /// Cells per grid row.
    pub grid_width: usize,
    /// Whether the warm-up solve had run (before it, frames get no pose).
    pub initialised: bool,
}

/// The borrowed form of a snapshot.
#[derive(Debug, Clone, Copy)]
pub(super) struct LastKeyframe<'a> {
    pub number: usize,
    pub pyramid: &'a GrayPyramid,
    pub camera_from_world: Se3,
    pub disparity: &'a [f64],
    pub intrinsics: Pinhole,
    pub grid_width: usize,
    pub initialised: bool,
}

impl KeyframeSnapshot {
    fn view(&self) -> LastKeyframe<'_> {
        LastKeyframe {
            number: self.number,
            pyramid: &self.pyramid,
            camera_from_world: self.camera_from_world,
            disparity: &self.disparity,
            intrinsics: self.intrinsics,
            grid_width: self.grid_width,
            initialised: self.initialised,
        }
    }
}

/// The buffers one frame takes through the tracker: its pyramid (build it with
/// [`FrameBuffers::pyramid_mut`]) and its correspondences. [`Tracker::commit`](crate::tracker::Tracker::commit) hands a
/// set back for the next frame, so that nothing is allocated per frame.
#[derive(Debug, Default)]
pub struct FrameBuffers {
    pub(super) pyramid: GrayPyramid,
    pub(super) cells: Vec<Correspondence>,
}

impl FrameBuffers {
    /// Buffers around a pyramid (to build the next frame into).
    pub fn from_pyramid(pyramid: GrayPyramid) -> Self {
        Self {
            pyramid,
            cells: Vec::new(),
        }
    }

    /// The pyramid, to build the next frame into.
    pub fn pyramid_mut(&mut self) -> &mut GrayPyramid {
        &mut self.pyramid
    }
}

/// A frame measured against a keyframe, to be committed with [`Tracker::commit`](crate::tracker::Tracker::commit).
#[derive(Debug)]
pub struct Measurement {
    pub(super) frame: FrameObservation,
    /// The first frame of a stream: the first keyframe, nothing measured.
    pub(super) first: bool,
    pub(super) keyframe: bool,
    pub(super) mean_flow: f32,
    pub(super) count: usize,
    pub(super) state: TrackingState,
    pub(super) keyframe_pose: Se3,
}

impl Measurement {
    /// What the frame path says of the frame: whether it will become a keyframe when
    /// committed, its mean flow, confident cells and tracking state.
    pub fn result(&self) -> FrameResult {
        FrameResult {
            keyframe: self.keyframe,
            mean_flow: self.mean_flow,
            confident_cells: self.count,
            state: self.state,
        }
    }

    /// The frame's `world_from_camera` against the keyframe as it was measured (the
    /// committed trajectory refines it), once the warm-up is done and the pose solved.
    pub fn world_from_camera(&self) -> Option<Se3> {
        let relative = self.frame.relative?;
        Some((relative * self.keyframe_pose).inverse())
    }

    /// The frame's timestamp, seconds.
    pub fn timestamp_s(&self) -> f64 {
        self.frame.timestamp_s
    }

    /// Takes the frame's pyramid out (not from a keyframe proposal or a first frame):
    /// committed without it, the frame keeps only its edge from the keyframe it was
    /// measured against (no second edge from the next one), as a frame past
    /// `MAX_HELD_PYRAMIDS` does. For a caller that queues many frames.
    pub fn release_pyramid(&mut self) -> Option<GrayPyramid> {
        if self.keyframe {
            return None;
        }
        self.frame.pyramid.take()
    }
}

/// The per-frame motion check and pose solve against the newest keyframe.
#[derive(Debug)]
pub struct FrameFront {
    /// A cheaper aligner than the keyframe edges' (no forward–backward, no fill).
    motion: PatchAligner,
    field: FlowField,
    prior: Vec<[f32; 2]>,
    /// The last frame's pose relative to its keyframe (by number), to start the next.
    previous: Option<(usize, Se3)>,
    /// The keyframe number a keyframe was last proposed against (a frame measured
    /// against it later stays a frame).
    proposed: Option<usize>,
    /// When a frame becomes a keyframe (the tracker's `keyframes` section).
    keyframes: KeyframeConfig,
    /// The keyframe number the last frame was measured against and how many frames
    /// have been measured against it.
    since: Option<(usize, usize)>,
    frame_delta_px: f64,
    /// What [`Self::measure`] measures against: the newest committed keyframe, or the
    /// newest proposal queued after it.
    keyframe: Option<KeyframeSnapshot>,
    /// The proposals queued after the newest committed keyframe: number and pose
    /// relative to the one before (`camera_k_from_camera_k-1`; none when measured
    /// before the warm-up solve).
    chain: Vec<(usize, Option<Se3>)>,
    started: bool,
}

impl FrameFront {
    /// A frame path with the tracker's parameters.
    pub fn new(config: &TrackerConfig) -> Self {
        Self {
            motion: PatchAligner::new(AlignerConfig {
                top_level: config.flow.levels - 1,
                forward_backward: false,
                fill_radius: 0,
                cell_stride: config.flow.motion_stride,
                ..AlignerConfig::default()
            }),
            field: FlowField::default(),
            prior: Vec::new(),
            previous: None,
            proposed: None,
            keyframes: config.keyframes,
            since: None,
            frame_delta_px: config.ba.frame_delta_px,
            keyframe: None,
            chain: Vec::new(),
            started: false,
        }
    }

    /// Whether the first frame was measured but no keyframe has come back from the
    /// tracker yet (the caller waits for the first [`Self::adopt`]).
    pub fn needs_keyframe(&self) -> bool {
        self.started && self.keyframe.is_none()
    }

    /// What frames are measured against now.
    pub fn keyframe(&self) -> Option<&KeyframeSnapshot> {
        self.keyframe.as_ref()
    }

    /// Measures the frame in `buffers` against the newest keyframe ([`Self::first`]
    /// for the first frame of a stream).
    pub fn measure(
        &mut self,
        buffers: FrameBuffers,
        timestamp_s: f64,
    ) -> Result<Measurement, TrackError> {
        match self.keyframe.take() {
            None if !self.started => Ok(self.first(buffers, timestamp_s)),
            None => Err(TrackError::NoKeyframe),
            Some(kf) => {
                let m = self.measure_against(kf.view(), buffers, timestamp_s);
                self.keyframe = Some(kf);
                m
            }
        }
    }

    /// `m` (measured by [`Self::measure`]) was queued for [`Tracker::commit`](crate::tracker::Tracker::commit): if it
    /// proposes a keyframe, the frames after it are measured against it (its pyramid,
    /// its measured pose, the last keyframe's disparity, as the tracker starts a new
    /// keyframe) until the committed keyframe comes back ([`Self::adopt`]). Tracking
    /// goes on however long the keyframe work takes, and the frames are the new
    /// keyframe's when committed.
    pub fn accept(&mut self, m: &Measurement) {
        let (Some(kf), Some(pyramid)) = (self.keyframe.as_mut(), m.frame.pyramid.as_ref()) else {
            return;
        };
        if !m.keyframe || m.first || m.frame.keyframe != kf.number {
            return;
        }
        kf.number += 1;
        kf.pyramid.clone_from(pyramid);
        if let Some(r) = m.frame.relative {
            kf.camera_from_world = r * kf.camera_from_world;
        }
        self.chain.push((kf.number, m.frame.relative));
    }

    /// A keyframe the tracker committed ([`Tracker::keyframe_snapshot`](crate::tracker::Tracker::keyframe_snapshot)). Proposals
    /// queued after it stay what frames are measured against, re-anchored on its pose,
    /// disparity and intrinsics; where one of them was measured before the warm-up
    /// solve (no pose to chain), frames get no pose until the tracker catches up.
    pub fn adopt(&mut self, committed: KeyframeSnapshot) {
        self.chain.retain(|(n, _)| *n > committed.number);
        match self.keyframe.as_mut() {
            Some(kf) if kf.number > committed.number => {
                let pose = self
                    .chain
                    .iter()
                    .try_fold(committed.camera_from_world, |pose, (_, r)| {
                        Some((*r)? * pose)
                    });
                kf.camera_from_world = pose.unwrap_or(committed.camera_from_world);
                kf.initialised = committed.initialised && pose.is_some();
                kf.disparity.clone_from(&committed.disparity);
                kf.intrinsics = committed.intrinsics;
            }
            _ => {
                self.chain.clear();
                self.keyframe = Some(committed);
            }
        }
    }

    /// The first frame of a stream, in `buffers`: it becomes the first keyframe.
    pub fn first(&mut self, buffers: FrameBuffers, timestamp_s: f64) -> Measurement {
        self.started = true;
        let mut frame =
            FrameObservation::from_field(timestamp_s, 0, &FlowField::default(), buffers.cells);
        frame.pyramid = Some(buffers.pyramid);
        Measurement {
            frame,
            first: true,
            keyframe: true,
            mean_flow: 0.0,
            count: 0,
            state: TrackingState::Initialising,
            keyframe_pose: Se3::identity(),
        }
    }

    /// Takes back the keyframe proposal of `m`, which was not committed (the next
    /// frame measured against the same keyframe may propose again).
    pub fn withdraw(&mut self, m: &Measurement) {
        if m.keyframe && !m.first {
            self.proposed = None;
        }
    }

    /// Makes `m`'s keyframe proposal a plain frame, committed as one, when `limit`
    /// proposals are already accepted ([`Self::accept`]) and not yet back
    /// ([`Self::adopt`]), unless its mean flow reached `max_flow_factor` ×
    /// `keyframes.flow`; returns whether it did (the next frame may propose again).
    pub fn defer_if_busy(
        &mut self,
        m: &mut Measurement,
        limit: usize,
        max_flow_factor: f32,
    ) -> bool {
        let busy = self.chain.len() >= limit;
        let defer =
            m.keyframe && !m.first && busy && m.mean_flow < max_flow_factor * self.keyframes.flow;
        if defer {
            self.proposed = None;
            m.keyframe = false;
        }
        defer
    }

    pub(super) fn measure_against(
        &mut self,
        kf: LastKeyframe,
        buffers: FrameBuffers,
        timestamp_s: f64,
    ) -> Result<Measurement, TrackError> {
        let gw = kf.grid_width;
        self.prior.resize(kf.disparity.len(), [0.0; 2]);
        for (u, p) in self.prior.iter_mut().enumerate() {
            *p = [(u % gw) as f32, (u / gw) as f32];
        }
        self.motion
            .flow(kf.pyramid, &buffers.pyramid, &self.prior, &mut self.field)?;
        let (mut sum, mut count) = (0f32, 0usize);
        for (u, (t, w)) in self.field.target.iter().zip(&self.field.weight).enumerate() {
            if w[0].min(w[1]) > MIN_WEIGHT {
                sum += (t[0] - (u % gw) as f32).hypot(t[1] - (u / gw) as f32);
                count += 1;
            }
        }
        let mean_flow = if count > 0 { sum / count as f32 } else { 0.0 };
        let mut frame =
            FrameObservation::from_field(timestamp_s, kf.number, &self.field, buffers.cells);
        // The frame's own pose against the keyframe (once the warm-up is done).
        let state = if kf.initialised {
            if count >= MIN_CELLS {
                let anchor = Anchor {
                    camera_from_world: kf.camera_from_world,
                    disparity: kf.disparity,
                    cells: &frame.cells,
                    evidence: None,
                };
                let start = self
                    .previous
                    .filter(|p| p.0 == kf.number)
                    .map_or_else(Se3::identity, |p| p.1);
                frame.relative = solve_pose(
                    &kf.intrinsics,
                    gw,
                    &[anchor],
                    start * kf.camera_from_world,
                    self.frame_delta_px,
                )
                .map(|pose| pose * kf.camera_from_world.inverse());
            }
            if frame.relative.is_some() {
                TrackingState::Tracking
            } else {
                TrackingState::Lost
            }
        } else {
            TrackingState::Initialising
        };
        self.previous = frame.relative.map(|r| (kf.number, r));
        let lost = count < MIN_CELLS || state == TrackingState::Lost;
        let since = match self.since {
            Some((n, c)) if n == kf.number => c + 1,
            _ => 1,
        };
        self.since = Some((kf.number, since));
        let gap = |g: usize| g > 0 && since >= g;
        let rules = self.keyframes;
        let stale = (gap(rules.max_gap) && mean_flow >= 0.5 * rules.flow) || gap(rules.still_gap);
        let share = rules.rotation_share;
        let distance = match frame.relative {
            Some(relative) if share < 1.0 => {
                let parallax = mean_parallax(&self.field, gw, &kf.intrinsics, &relative);
                share * mean_flow + (1.0 - share) * parallax
            }
            _ => mean_flow,
        };
        let keyframe =
            !lost && (distance >= rules.flow || stale) && self.proposed != Some(kf.number);
        if keyframe {
            self.proposed = Some(kf.number);
        }
        frame.pyramid = Some(buffers.pyramid);
        Ok(Measurement {
            frame,
            first: false,
            keyframe,
            mean_flow,
            count,
            state,
            keyframe_pose: kf.camera_from_world,
        })
    }
}

/// The mean length (grid pixels) of the confident cells' flow in `field` left after the
/// rotation of `frame_from_keyframe` is taken out: each cell's target against where the
/// rotation alone (a homography, whatever the depth) takes it.
fn mean_parallax(
    field: &FlowField,
    grid_width: usize,
    k: &Pinhole,
    frame_from_keyframe: &Se3,
) -> f32 {
    let r = frame_from_keyframe.rotation;
    let (mut sum, mut count) = (0f64, 0usize);
    for (u, (t, w)) in field.target.iter().zip(&field.weight).enumerate() {
        if w[0].min(w[1]) <= MIN_WEIGHT {
            continue;
        }
        let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
        let ray = r * nalgebra::Vector3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);
        if ray.z <= 1e-9 {
            continue;
        }
        let (px, py) = (k.fx * ray.x / ray.z + k.cx, k.fy * ray.y / ray.z + k.cy);
        sum += (f64::from(t[0]) - px).hypot(f64::from(t[1]) - py);
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        (sum / count as f64) as f32
    }
}

/// The newest keyframe of a window (`pyramids` in step with `graph.keyframes`) after
/// `retired` keyframes.
pub(super) fn last_keyframe<'a>(
    graph: &'a Graph,
    pyramids: &'a [GrayPyramid],
    retired: usize,
    initialised: bool,
) -> Option<LastKeyframe<'a>> {
    let last = pyramids.len().checked_sub(1)?;
    let kf = &graph.keyframes[last];
    Some(LastKeyframe {
        number: retired + last,
        pyramid: &pyramids[last],
        camera_from_world: kf.camera_from_world,
        disparity: &kf.disparity,
        intrinsics: graph.intrinsics,
        grid_width: graph.width,
        initialised,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// The flow field of an 80×60 grid at 2 m under `frame_from_keyframe`.
    fn field(k: &Pinhole, frame_from_keyframe: &Se3) -> FlowField {
        let (w, h) = (80, 60);
        let mut f = FlowField {
            width: w,
            height: h,
            target: Vec::new(),
            weight: vec![[1.0; 2]; w * h],
        };
        for u in 0..w * h {
            let (x, y) = ((u % w) as f64, (u / w) as f64);
            let p = 2.0 * Vector3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);
            let q = frame_from_keyframe.rotation * p + frame_from_keyframe.translation;
            let t = [k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy];
            f.target.push([t[0] as f32, t[1] as f32]);
        }
        f
    }

    #[test]
    fn a_rotation_leaves_no_parallax_and_a_translation_all_of_it() {
        let k = Pinhole::new(66.0, 66.0, 39.5, 29.5);
        let turn = Se3 {
            rotation: UnitQuaternion::from_euler_angles(0.01, 0.04, 0.0),
            translation: Vector3::zeros(),
        };
        let parallax = mean_parallax(&field(&k, &turn), 80, &k, &turn);
        assert!(parallax < 1e-3, "{parallax}");
        let slide = Se3 {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::new(0.05, 0.0, 0.0),
        };
        // 5 cm at 2 m: 66 · 0.025 = 1.65 grid px for every cell.
        let parallax = mean_parallax(&field(&k, &slide), 80, &k, &slide);
        assert!((parallax - 1.65).abs() < 1e-3, "{parallax}");
        // Both: the rotation's part goes, the translation's stays.
        let both = Se3 {
            rotation: turn.rotation,
            translation: slide.translation,
        };
        let parallax = mean_parallax(&field(&k, &both), 80, &k, &both);
        assert!((parallax - 1.65).abs() < 0.1, "{parallax}");
    }
}
