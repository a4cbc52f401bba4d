//! The flow refresh of a keyframe's edges: each edge's targets recomputed from the
//! reprojection under the current estimate, the edges split between two workers.

use super::config::TrackerConfig;
use super::keyframe_window::KeyframeWindow;
use crate::ba::Graph;
use crate::ba::project::{EdgeFrame, reproject_point};
use crate::flow::{AlignerConfig, FlowError, FlowField, FlowOperator, GrayPyramid, PatchAligner};
use rvipe_calib::{Pinhole, Se3};

/// One edge being refreshed: its targets and weights, moved out of the graph meanwhile.
#[derive(Debug)]
pub(super) struct FlowJob {
    edge: usize,
    i: usize,
    j: usize,
    target: Vec<[f32; 2]>,
    weight: Vec<[f32; 2]>,
}

/// A flow operator with its own prior and output buffers.
#[derive(Debug, Clone)]
pub(super) struct FlowWorker {
    pub(super) aligner: PatchAligner,
    pub(super) prior: Vec<[f32; 2]>,
    pub(super) field: FlowField,
    /// Cells whose previous measurement is kept, per edge being refreshed.
    keep: Vec<bool>,
    /// Cells refreshed so far, and of them those kept.
    pub(super) cells: usize,
    pub(super) kept: usize,
}

impl FlowWorker {
    /// A worker with `aligner` for grids of `cells` cells.
    pub(super) fn new(aligner: PatchAligner, cells: usize) -> Self {
        Self {
            aligner,
            prior: vec![[0.0; 2]; cells],
            field: FlowField::default(),
            keep: vec![false; cells],
            cells: 0,
            kept: 0,
        }
    }

    /// Aligns with `fine` Gauss–Newton iterations at the finest level and `coarse` at
    /// each coarser one, each ≥ 1.
    pub(super) fn set_iterations(&mut self, fine: usize, coarse: usize) {
        self.aligner.config.iterations = fine;
        self.aligner.config.coarse_iterations = coarse;
    }

    /// Each job's flow from the reprojection prior under the current estimate. A cell
    /// whose reprojection now lands within `keep_px` grid pixels of its previous target
    /// keeps that target and its weight: the alignment, started there, would end where
    /// it did before, confident or not (0: every cell is measured again).
    fn run(
        &mut self,
        graph: &Graph,
        pyramids: &[GrayPyramid],
        jobs: &mut [FlowJob],
        keep_px: f32,
    ) -> Result<(), FlowError> {
        for job in jobs {
            reprojection_prior(graph, job.i, job.j, &mut self.prior);
            let (src, dst) = (&pyramids[job.i], &pyramids[job.j]);
            self.keep.resize(self.prior.len(), false);
            let mut kept = 0;
            // A new edge has no measurement yet (every weight zero).
            let measured = job.weight.iter().any(|w| w[0] > 0.0 || w[1] > 0.0);
            for ((k, p), t) in self.keep.iter_mut().zip(&self.prior).zip(&job.target) {
                *k = measured && (p[0] - t[0]).hypot(p[1] - t[1]) < keep_px;
                kept += usize::from(*k);
            }
            self.cells += self.prior.len();
            self.kept += kept;
            // The edge's buffers go through the operator and back (nothing kept on a new
            // edge: every cell measured, as `flow` would).
            std::mem::swap(&mut self.field.target, &mut job.target);
            std::mem::swap(&mut self.field.weight, &mut job.weight);
            (self.field.width, self.field.height) = (graph.width, graph.height);
            let result = self
                .aligner
                .update(src, dst, &self.prior, &self.keep, &mut self.field);
            std::mem::swap(&mut self.field.target, &mut job.target);
            std::mem::swap(&mut self.field.weight, &mut job.weight);
            result?;
        }
        Ok(())
    }
}

/// The prior for edge `i → j` under the current estimate: each cell's reprojection
/// (the cell itself where it does not reproject).
fn reprojection_prior(g: &Graph, i: usize, j: usize, prior: &mut [[f32; 2]]) {
    let camera_j_from_camera_i =
        g.keyframes[j].camera_from_world * g.keyframes[i].camera_from_world.inverse();
    reproject_cells(
        &g.intrinsics,
        g.width,
        &camera_j_from_camera_i,
        &g.keyframes[i].disparity,
        prior,
    );
}

/// Every grid cell of a keyframe (`disparity` per cell) reprojected by
/// `camera_j_from_camera_i`, into `prior` (the cell itself where it does not
/// reproject): a flow operator's starting point.
pub(super) fn reproject_cells(
    k: &Pinhole,
    grid_width: usize,
    camera_j_from_camera_i: &Se3,
    disparity: &[f64],
    prior: &mut [[f32; 2]],
) {
    let frame = EdgeFrame::new(camera_j_from_camera_i);
    for ((u, p), &d) in prior.iter_mut().enumerate().zip(disparity) {
        let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
        *p = match reproject_point(k, &frame, x, y, d, 0.0) {
            Some(mu) => [mu[0] as f32, mu[1] as f32],
            None => [x as f32, y as f32],
        };
    }
}

/// The flow refresh of the window's edges: two workers, the edges between them, and
/// the jobs in flight.
#[derive(Debug)]
pub(super) struct EdgeRefresh {
    /// Two flow workers: the edges of a refresh are split between them.
    workers: [FlowWorker; 2],
    /// Edges being refreshed, their targets and weights moved out of the graph meanwhile.
    jobs: Vec<FlowJob>,
    /// `flow.refresh_keep_px`, grid pixels.
    keep_px: f32,
}

impl EdgeRefresh {
    /// The refresh of a tracker with `config` on a grid of `cells` cells.
    pub fn new(config: &TrackerConfig, cells: usize) -> Self {
        Self {
            workers: std::array::from_fn(|_| {
                let aligner = PatchAligner::new(AlignerConfig {
                    top_level: config.flow.levels - 1,
                    ..AlignerConfig::default()
                });
                FlowWorker::new(aligner, cells)
            }),
            jobs: Vec::new(),
            keep_px: config.flow.refresh_keep_px,
        }
    }

    /// The refresh aligns with `fine` and `coarse` Gauss–Newton iterations (once
    /// initialised: `flow.iterations` instead of the warm-up's thorough default).
    pub fn set_flow_iterations(&mut self, fine: usize, coarse: usize) {
        for w in &mut self.workers {
            w.set_iterations(fine, coarse);
        }
    }

    /// Cells refreshed so far, and of them those whose previous target was kept.
    pub fn cells(&self) -> (usize, usize) {
        let w = &self.workers;
        (w[0].cells + w[1].cells, w[0].kept + w[1].kept)
    }

    /// Recomputes the targets of every edge of `window` touching keyframe `from` or
    /// later, the edges split between two workers run side by side (each edge's flow is
    /// independent of the others, so the result is the same as one after the other).
    pub fn run(&mut self, window: &mut KeyframeWindow, from: usize) -> Result<(), FlowError> {
        for (e, edge) in window.graph.edges.iter_mut().enumerate() {
            if edge.i.max(edge.j) >= from {
                self.jobs.push(FlowJob {
                    edge: e,
                    i: edge.i,
                    j: edge.j,
                    target: std::mem::take(&mut edge.target),
                    weight: std::mem::take(&mut edge.weight),
                });
            }
        }
        let (graph, pyramids) = (&window.graph, &window.pyramids);
        let [w0, w1] = &mut self.workers;
        let half = self.jobs.len().div_ceil(2);
        let (left, right) = self.jobs.split_at_mut(half);
        let keep_px = self.keep_px;
        let (a, b) = rayon::join(
            || w0.run(graph, pyramids, left, keep_px),
            || w1.run(graph, pyramids, right, keep_px),
        );
        for job in self.jobs.drain(..) {
            let edge = &mut window.graph.edges[job.edge];
            edge.target = job.target;
            edge.weight = job.weight;
        }
        a.and(b)
    }
}
