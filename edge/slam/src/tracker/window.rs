//! The sliding window: keyframes coming in, the oldest leaving (with what a map
//! needs), the frames held before the warm-up, and the end of a sequence.

use super::frames::{FrameObservation, MAX_UNPOSED_HELD};
use super::{RetiredKeyframe, TrackError, Tracker};
use crate::ba::project::{EdgeFrame, reproject_point};
use crate::ba::{Edge, Embeddings, Keyframe, StabilityCells, stability_of};
use rvipe_calib::Se3;

/// At most this multiple of the two newest keyframes' rate carries a frame after the
/// last keyframe on (see [`Tracker::extrapolated`]).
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

impl Tracker {
    /// Links window keyframes `a` and `b` both ways (edges `a → b` and `b → a`), their
    /// targets to be measured by the next flow refresh.
    pub(super) fn link_both_ways(&mut self, a: usize, b: usize) {
        for (i, j) in [(a, b), (b, a)] {
            let edge = unmeasured_edge(i, j, self.graph.pixels());
            self.graph.edges.push(edge);
        }
    }

    /// The pose of frame `f` relative to its keyframe, interpolated in time between
    /// that keyframe and the next (on the geodesic), where both are in the window: the
    /// start of its solve against both (why not its own earlier pose:
    /// docs/design-notes.md).
    pub(super) fn interpolated(&self, f: &FrameObservation) -> Option<Se3> {
        let a = self.window_index(f.keyframe)?;
        let (ta, tb) = (*self.timestamps.get(a)?, *self.timestamps.get(a + 1)?);
        let (pa, pb) = (
            &self.graph.keyframes.get(a)?.camera_from_world,
            &self.graph.keyframes.get(a + 1)?.camera_from_world,
        );
        (tb > ta).then(|| pa.fraction_towards(pb, (f.timestamp_s - ta) / (tb - ta)))
    }

    /// The pose of frame `f` after the window's newest keyframe relative to it, carried
    /// on from the motion between the two newest keyframes, at the rate the frame's own
    /// cells (measured on arrival) say: the start of its solve when no next keyframe
    /// will come (why: docs/design-notes.md).
    pub(super) fn extrapolated(&self, f: &FrameObservation) -> Option<Se3> {
        let a = self.window_index(f.keyframe)?;
        if a + 1 != self.graph.keyframes.len() || a == 0 {
            return None;
        }
        let (t0, ta) = (self.timestamps[a - 1], self.timestamps[a]);
        if !(ta > t0 && f.timestamp_s >= ta) {
            return None;
        }
        let kf = &self.graph.keyframes[a];
        let step = (kf.camera_from_world * self.graph.keyframes[a - 1].camera_from_world.inverse())
            .log()
            * ((f.timestamp_s - ta) / (ta - t0));
        // How far the frame's cells moved from the keyframe against how far the carried-on
        // pose would move them.
        let frame = EdgeFrame::new(&Se3::exp(&step));
        let (mut measured, mut predicted) = (0.0, 0.0);
        for c in &f.cells {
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

    /// Retires every keyframe still in the window (end of the sequence); they come out
    /// of the next [`Self::take_retired`]. The trajectory keeps them, and every frame
    /// between them gets its final pose. An input that ended during the warm-up with at
    /// least two keyframes is first initialised on those ([`Self::short_warm_up`]);
    /// with one, nothing is solved ([`Self::initialised`] stays false).
    pub fn finish(&mut self) -> Result<(), TrackError> {
        let collected = self.graph.keyframes.len();
        if !self.initialised && collected >= 2 {
            self.warm_up()?;
            self.short_warm_up = Some(collected);
        }
        let records = self.retire_records(self.graph.keyframes.len(), true);
        self.retired_out.extend(records);
        // No next keyframe will come: the last frames take the one before instead.
        self.bracket_frames(true)?;
        for k in 0..self.graph.keyframes.len() {
            self.finish_frames_of(k);
        }
        for (k, kf) in self.graph.keyframes.drain(..).enumerate() {
            self.retired
                .push((self.timestamps[k], kf.camera_from_world));
        }
        self.graph.edges.clear();
        self.pyramids.clear();
        self.timestamps.clear();
        self.colours.clear();
        self.dynamic.clear();
        Ok(())
    }

    /// What the window's first `n` keyframes leave for the map (they are about to
    /// leave it), each at the disparities it is mapped at (see [`Self::map_disparity`])
    /// with the map's stability field judged at them; cells with no depth to map get
    /// NaN stability (not fused). The window keeps the BA's disparities, against which
    /// its frames are still solved. Also records the keyframes' metric scales (from the
    /// BA's disparities).
    fn retire_records(&mut self, n: usize, record_scales: bool) -> Vec<RetiredKeyframe> {
        let mut ba_disparities = Vec::with_capacity(n);
        let mut mapped = Vec::with_capacity(n);
        for k in 0..n {
            let weighed = self.weighed_cells(k);
            if record_scales {
                self.priors.record_scale(&self.graph.keyframes[k], &weighed);
            }
            let (disparity, cells) = self.map_disparity(k, weighed);
            ba_disparities.push(std::mem::replace(
                &mut self.graph.keyframes[k].disparity,
                disparity,
            ));
            mapped.push(cells);
        }
        let stability = stability_of(
            &self.graph,
            &self.ba_config(0, 0),
            StabilityCells::MAP,
            0..n,
        );
        let parts = stability.into_iter().zip(mapped).zip(ba_disparities);
        parts
            .enumerate()
            .map(|(k, ((mut stability, mapped), ba))| {
                for (s, mapped) in stability.iter_mut().zip(&mapped) {
                    if !mapped {
                        *s = f64::NAN;
                    }
                }
                let dynamic = self
                    .dynamic
                    .of(k)
                    .filter(|_| self.config.ba.dynamic_cells)
                    .map(<[f32]>::to_vec);
                // What the signal calls moving is not fused (the map skips stability 0).
                for (s, d) in stability.iter_mut().zip(dynamic.iter().flatten()) {
                    if super::dynamic::static_weight(*d) == 0.0 && !s.is_nan() {
                        *s = 0.0;
                    }
                }
                let kf = &mut self.graph.keyframes[k];
                RetiredKeyframe {
                    timestamp_s: self.timestamps[k],
                    world_from_camera: kf.camera_from_world.inverse(),
                    grid_width: self.graph.width,
                    disparity: std::mem::replace(&mut kf.disparity, ba),
                    colour: self.colours[k].clone(),
                    features: kf.embeddings.clone(),
                    stability,
                    dynamic,
                }
            })
            .collect()
    }

    /// What the window's keyframes would leave for the map if they left it now, the
    /// window unchanged: for a map saved before any keyframe has left it.
    pub fn window_records(&mut self) -> Vec<RetiredKeyframe> {
        self.retire_records(self.graph.keyframes.len(), false)
    }

    /// The disparities window keyframe `k` is mapped at, and which of its cells have a
    /// depth to map, from the cells its edges weigh. A cell no edge weighs kept the
    /// disparity it started from (the previous keyframe's value at the same grid
    /// position, or the first guess): not a depth to map, unless the keyframe has a
    /// disparity prior there, which it is then mapped at (`priors.map_prior`).
    /// Where the prior and the BA's disparity differ by more than `priors.map_prior_band` of
    /// the prior, the cell is mapped at the prior too: the flow followed something the
    /// depth does not explain (a walking person, whose cells at the BA's disparity
    /// reproject onto the same person in the other keyframes, so that the stability
    /// field takes them for static).
    fn map_disparity(&self, k: usize, mut mapped: Vec<bool>) -> (Vec<f64>, Vec<bool>) {
        let kf = &self.graph.keyframes[k];
        let mut disparity = kf.disparity.clone();
        // A keyframe no edge leaves (a still camera's only one) has no stability field:
        // its walking people would be mapped at their depth. Before the warm-up's solve
        // the priors are not in the window's units (a metric prior is adopted, the
        // window rescaled to it, only after it).
        let judged = self.config.priors.map_prior
            && self.initialised
            && self.graph.edges.iter().any(|e| e.i == k);
        if let (Some(prior), true) = (&kf.disparity_prior, judged) {
            let band = self.config.priors.map_prior_band;
            for ((d, m), &p) in disparity.iter_mut().zip(mapped.iter_mut()).zip(prior) {
                if p.is_finite() && (!*m || (*d - p).abs() > band * p) {
                    *d = p;
                    *m = true;
                }
            }
        }
        (disparity, mapped)
    }

    /// Per grid cell of window keyframe `k`, whether an edge out of it weighs the cell.
    pub(super) fn weighed_cells(&self, k: usize) -> Vec<bool> {
        let mut weighed = vec![false; self.graph.pixels()];
        for e in self.graph.edges.iter().filter(|e| e.i == k) {
            for (w, ew) in weighed.iter_mut().zip(&e.weight) {
                *w |= ew[0] > 0.0 || ew[1] > 0.0;
            }
        }
        weighed
    }

    pub(super) fn push_keyframe(
        &mut self,
        camera_from_world: Se3,
        disparity: Vec<f64>,
        timestamp_s: f64,
        colours: Vec<[u8; 3]>,
        embeddings: Option<Embeddings>,
    ) {
        self.graph.keyframes.push(Keyframe {
            camera_from_world,
            disparity,
            disparity_prior: None,
            embeddings,
        });
        // Into a spare pyramid's buffers: a keyframe allocates nothing once they exist.
        let mut pyramid = self.spare_pyramids.take_or_default();
        pyramid.clone_from(&self.scratch);
        self.pyramids.push(pyramid);
        self.timestamps.push(timestamp_s);
        self.colours.push(colours);
        self.dynamic.push(self.graph.pixels());
    }

    /// Retires the oldest keyframe once the window is full (after the warm-up).
    pub(super) fn slide(&mut self) {
        if !self.initialised || self.graph.keyframes.len() <= self.config.window.size {
            return;
        }
        let records = self.retire_records(1, true);
        self.retired_out.extend(records);
        self.finish_frames_of(0);
        self.keep_anchor();
        let kf = self.graph.keyframes.remove(0);
        let pyramid = self.pyramids.remove(0);
        self.spare_pyramids.give(pyramid);
        self.colours.remove(0);
        self.dynamic.remove_oldest();
        let t = self.timestamps.remove(0);
        self.retired.push((t, kf.camera_from_world));
        self.graph.edges.retain(|e| e.i != 0 && e.j != 0);
        for e in self.graph.edges.iter_mut() {
            e.i -= 1;
            e.j -= 1;
        }
    }

    /// Before the warm-up's solve, a frame of keyframe `number` about to be held: if
    /// [`MAX_UNPOSED_HELD`] of them hold correspondences already (a camera standing
    /// still from the start), the oldest is dropped and counted unposed, its buffers
    /// kept for reuse, so memory stays bounded however long it stands.
    pub(super) fn cap_unposed(&mut self, number: usize) {
        let mut held =
            self.pending_frames.iter().enumerate().filter(|(_, f)| {
                f.keyframe == number && f.relative.is_none() && !f.cells.is_empty()
            });
        let (Some((oldest, _)), MAX_UNPOSED_HELD..) = (held.next(), 1 + held.count()) else {
            return;
        };
        let mut f = self.pending_frames.remove(oldest);
        self.spare_cells.give(std::mem::take(&mut f.cells));
        if let Some(p) = f.pyramid.take() {
            self.spare_pyramids.give(p);
        }
        self.unposed_frames += 1;
    }
}
