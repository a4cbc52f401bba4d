//! Taking a measured frame in (`Tracker::commit`): held as a frame between keyframes,
//! or made a keyframe with its edges, the warm-up solve or the flow refresh and BA.

use super::anchors::WINDOW_FIXED;
use super::correspondence::MIN_CELLS;
use super::engine::Tracker;
use super::error::TrackError;
use super::frames::PoseContext;
use super::front::{FrameBuffers, Measurement};
use super::input::FeatureFn;
use super::prior::DepthFn;
use super::split::KeyframePart;
use super::state::{FrameResult, TrackingState};
use rvipe_calib::Se3;

impl Tracker {
    /// Takes a measured frame in: held as a frame between keyframes, or made a keyframe
    /// (its features and depth prior are asked for then) with the flow refresh and BA.
    /// Hands back buffers for the next frame. Frames must come in time order, each
    /// measured against the newest keyframe or an older one.
    pub fn commit(
        &mut self,
        mut m: Measurement,
        colours: &mut dyn FnMut() -> Vec<[u8; 3]>,
        features: Option<FeatureFn>,
        depth: Option<DepthFn>,
    ) -> Result<(FrameResult, FrameBuffers), TrackError> {
        self.frames += 1;
        // The frame's pyramid becomes the scratch; the old scratch a spare.
        let held = match m.frame.pyramid.take() {
            Some(mut pyramid) => {
                std::mem::swap(&mut pyramid, &mut self.scratch);
                if !pyramid.levels.is_empty() {
                    self.spare_pyramids.give(pyramid);
                }
                true
            }
            None => {
                // Released (`Measurement::release_pyramid`): a frame, never a keyframe.
                m.keyframe = false;
                false
            }
        };
        let result = self.commit_scratch(m, held, colours, features, depth)?;
        let back = FrameBuffers {
            pyramid: std::mem::take(&mut self.scratch),
            cells: self.poses.take_cells(),
        };
        Ok((result, back))
    }

    /// [`Self::commit`] with the frame's pyramid in `scratch` where `held`.
    fn commit_scratch(
        &mut self,
        m: Measurement,
        held: bool,
        colours: &mut dyn FnMut() -> Vec<[u8; 3]>,
        features: Option<FeatureFn>,
        depth: Option<DepthFn>,
    ) -> Result<FrameResult, TrackError> {
        let n = self.window.graph.pixels();
        let mut result = m.result();
        let Some(last) = self.window.pyramids.len().checked_sub(1) else {
            let embeddings = self.features.take(features, self.window.graph.pixels());
            let start = vec![self.config.ba.initial_disparity; n];
            let (disparity, prior) = self
                .priors
                .for_keyframe(depth, start, true, self.initialised);
            self.push_keyframe(
                Se3::identity(),
                disparity,
                m.frame.timestamp_s,
                colours(),
                embeddings,
            );
            self.window.set_newest_prior(prior);
            result.keyframe = true;
            result.confident_cells = n;
            return Ok(result);
        };
        let Measurement {
            mut frame, first, ..
        } = m;
        let number = self.window.retired.len() + last;
        if first || frame.keyframe > number {
            return Err(TrackError::OutOfOrder {
                measured: frame.keyframe,
                newest: number,
            });
        }
        if self.window.index(frame.keyframe).is_none() {
            // Its keyframe left the window meanwhile: nothing to hold it against.
            self.poses.count_unposed();
            self.poses.give_cells(std::mem::take(&mut frame.cells));
            result.keyframe = false;
            return Ok(result);
        }
        if self.initialised
            && frame.relative.is_none()
            && result.state == TrackingState::Initialising
        {
            // Measured before the warm-up solve ended: solved now, as the warm-up's
            // frames were, and then as tracking.
            let previous = self.poses.last_relative_to(frame.keyframe);
            if result.confident_cells >= MIN_CELLS {
                PoseContext::new(&self.window, &self.dynamic, &self.config)
                    .solve(&mut frame, previous);
            }
            result.state = if frame.relative.is_some() {
                TrackingState::Tracking
            } else {
                TrackingState::Lost
            };
        }
        if result.state == TrackingState::Lost {
            self.poses.count_lost();
        }
        // A frame measured against an older keyframe than the newest stays a frame.
        result.keyframe &= frame.keyframe == number;
        if !result.keyframe {
            if !self.initialised {
                self.poses
                    .cap_unposed(frame.keyframe, &mut self.spare_pyramids);
            }
            self.poses
                .make_room(frame.keyframe, &mut self.spare_pyramids);
            // The frame's pyramid stays for the second keyframe's edge; the scratch
            // takes a spare one's buffers.
            if held {
                let mut kept = self.spare_pyramids.take_or_default();
                std::mem::swap(&mut kept, &mut self.scratch);
                frame.pyramid = Some(kept);
            }
            self.poses.hold(frame);
            return Ok(result);
        }
        // The frame's correspondences are not kept: a keyframe has no pose relative
        // to another.
        self.poses.give_cells(std::mem::take(&mut frame.cells));
        self.add_keyframe(last, frame.timestamp_s, colours, features, depth)?;
        result.state = if self.initialised {
            TrackingState::Tracking
        } else {
            TrackingState::Initialising
        };
        Ok(result)
    }

    /// Initialises on the keyframes collected so far: the focal sweep, then flow
    /// re-linearisation alternating with BA at the sweep's intrinsics; the PCA fit, the
    /// depth priors adopted, the frames waiting for a pose solved.
    pub(super) fn warm_up(&mut self) -> Result<(), TrackError> {
        let unknown = self.config.calibration.intrinsics.is_none();
        if unknown && self.config.calibration.focal_sweep {
            let iterations = self.config.calibration.sweep_iterations;
            let sweep = self.window_solve().bootstrap_focal(iterations)?;
            self.calibration.swept(sweep);
        }
        for round in 0..4 {
            self.refresh.run(&mut self.window, 0)?;
            let mut parts = self.window_solve();
            let mut request = parts.request(30, 1);
            // The first round with a redescending kernel: the motion nearest to none,
            // not the strongest flow, wins (`ba.warmup_gm_px`).
            if round == 0 && parts.config.ba.warmup_gm_px > 0.0 {
                request.kernel = crate::kernel::Kernel::Barron {
                    alpha: -2.0,
                    scale_px: parts.config.ba.warmup_gm_px,
                };
            }
            parts.solve(request)?;
        }
        let cells = self.window.graph.pixels();
        self.features
            .fit_pca(&mut self.window.graph.keyframes, cells)?;
        self.initialised = true;
        // Tracking aligns with `flow.iterations` instead of the warm-up's thorough
        // default.
        let [fine, coarse] = self.config.flow.iterations;
        self.refresh.set_flow_iterations(fine, coarse);
        self.poses.set_flow_iterations(fine, coarse);
        if self.priors.adopt(&mut self.window.graph.keyframes) {
            // Once more with the priors, the intrinsics fixed (why:
            // docs/design-notes.md).
            self.refresh.run(&mut self.window, 0)?;
            self.solve(30, 1, false)?;
        }
        let ctx = PoseContext::new(&self.window, &self.dynamic, &self.config);
        self.poses.solve_unsolved(&ctx);
        Ok(())
    }

    /// The frame in `scratch` as the next keyframe after window keyframe `last`: its
    /// edges, then (once the window is full) the warm-up solve, else the flow refresh
    /// and BA; then the window slides.
    fn add_keyframe(
        &mut self,
        last: usize,
        timestamp_s: f64,
        colours: &mut dyn FnMut() -> Vec<[u8; 3]>,
        features: Option<FeatureFn>,
        depth: Option<DepthFn>,
    ) -> Result<(), TrackError> {
        self.split.start();
        let kf = &self.window.graph.keyframes[last];
        // The new keyframe starts at the last one's pose, not the frame's own solved
        // pose (docs/design-notes.md).
        let pose = kf.camera_from_world;
        let disparity = kf.disparity.clone();
        let embeddings = self.features.take(features, self.window.graph.pixels());
        let (disparity, prior) =
            self.priors
                .for_keyframe(depth, disparity, false, self.initialised);
        self.push_keyframe(pose, disparity, timestamp_s, colours(), embeddings);
        self.window.set_newest_prior(prior);
        self.split.lap(KeyframePart::Insert);
        let newest = self.window.graph.keyframes.len() - 1;
        for back in 1..=self.config.window.neighbours.min(newest) {
            self.window.link_both_ways(newest, newest - back);
        }
        if self.initialised {
            self.covis_links += self.window.link_covisible(&self.config.window);
            self.proximity_links += self.window.link_proximate(&self.config.window);
            let linked = self.anchors.link(&self.window, &self.config);
            self.anchors.count_links(linked);
        }
        self.split.lap(KeyframePart::Link);
        if !self.initialised {
            if self.window.graph.keyframes.len() >= self.config.window.warmup {
                self.warm_up()?;
                self.split.lap(KeyframePart::Warmup);
                self.bracket_frames(false)?;
                self.split.lap(KeyframePart::Frames);
            } else {
                self.refresh.run(&mut self.window, newest)?;
                self.split.lap(KeyframePart::Refresh);
            }
        } else {
            // Once, when the window is first full (a sweep ran: the intrinsics are not
            // given).
            if self
                .calibration
                .rotation_check_due(&self.config, self.window.graph.keyframes.len())
            {
                let check = self.window_solve().check_rotation()?;
                self.calibration.checked(check);
                self.split.lap(KeyframePart::Warmup);
            }
            let size = (self.width, self.height);
            let attached = self.anchors.attach(
                &mut self.window,
                &mut self.spare_pyramids,
                size,
                self.config.flow.levels,
            );
            self.split.lap(KeyframePart::Anchors);
            let refined = self.refine_newest(newest + attached);
            self.anchors
                .detach(&mut self.window, &mut self.spare_pyramids);
            self.split.lap(KeyframePart::Anchors);
            let cut = refined?;
            self.solver.count_cut(cut);
            self.bracket_frames(false)?;
            self.split.lap(KeyframePart::Frames);
        }
        self.slide();
        // A keyframe is a period of the spare pools: buffers idle through the last
        // few keyframes go (a few stay for the next frames).
        self.spare_pyramids.trim(2);
        self.poses.trim_spares(4);
        self.split.lap(KeyframePart::Slide);
        self.split.finish();
        Ok(())
    }

    /// After the warm-up, a new keyframe's solves: `ba.refine_rounds` rounds of flow refresh
    /// (the edges of the newest two keyframes, graph index `newest` the newest) and BA,
    /// those after the first unless the budget is spent. Returns whether the budget cut
    /// them.
    fn refine_newest(&mut self, newest: usize) -> Result<bool, TrackError> {
        let mut cut = false;
        for round in 0..self.config.ba.refine_rounds.max(1) {
            if round > 0 && (cut || self.solver.budget_spent()) {
                return Ok(true);
            }
            self.refresh
                .run(&mut self.window, newest.saturating_sub(1))?;
            self.anchors.mask_edges(&mut self.window.graph);
            self.split.lap(KeyframePart::Refresh);
            cut |= self.solve(self.config.ba.iterations, WINDOW_FIXED, true)?;
            self.split.lap(KeyframePart::Solve);
        }
        Ok(cut)
    }
}
