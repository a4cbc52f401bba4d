//! The sliding window: keyframes coming in, the oldest leaving (with what a map
//! needs), the frames held before the warm-up, and the end of a sequence.

use super::engine::Tracker;
use super::error::TrackError;
use super::frames::PoseContext;
use super::retired::RetiredKeyframe;
use crate::ba::{Embeddings, Keyframe, StabilityCells, stability_of};
use crate::flow::FlowError;
use rvipe_calib::Se3;

impl Tracker {
    /// Retires every keyframe still in the window (end of the sequence); they come out
    /// of the next [`Self::take_retired`]. The trajectory keeps them, and every frame
    /// between them gets its final pose. An input that ended during the warm-up with at
    /// least two keyframes is first initialised on those ([`Self::short_warm_up`]);
    /// with one, nothing is solved ([`Self::initialised`] stays false).
    pub fn finish(&mut self) -> Result<(), TrackError> {
        let collected = self.window.graph.keyframes.len();
        if !self.initialised && collected >= 2 {
            self.warm_up()?;
            self.calibration.warmed_up_short(collected);
        }
        let records = self.retire_records(self.window.graph.keyframes.len(), true);
        self.retired_out.extend(records);
        // No next keyframe will come: the last frames take the one before instead.
        self.bracket_frames(true)?;
        for k in 0..self.window.graph.keyframes.len() {
            self.finish_frames_of(k);
        }
        for (k, kf) in self.window.graph.keyframes.drain(..).enumerate() {
            self.window
                .retired
                .push((self.window.timestamps[k], kf.camera_from_world));
        }
        self.window.graph.edges.clear();
        self.window.pyramids.clear();
        self.window.timestamps.clear();
        self.window.colours.clear();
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
                self.priors
                    .record_scale(&self.window.graph.keyframes[k], &weighed);
            }
            let (disparity, cells) = self.map_disparity(k, weighed);
            ba_disparities.push(std::mem::replace(
                &mut self.window.graph.keyframes[k].disparity,
                disparity,
            ));
            mapped.push(cells);
        }
        let stability = stability_of(
            &self.window.graph,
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
                let kf = &mut self.window.graph.keyframes[k];
                RetiredKeyframe {
                    timestamp_s: self.window.timestamps[k],
                    world_from_camera: kf.camera_from_world.inverse(),
                    grid_width: self.window.graph.width,
                    disparity: std::mem::replace(&mut kf.disparity, ba),
                    colour: self.window.colours[k].clone(),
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
        self.retire_records(self.window.graph.keyframes.len(), false)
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
        let kf = &self.window.graph.keyframes[k];
        let mut disparity = kf.disparity.clone();
        // A keyframe no edge leaves (a still camera's only one) has no stability field:
        // its walking people would be mapped at their depth. Before the warm-up's solve
        // the priors are not in the window's units (a metric prior is adopted, the
        // window rescaled to it, only after it).
        let judged = self.config.priors.map_prior
            && self.initialised
            && self.window.graph.edges.iter().any(|e| e.i == k);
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
        let mut weighed = vec![false; self.window.graph.pixels()];
        for e in self.window.graph.edges.iter().filter(|e| e.i == k) {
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
        self.window.graph.keyframes.push(Keyframe {
            camera_from_world,
            disparity,
            disparity_prior: None,
            embeddings,
        });
        // Into a spare pyramid's buffers: a keyframe allocates nothing once they exist.
        let mut pyramid = self.spare_pyramids.take_or_default();
        pyramid.clone_from(&self.scratch);
        self.window.pyramids.push(pyramid);
        self.window.timestamps.push(timestamp_s);
        self.window.colours.push(colours);
        self.dynamic.push(self.window.graph.pixels());
    }

    /// Retires the oldest keyframe once the window is full (after the warm-up).
    pub(super) fn slide(&mut self) {
        if !self.initialised || self.window.graph.keyframes.len() <= self.config.window.size {
            return;
        }
        let records = self.retire_records(1, true);
        self.retired_out.extend(records);
        self.finish_frames_of(0);
        self.keep_anchor();
        let kf = self.window.graph.keyframes.remove(0);
        let pyramid = self.window.pyramids.remove(0);
        self.spare_pyramids.give(pyramid);
        self.window.colours.remove(0);
        self.dynamic.remove_oldest();
        let t = self.window.timestamps.remove(0);
        self.window.retired.push((t, kf.camera_from_world));
        self.window.graph.edges.retain(|e| e.i != 0 && e.j != 0);
        for e in self.window.graph.edges.iter_mut() {
            e.i -= 1;
            e.j -= 1;
        }
    }

    /// Stores window keyframe 0, about to retire, as an anchor unless one sees nearly
    /// the same already (see [`super::anchors::AnchorStore::make_room`]).
    pub(super) fn keep_anchor(&mut self) {
        if self.anchors.make_room(&self.window, &self.config) {
            let weighed = self.weighed_cells(0);
            self.anchors.store(&self.window, weighed);
        }
    }

    /// Measures the second keyframe's edge to the held frames and solves them again
    /// (see [`super::frames::FramePoses::bracket`]; `at_end`: no more keyframes come).
    pub(super) fn bracket_frames(&mut self, at_end: bool) -> Result<(), FlowError> {
        let ctx = PoseContext::new(&self.window, &self.dynamic, &self.config);
        self.poses.bracket(&ctx, at_end, &mut self.spare_pyramids)
    }

    /// Gives the frames of window keyframe `k` (about to leave) their final poses.
    fn finish_frames_of(&mut self, k: usize) {
        let ctx = PoseContext::new(&self.window, &self.dynamic, &self.config);
        self.poses.finish_of(&ctx, k, &mut self.spare_pyramids);
    }
}
