//! The window's keyframes as one part: the BA graph (poses, disparities, edges, the
//! current intrinsics), each keyframe's pyramid, time stamp and cell colours, and the
//! keyframes that left it; numbering, time stamps and the poses between keyframes
//! derived from them.

use super::correspondence::Correspondence;
use crate::ba::project::{EdgeFrame, reproject_point};
use crate::ba::{Edge, Graph};
use crate::flow::GrayPyramid;
use rvipe_calib::{Se3, StampedPose};

/// At most this multiple of the two newest keyframes' rate carries a frame after the
/// last keyframe on (see [`KeyframeWindow::extrapolated`]).
const MAX_RATE: f64 = 2.0;

/// An edge `i → j` of `cells` cells with no measurement yet (every weight zero: the
/// next flow refresh measures every cell).
pub(super) fn unmeasured_edge(i: usize, j: usize, cells: usize) -> Edge {
    Edge {
        i,
        j,
        target: vec![[0.0; 2]; cells],
        weight: vec![[0.0; 2]; cells],
    }
}

/// The camera-to-world pose at `timestamp_s` of a `camera_from_world` estimate, as the
/// trajectory holds it.
pub(super) fn stamped(timestamp_s: f64, camera_from_world: &Se3) -> StampedPose {
    StampedPose {
        timestamp_s,
        world_from_camera: camera_from_world.inverse(),
    }
}

/// The sliding window's keyframes, in step by window index (0: the oldest still in it).
#[derive(Debug)]
pub(super) struct KeyframeWindow {
    /// Poses, disparities, features and edges of the window keyframes; the intrinsics.
    pub graph: Graph,
    /// Each window keyframe's image pyramid.
    pub pyramids: Vec<GrayPyramid>,
    /// Each window keyframe's time stamp, seconds.
    pub timestamps: Vec<f64>,
    /// Mean RGB per grid cell of each window keyframe.
    pub colours: Vec<Vec<[u8; 3]>>,
    /// Keyframes that left the window: `(timestamp, camera_from_world)`.
    pub retired: Vec<(f64, Se3)>,
}

impl KeyframeWindow {
    /// An empty window over `graph`'s grid and intrinsics.
    pub fn new(graph: Graph) -> Self {
        Self {
            graph,
            pyramids: Vec::new(),
            timestamps: Vec::new(),
            colours: Vec::new(),
            retired: Vec::new(),
        }
    }

    /// The window index of keyframe number `keyframe` (0: the first keyframe), if it is
    /// still in the window.
    pub fn index(&self, keyframe: usize) -> Option<usize> {
        keyframe
            .checked_sub(self.retired.len())
            .filter(|&k| k < self.graph.keyframes.len())
    }

    /// Keyframes so far, retired ones included.
    pub fn count(&self) -> usize {
        self.retired.len() + self.graph.keyframes.len()
    }

    /// Keyframe number `n`'s time stamp, seconds.
    pub fn stamp(&self, n: usize) -> Option<f64> {
        match n.checked_sub(self.retired.len()) {
            None => self.retired.get(n).map(|r| r.0),
            Some(k) => self.timestamps.get(k).copied(),
        }
    }

    /// Every keyframe's `world_from_camera`, oldest first.
    pub fn trajectory(&self) -> Vec<StampedPose> {
        self.retired
            .iter()
            .map(|(t, camera_from_world)| stamped(*t, camera_from_world))
            .chain(self.live_poses())
            .collect()
    }

    /// The window keyframes' `world_from_camera`, oldest first.
    pub fn live_poses(&self) -> impl Iterator<Item = StampedPose> + '_ {
        self.timestamps
            .iter()
            .zip(&self.graph.keyframes)
            .map(|(&t, kf)| stamped(t, &kf.camera_from_world))
    }

    /// The newest keyframe's `world_from_camera` (a retired one's when the window is
    /// empty).
    pub fn newest_pose(&self) -> Option<StampedPose> {
        match (self.graph.keyframes.last(), self.timestamps.last()) {
            (Some(kf), Some(&t)) => Some(stamped(t, &kf.camera_from_world)),
            _ => self.retired.last().map(|(t, pose)| stamped(*t, pose)),
        }
    }

    /// Gives the newest keyframe its disparity prior.
    pub fn set_newest_prior(&mut self, prior: Option<Vec<f64>>) {
        if let Some(kf) = self.graph.keyframes.last_mut() {
            kf.disparity_prior = prior;
        }
    }

    /// Links window keyframes `a` and `b` both ways (edges `a → b` and `b → a`), their
    /// targets to be measured by the next flow refresh.
    pub fn link_both_ways(&mut self, a: usize, b: usize) {
        for (i, j) in [(a, b), (b, a)] {
            let edge = unmeasured_edge(i, j, self.graph.pixels());
            self.graph.edges.push(edge);
        }
    }

    /// The pose at `timestamp_s` of a frame relative to keyframe number `keyframe`,
    /// interpolated in time between that keyframe and the next (on the geodesic), where
    /// both are in the window: the start of its solve against both (why not its own
    /// earlier pose: docs/design-notes.md).
    pub fn interpolated(&self, keyframe: usize, timestamp_s: f64) -> Option<Se3> {
        let a = self.index(keyframe)?;
        let (ta, tb) = (*self.timestamps.get(a)?, *self.timestamps.get(a + 1)?);
        let (pa, pb) = (
            &self.graph.keyframes.get(a)?.camera_from_world,
            &self.graph.keyframes.get(a + 1)?.camera_from_world,
        );
        (tb > ta).then(|| pa.fraction_towards(pb, (timestamp_s - ta) / (tb - ta)))
    }

    /// The pose at `timestamp_s` of a frame after the window's newest keyframe (number
    /// `keyframe`) relative to it, carried on from the motion between the two newest
    /// keyframes, at the rate the frame's own `cells` (measured on arrival) say: the
    /// start of its solve when no next keyframe will come (why: docs/design-notes.md).
    pub fn extrapolated(
        &self,
        keyframe: usize,
        timestamp_s: f64,
        cells: &[Correspondence],
    ) -> Option<Se3> {
        let a = self.index(keyframe)?;
        if a + 1 != self.graph.keyframes.len() || a == 0 {
            return None;
        }
        let (t0, ta) = (self.timestamps[a - 1], self.timestamps[a]);
        if !(ta > t0 && timestamp_s >= ta) {
            return None;
        }
        let kf = &self.graph.keyframes[a];
        let step = (kf.camera_from_world * self.graph.keyframes[a - 1].camera_from_world.inverse())
            .log()
            * ((timestamp_s - ta) / (ta - t0));
        // How far the frame's cells moved from the keyframe against how far the carried-on
        // pose would move them.
        let frame = EdgeFrame::new(&Se3::exp(&step));
        let (mut measured, mut predicted) = (0.0, 0.0);
        for c in cells {
            let u = c.cell as usize;
            let (x, y) = ((u % self.graph.width) as f64, (u / self.graph.width) as f64);
            let Some(&d) = kf.disparity.get(u) else {
                continue;
            };
            if let Some(mu) = reproject_point(&self.graph.intrinsics, &frame, x, y, d, 0.0) {
                measured += (f64::from(c.target[0]) - x).hypot(f64::from(c.target[1]) - y);
                predicted += (mu[0] - x).hypot(mu[1] - y);
            }
        }
        let rate = if predicted > 0.0 {
            (measured / predicted).clamp(0.0, MAX_RATE)
        } else {
            0.0
        };
        Some(Se3::exp(&(step * rate)))
    }
}
