//! A first tracking loop: keyframe selection by mean flow against the last keyframe, a
//! sliding window of keyframes linked to their nearest neighbours, flow targets from
//! the built-in operator started at the current reprojection, and dense BA after every
//! new keyframe. Monocular and calibration-free: poses start at the identity,
//! disparities at a constant, and the intrinsics at a 60° horizontal field of view,
//! refined by BA during the warm-up and fixed after it.
//!
//! Pure: frames (RGB) and timestamps in, poses out.

use crate::ba::project::{EdgeFrame, reproject_point};
use crate::ba::{BaConfig, BaError, BundleAdjuster, Edge, Graph, Keyframe};
use crate::flow::{
    AlignerConfig, FlowError, FlowField, FlowOperator, GrayPyramid, PatchAligner, PyramidError,
};
use crate::kernel::Kernel;
use rvipe_calib::{Pinhole, Se3, StampedPose};

/// Parameters of the [`Tracker`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Pyramid levels of the flow operator.
    pub levels: usize,
    /// A frame becomes a keyframe when the mean flow of the confident cells against the
    /// last keyframe exceeds this many grid pixels (1/8 resolution).
    pub keyframe_flow: f32,
    /// Keyframes in the sliding window.
    pub window: usize,
    /// Each keyframe is linked (both ways) to this many previous keyframes.
    pub neighbours: usize,
    /// Keyframes collected before the first (initialising) solve.
    pub warmup: usize,
    /// Initial horizontal field of view, degrees.
    pub initial_fov_deg: f64,
    /// Initial disparity (1/m).
    pub initial_disparity: f64,
    /// Robust kernel of the BA.
    pub kernel: Kernel,
    /// GN iterations per solve after the warm-up.
    pub iterations: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            levels: 4,
            keyframe_flow: 2.0,
            window: 10,
            neighbours: 2,
            warmup: 6,
            initial_fov_deg: 60.0,
            initial_disparity: 0.5,
            kernel: Kernel::Huber { delta_px: 0.5 },
            iterations: 6,
        }
    }
}

/// Why a frame could not be processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// The frame does not match the tracker's size or is unreadable.
    #[error(transparent)]
    Image(#[from] PyramidError),
    /// The flow operator failed.
    #[error(transparent)]
    Flow(#[from] FlowError),
    /// BA failed.
    #[error(transparent)]
    Ba(#[from] BaError),
}

/// What happened to one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameResult {
    /// Whether it became a keyframe.
    pub keyframe: bool,
    /// Mean flow against the last keyframe, grid pixels.
    pub mean_flow: f32,
}

/// The keyframe-based tracker.
#[derive(Debug)]
pub struct Tracker {
    config: TrackerConfig,
    width: usize,
    height: usize,
    graph: Graph,
    pyramids: Vec<GrayPyramid>,
    timestamps: Vec<f64>,
    /// Keyframes that left the window: `(timestamp, camera_from_world)`.
    retired: Vec<(f64, Se3)>,
    scratch: GrayPyramid,
    aligner: PatchAligner,
    /// A cheaper aligner for the per-frame motion check (no forward–backward, no fill).
    motion: PatchAligner,
    field: FlowField,
    prior: Vec<[f32; 2]>,
    ba: BundleAdjuster,
    initialised: bool,
    frames: usize,
}

impl Tracker {
    /// A tracker for `width × height` RGB frames.
    pub fn new(config: TrackerConfig, width: usize, height: usize) -> Self {
        let (gw, gh) = (width / 8, height / 8);
        let f = 0.5 * width as f64 / (0.5 * config.initial_fov_deg.to_radians()).tan();
        let full = Pinhole::new(
            f,
            f,
            0.5 * (width as f64 - 1.0),
            0.5 * (height as f64 - 1.0),
        );
        Self {
            graph: Graph {
                width: gw,
                height: gh,
                intrinsics: full.scaled(1.0 / 8.0),
                keyframes: Vec::new(),
                edges: Vec::new(),
            },
            pyramids: Vec::new(),
            timestamps: Vec::new(),
            retired: Vec::new(),
            scratch: GrayPyramid::new(),
            aligner: PatchAligner::new(AlignerConfig {
                top_level: config.levels - 1,
                ..AlignerConfig::default()
            }),
            motion: PatchAligner::new(AlignerConfig {
                top_level: config.levels - 1,
                forward_backward: false,
                fill_radius: 0,
                ..AlignerConfig::default()
            }),
            field: FlowField::default(),
            prior: vec![[0.0; 2]; gw * gh],
            ba: BundleAdjuster::new(BaConfig::default()),
            initialised: false,
            frames: 0,
            config,
            width,
            height,
        }
    }

    /// The current intrinsics at full resolution.
    pub fn intrinsics(&self) -> Pinhole {
        self.graph.intrinsics.scaled(8.0)
    }

    /// Frames processed.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Keyframes so far.
    pub fn keyframe_count(&self) -> usize {
        self.retired.len() + self.graph.keyframes.len()
    }

    /// Every keyframe's `world_from_camera`, oldest first.
    pub fn keyframe_trajectory(&self) -> Vec<StampedPose> {
        self.retired
            .iter()
            .copied()
            .chain(
                self.timestamps
                    .iter()
                    .copied()
                    .zip(self.graph.keyframes.iter().map(|k| k.camera_from_world)),
            )
            .map(|(t, camera_from_world)| StampedPose {
                timestamp_s: t,
                world_from_camera: camera_from_world.inverse(),
            })
            .collect()
    }

    /// The prior for edge `i → j` under the current estimate: each cell's reprojection.
    fn reprojection_prior(&mut self, i: usize, j: usize) {
        let g = &self.graph;
        let frame = EdgeFrame::new(
            &(g.keyframes[j].camera_from_world * g.keyframes[i].camera_from_world.inverse()),
        );
        for (u, p) in self.prior.iter_mut().enumerate() {
            let (x, y) = ((u % g.width) as f64, (u / g.width) as f64);
            *p = match reproject_point(
                &g.intrinsics,
                &frame,
                x,
                y,
                g.keyframes[i].disparity[u],
                0.0,
            ) {
                Some(mu) => [mu[0] as f32, mu[1] as f32],
                None => [x as f32, y as f32],
            };
        }
    }

    /// Recomputes the targets of every edge touching keyframe `k` or later.
    fn refresh_edges(&mut self, from: usize) -> Result<(), TrackError> {
        for e in 0..self.graph.edges.len() {
            let (i, j) = (self.graph.edges[e].i, self.graph.edges[e].j);
            if i.max(j) < from {
                continue;
            }
            self.reprojection_prior(i, j);
            self.aligner.flow(
                &self.pyramids[i],
                &self.pyramids[j],
                &self.prior,
                &mut self.field,
            )?;
            let edge = &mut self.graph.edges[e];
            edge.target.copy_from_slice(&self.field.target);
            edge.weight.copy_from_slice(&self.field.weight);
        }
        Ok(())
    }

    fn solve(
        &mut self,
        iterations: usize,
        optimize_intrinsics: bool,
        fixed: usize,
    ) -> Result<(), TrackError> {
        self.ba.set_config(BaConfig {
            iterations,
            optimize_intrinsics,
            fixed_poses: fixed,
            gamma_embed: 0.0,
            kernel: self.config.kernel,
            ..BaConfig::default()
        });
        self.ba.optimize(&mut self.graph)?;
        Ok(())
    }

    /// Processes one RGB frame.
    pub fn process(&mut self, rgb: &[u8], timestamp_s: f64) -> Result<FrameResult, TrackError> {
        self.scratch
            .build(rgb, self.width, self.height, self.config.levels)?;
        self.frames += 1;
        let n = self.graph.pixels();
        let Some(last) = self.pyramids.len().checked_sub(1) else {
            self.push_keyframe(
                Se3::identity(),
                vec![self.config.initial_disparity; n],
                timestamp_s,
            );
            return Ok(FrameResult {
                keyframe: true,
                mean_flow: 0.0,
            });
        };
        // Motion against the last keyframe, from the identity prior.
        let gw = self.graph.width;
        for (u, p) in self.prior.iter_mut().enumerate() {
            *p = [(u % gw) as f32, (u / gw) as f32];
        }
        self.motion.flow(
            &self.pyramids[last],
            &self.scratch,
            &self.prior,
            &mut self.field,
        )?;
        let (mut sum, mut count) = (0f32, 0usize);
        for (u, (t, w)) in self.field.target.iter().zip(&self.field.weight).enumerate() {
            if w[0].min(w[1]) > 0.5 {
                sum += (t[0] - (u % gw) as f32).hypot(t[1] - (u / gw) as f32);
                count += 1;
            }
        }
        let mean_flow = if count > 0 { sum / count as f32 } else { 0.0 };
        if mean_flow < self.config.keyframe_flow {
            return Ok(FrameResult {
                keyframe: false,
                mean_flow,
            });
        }
        let kf = &self.graph.keyframes[last];
        let (pose, disparity) = (kf.camera_from_world, kf.disparity.clone());
        self.push_keyframe(pose, disparity, timestamp_s);
        let newest = self.graph.keyframes.len() - 1;
        for back in 1..=self.config.neighbours.min(newest) {
            let other = newest - back;
            for (i, j) in [(newest, other), (other, newest)] {
                self.graph.edges.push(Edge {
                    i,
                    j,
                    target: vec![[0.0; 2]; n],
                    weight: vec![[0.0; 2]; n],
                });
            }
        }
        if !self.initialised {
            if self.graph.keyframes.len() >= self.config.warmup {
                // Initialise: alternate flow re-linearisation and BA, intrinsics free.
                for _ in 0..4 {
                    self.refresh_edges(0)?;
                    self.solve(30, true, 1)?;
                }
                self.initialised = true;
            } else {
                self.refresh_edges(newest)?;
            }
        } else {
            for _ in 0..2 {
                self.refresh_edges(newest.saturating_sub(1))?;
                self.solve(self.config.iterations, false, 2)?;
            }
        }
        self.slide();
        Ok(FrameResult {
            keyframe: true,
            mean_flow,
        })
    }

    fn push_keyframe(&mut self, camera_from_world: Se3, disparity: Vec<f64>, timestamp_s: f64) {
        self.graph.keyframes.push(Keyframe {
            camera_from_world,
            disparity,
            disparity_prior: None,
            embeddings: None,
        });
        self.pyramids.push(self.scratch.clone());
        self.timestamps.push(timestamp_s);
    }

    /// Retires the oldest keyframe once the window is full (after the warm-up).
    fn slide(&mut self) {
        if !self.initialised || self.graph.keyframes.len() <= self.config.window {
            return;
        }
        let kf = self.graph.keyframes.remove(0);
        self.pyramids.remove(0);
        let t = self.timestamps.remove(0);
        self.retired.push((t, kf.camera_from_world));
        self.graph.edges.retain(|e| e.i != 0 && e.j != 0);
        for e in self.graph.edges.iter_mut() {
            e.i -= 1;
            e.j -= 1;
        }
    }
}
