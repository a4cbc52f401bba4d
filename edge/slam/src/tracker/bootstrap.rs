//! The intrinsics bootstrap of a calibration-free start (paper Sec. III-A item 1): with
//! the principal point at the image centre, the warm-up window is solved at a sweep of
//! fixed focal lengths and the one whose solution reprojects the flow best wins. Every
//! candidate sees the same flow targets (measured from the images alone, before any
//! pose exists), so the scores differ only by the intrinsics: a coarse sweep over
//! 30°–120° of horizontal field of view on a log scale, a finer one around the best,
//! and a parabola through the best fine point and its neighbours. The same score then
//! refines the focal length and the principal point together, one axis at a time in
//! small steps (why: docs/design-notes.md). The solves use a Geman–McClure kernel and the
//! score is a trimmed mean, so that people walking through the first frames do not
//! choose the intrinsics.

use super::correspondence::MIN_WEIGHT;
use super::error::TrackError;
use super::lines::window_lines;
use super::observability::{
    ObservedBy, PRIOR_LOG_FOCAL_SIGMA, PRIOR_PRINCIPAL_POINT_SHARE, Unobserved,
    principal_point_sigma, score_sigma, unobserved,
};
use super::search::{argmin, parabola_vertex, trimmed_mean};
use super::solver::{SolveRequest, WindowSolve};
use crate::ba::Graph;
use crate::ba::project::{EdgeFrame, reproject_point};
use crate::kernel::Kernel;
use rvipe_calib::{LineFocal, Pinhole, Se3};

/// Horizontal field of view the coarse sweep covers, degrees.
pub const SWEEP_FOV_DEG: [f64; 2] = [30.0, 120.0];
/// Focal lengths of the coarse sweep (log-spaced over [`SWEEP_FOV_DEG`]).
const COARSE: usize = 10;
/// The fine sweep divides a coarse step into this many.
const FINE: usize = 3;
/// The refinement's step of the focal length (log scale: 2%).
const REFINE_LOG_F: f64 = 0.02;
/// The refinement's step of the principal point, as a share of the image width.
const REFINE_PP: f64 = 0.015;
/// Steps the refinement walks along one axis in one round at most.
const REFINE_WALK: usize = 3;
/// The share by which the refinement's first step along an axis (cx, cy, ln f) must
/// lower the score to be taken (after it, any gain counts): where the score is flat in
/// an axis, its start (the image centre, the sweep's focal length) is the better guess.
const REFINE_GAIN: [f64; 3] = [0.03, 0.03, 0.01];
/// Rounds of the refinement over its three axes at most (it stops earlier once a
/// round walks no axis).
const REFINE_ROUNDS: usize = 3;

/// The mean squared reprojection error (grid pixels) of the best [`super::search::TRIM`] share of the
/// confident correspondences of every edge under the current estimate; `squares` is
/// scratch.
fn trimmed_error(graph: &Graph, squares: &mut Vec<f64>) -> f64 {
    squares.clear();
    for edge in &graph.edges {
        let frame = EdgeFrame::new(&graph.relative_pose(edge));
        let disparity = &graph.keyframes[edge.i].disparity;
        for (u, (t, w)) in edge.target.iter().zip(&edge.weight).enumerate() {
            if w[0].min(w[1]) <= MIN_WEIGHT {
                continue;
            }
            let (x, y) = ((u % graph.width) as f64, (u / graph.width) as f64);
            let r2 = match reproject_point(&graph.intrinsics, &frame, x, y, disparity[u], 0.0) {
                Some(mu) => (f64::from(t[0]) - mu[0]).powi(2) + (f64::from(t[1]) - mu[1]).powi(2),
                None => f64::INFINITY,
            };
            squares.push(r2);
        }
    }
    trimmed_mean(squares)
}

/// The mean length (grid pixels) of the confident correspondences of every edge (0
/// without any).
fn mean_flow(graph: &Graph) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for edge in &graph.edges {
        for (u, (t, w)) in edge.target.iter().zip(&edge.weight).enumerate() {
            if w[0].min(w[1]) > MIN_WEIGHT {
                let (x, y) = ((u % graph.width) as f64, (u / graph.width) as f64);
                sum += (f64::from(t[0]) - x).hypot(f64::from(t[1]) - y);
                n += 1;
            }
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Every keyframe's pose and disparities.
pub(super) type State = Vec<(Se3, Vec<f64>)>;

/// Intrinsics with one focal length: `[cx, cy, ln f]`, full-resolution pixels.
pub(super) type Calibration = [f64; 3];

/// A solved candidate: its intrinsics, score and state.
pub(super) type Solved = (Calibration, f64, State);

/// What the bootstrap tried and chose.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FocalSweep {
    /// `(focal length, score)` of every candidate of the sweep (principal point at the
    /// image centre) in the order tried: full-resolution pixels, and the trimmed mean
    /// squared reprojection error (grid pixels²) after its solve.
    pub candidates: Vec<(f64, f64)>,
    /// The sweep's focal length, full-resolution pixels.
    pub swept_focal: f64,
    /// `[focal length, cx, cy, score]` of every candidate of the refinement (none where
    /// the window stood still: see `window_flow`).
    pub refinement: Vec<[f64; 4]>,
    /// The mean length of the warm-up edges' confident correspondences, grid pixels.
    /// Below half the keyframe threshold (keyframes the flow rules would not have made:
    /// a camera standing still) the principal point stays at the image centre, as the
    /// flow cannot place it (docs/design-notes.md).
    pub window_flow: f64,
    /// The chosen focal length, full-resolution pixels.
    pub focal: f64,
    /// The chosen principal point, full-resolution pixels.
    pub principal_point: [f64; 2],
    /// The rotation-only check once the window was first full (none before).
    pub rotation_check: Option<super::rotation::RotationCheck>,
    /// `σ(ln f)` of the sweep's estimate from its score's curvature (none: the score
    /// does not curve; see [`score_sigma`]).
    #[serde(default)]
    pub log_focal_sigma: Option<f64>,
    /// Why the sweep's estimate was not taken and the prior kept (none: it was taken).
    #[serde(default)]
    pub unobserved: Option<Unobserved>,
    /// The focal length the prior gives (the default field of view or a seed), pixels.
    #[serde(default)]
    pub prior_focal: f64,
    /// What determined the focal length in the end.
    #[serde(default)]
    pub observed_by: ObservedBy,
    /// `σ` of the principal point's `[cx, cy]`, full-resolution pixels: the
    /// refinement's score curvature along each axis combined with the prior's
    /// ([`PRIOR_PRINCIPAL_POINT_SHARE`] of the image's size; the prior's alone where
    /// the refinement did not run or its score does not curve).
    #[serde(default)]
    pub principal_point_sigma: Option<[f64; 2]>,
    /// What the window's straight lines said of the focal length, where the motion left
    /// it unobserved and no seed was given (none: not asked).
    #[serde(default)]
    pub lines: Option<LineFocal>,
}

impl FocalSweep {
    /// `σ` of the focal length in use, pixels: the sweep's where the motion gave it,
    /// the rotation check's where that replaced it, the lines' where they gave it, the
    /// prior's where the prior is kept;
    /// none where the score does not curve.
    pub fn focal_sigma(&self, focal: f64) -> Option<f64> {
        match self.observed_by {
            ObservedBy::Motion => self.log_focal_sigma.map(|s| s * focal),
            ObservedBy::Prior => Some(PRIOR_LOG_FOCAL_SIGMA * focal),
            ObservedBy::Lines => self
                .lines
                .as_ref()
                .and_then(|l| l.log_focal_sigma)
                .map(|s| s * focal),
            ObservedBy::Rotation => self
                .rotation_check
                .as_ref()
                .and_then(|r| r.log_focal_sigma)
                .map(|s| s * focal),
        }
    }
}

impl WindowSolve<'_> {
    /// Focal length `exp(ln f)` with the principal point at the image centre.
    fn centred(&self, log_f: f64) -> Calibration {
        [
            0.5 * (self.width as f64 - 1.0),
            0.5 * (self.height as f64 - 1.0),
            log_f,
        ]
    }

    /// The prior's `[cx, cy, ln f]` (full-resolution pixels): the seed where one was
    /// given, otherwise `initial_fov_deg` at the image centre.
    pub(super) fn prior_calibration(&self) -> Calibration {
        let c = &self.config.calibration;
        match c.initial_intrinsics {
            Some(k) => [k.cx, k.cy, k.fx.ln()],
            None => {
                let w = self.width as f64;
                self.centred((0.5 * w / (0.5 * c.initial_fov_deg.to_radians()).tan()).ln())
            }
        }
    }

    pub(super) fn set_calibration(&mut self, [cx, cy, log_f]: Calibration) {
        let f = log_f.exp();
        self.window.graph.intrinsics = Pinhole::new(f, f, cx, cy).scaled(1.0 / 8.0);
    }

    /// The keyframes' poses and disparities.
    pub(super) fn snapshot(&self) -> State {
        self.window
            .graph
            .keyframes
            .iter()
            .map(|k| (k.camera_from_world, k.disparity.clone()))
            .collect()
    }

    pub(super) fn restore(&mut self, state: &State) {
        for (k, (pose, disparity)) in self.window.graph.keyframes.iter_mut().zip(state) {
            k.camera_from_world = *pose;
            k.disparity.copy_from_slice(disparity);
        }
    }

    /// The window solved at `calibration` from `start`: its score and state.
    pub(super) fn solve_at(
        &mut self,
        calibration: Calibration,
        start: &State,
        iterations: usize,
        squares: &mut Vec<f64>,
    ) -> Result<(f64, State), TrackError> {
        self.restore(start);
        self.set_calibration(calibration);
        // Geman–McClure (Huber at 0.5 px let the walking scenes' people pull the focal
        // length 14–21% low).
        let request = SolveRequest {
            kernel: Kernel::Barron {
                alpha: -2.0,
                scale_px: self.config.calibration.sweep_scale_px,
            },
            // Every candidate runs all its iterations, so their errors compare.
            min_decrease: 0.0,
            // Nor does one candidate's dynamic evidence weigh the next's.
            dynamic_cells: false,
            ..self.request(iterations, 1)
        };
        self.solve(request)?;
        Ok((trimmed_error(&self.window.graph, squares), self.snapshot()))
    }

    /// Sweeps the focal length over the warm-up window (see the module) and leaves the
    /// graph at the chosen focal length's solution. Each coarse candidate is solved from
    /// the warm-up's starting state and from the previous candidate's solution,
    /// keeping the better (why: docs/design-notes.md); the fine ones start from the
    /// best coarse solution.
    pub(super) fn bootstrap_focal(&mut self, iterations: usize) -> Result<FocalSweep, TrackError> {
        self.refresh.run(self.window, 0)?;
        let start = self.snapshot();
        let w = self.width as f64;
        let focal_of = |fov_deg: f64| 0.5 * w / (0.5 * fov_deg.to_radians()).tan();
        let (wide, narrow) = (focal_of(SWEEP_FOV_DEG[1]), focal_of(SWEEP_FOV_DEG[0]));
        let step = (narrow / wide).ln() / (COARSE - 1) as f64;
        let mut squares = Vec::new();
        let mut points: Vec<(f64, f64)> = Vec::with_capacity(COARSE + 2 * FINE);
        let mut states: Vec<State> = Vec::with_capacity(COARSE + 2 * FINE);
        for k in 0..COARSE {
            let log_f = wide.ln() + k as f64 * step;
            let at = self.centred(log_f);
            let mut best = self.solve_at(at, &start, iterations, &mut squares)?;
            if let Some(previous) = states.last() {
                let warm = self.solve_at(at, previous, iterations, &mut squares)?;
                if warm.0 < best.0 || best.0.is_nan() {
                    best = warm;
                }
            }
            points.push((log_f, best.0));
            states.push(best.1);
        }
        let coarse_best = argmin(&points);
        let centre = points[coarse_best].0;
        let fine = step / FINE as f64;
        let mut fine_states = Vec::with_capacity(2 * FINE);
        for k in (1..FINE).flat_map(|k| [-(k as f64), k as f64]) {
            let log_f = centre + k * fine;
            let from = &states[coarse_best];
            let (score, state) =
                self.solve_at(self.centred(log_f), from, iterations, &mut squares)?;
            points.push((log_f, score));
            fine_states.push(state);
        }
        states.extend(fine_states);
        // The best on the fine grid and its two neighbours (coarse points included).
        let mut near: Vec<usize> = (0..points.len())
            .filter(|&k| (points[k].0 - centre).abs() <= step + 1e-9)
            .collect();
        near.sort_by(|&a, &b| points[a].0.total_cmp(&points[b].0));
        let scores: Vec<(f64, f64)> = near.iter().map(|&k| points[k]).collect();
        let b = argmin(&scores);
        let best = near[b];
        let mut chosen = (
            self.centred(points[best].0),
            points[best].1,
            states.swap_remove(best),
        );
        if b > 0 && b + 1 < near.len() {
            let vertex = parabola_vertex(scores[b - 1].1, scores[b].1, scores[b + 1].1);
            let at = self.centred(points[best].0 + fine * vertex);
            let (score, solved) = self.solve_at(at, &chosen.2, iterations, &mut squares)?;
            if score <= chosen.1 {
                chosen = (at, score, solved);
            }
        }
        let swept_focal = chosen.0[2].exp();
        let mut refinement = Vec::new();
        let window_flow = mean_flow(&self.window.graph);
        let still = window_flow < 0.5 * f64::from(self.config.keyframes.flow);
        let sigma = score_sigma(&points, step);
        let why = unobserved(coarse_best, COARSE, sigma);
        let prior = self.prior_calibration();
        // Where the motion does not tell the focal length and no seed was given, the
        // window's straight lines may; otherwise the prior's, never a bound.
        let lines = (why.is_some() && self.config.calibration.initial_intrinsics.is_none())
            .then(|| window_lines(self.window, self.width, self.height));
        let line_focal = lines.as_ref().and_then(LineFocal::observed);
        if why.is_some() {
            let fallback = line_focal.map_or(prior, |f| self.centred(f.ln()));
            let (score, state) = self.solve_at(fallback, &chosen.2, iterations, &mut squares)?;
            chosen = (fallback, score, state);
        } else if self.config.calibration.refine_principal_point && !still {
            chosen = self.refine_calibration(chosen, iterations, &mut squares, &mut refinement)?;
        }
        let (calibration @ [cx, cy, log_f], _, state) = chosen;
        let reach = 1.5 * REFINE_PP * w;
        let size = [w, self.height as f64];
        // The score's σ combined with the prior's (the refinement leaves an axis at the
        // centre unless the score gains clearly): (σ_score⁻² + σ_prior⁻²)^(−1/2).
        let principal_point_sigma = [0, 1].map(|axis| {
            let s = principal_point_sigma(&refinement, [log_f.exp(), cx, cy], axis, reach);
            let prior = PRIOR_PRINCIPAL_POINT_SHARE * size[axis];
            (s.powi(-2) + prior.powi(-2)).powf(-0.5)
        });
        self.set_calibration(calibration);
        self.restore(&state);
        Ok(FocalSweep {
            candidates: points.iter().map(|p| (p.0.exp(), p.1)).collect(),
            swept_focal,
            refinement,
            window_flow,
            focal: log_f.exp(),
            principal_point: [cx, cy],
            rotation_check: None,
            log_focal_sigma: sigma.is_finite().then_some(sigma),
            unobserved: why,
            prior_focal: prior[2].exp(),
            observed_by: match (why, line_focal) {
                (None, _) => ObservedBy::Motion,
                (Some(_), Some(_)) => ObservedBy::Lines,
                (Some(_), None) => ObservedBy::Prior,
            },
            lines,
            principal_point_sigma: Some(principal_point_sigma),
        })
    }

    /// Refines the focal length and the principal point from the sweep's solution by
    /// the sweep's score, one axis at a time (cx, cy, ln f): the best point and its
    /// neighbours a step away are solved from the best state (so that all three ran
    /// the same iterations); where a neighbour is better the search walks on that way
    /// (at most [`REFINE_WALK`] steps), otherwise it tries the parabola's vertex. An
    /// axis's first move needs the gain [`REFINE_GAIN`], and the focal length moves only
    /// once the principal point has (the sweep chose it for the centre:
    /// docs/design-notes.md).
    /// Rounds repeat until one walks no axis. Every candidate is logged in `tried` as
    /// `[f, cx, cy, score]`.
    pub(super) fn refine_calibration(
        &mut self,
        mut best: Solved,
        iterations: usize,
        squares: &mut Vec<f64>,
        tried: &mut Vec<[f64; 4]>,
    ) -> Result<Solved, TrackError> {
        let pp_step = REFINE_PP * self.width as f64;
        let steps = [pp_step, pp_step, REFINE_LOG_F];
        let mut solve = |parts: &mut Self, from: &Solved, axis: usize, delta: f64| {
            let mut at = from.0;
            at[axis] += delta;
            let (score, state) = parts.solve_at(at, &from.2, iterations, squares)?;
            tried.push([at[2].exp(), at[0], at[1], score]);
            Ok::<Solved, TrackError>((at, score, state))
        };
        let mut moved = [false; 3];
        for _ in 0..REFINE_ROUNDS {
            let mut walked = false;
            for (axis, &step) in steps.iter().enumerate() {
                if axis == 2 && !(moved[0] || moved[1]) {
                    continue;
                }
                let gain = if moved[axis] { 0.0 } else { REFINE_GAIN[axis] };
                let better = |a: &Solved, b: &Solved| a.1 < b.1 * (1.0 - gain);
                let centre = solve(self, &best, axis, 0.0)?;
                let below = solve(self, &best, axis, -step)?;
                let above = solve(self, &best, axis, step)?;
                let (low, high) = (below.1, above.1);
                let (sign, side) = if low <= high {
                    (-1.0, below)
                } else {
                    (1.0, above)
                };
                if better(&side, &centre) {
                    best = side;
                    (walked, moved[axis]) = (true, true);
                    for _ in 1..REFINE_WALK {
                        let next = solve(self, &best, axis, sign * step)?;
                        if !better(&next, &best) {
                            break;
                        }
                        best = next;
                    }
                    continue;
                }
                let vertex = parabola_vertex(low, centre.1, high);
                best = centre;
                if vertex != 0.0 {
                    let at_vertex = solve(self, &best, axis, vertex * step)?;
                    if better(&at_vertex, &best) {
                        best = at_vertex;
                        moved[axis] = true;
                    }
                }
            }
            if !walked {
                break;
            }
        }
        Ok(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parabola_vertex_sits_at_the_minimum() {
        // (x - 0.3)^2 at -1, 0, 1.
        let v = parabola_vertex(1.69, 0.09, 0.49);
        assert!((v - 0.3).abs() < 1e-12, "{v}");
        assert_eq!(parabola_vertex(1.0, 1.0, 1.0), 0.0);
        assert_eq!(parabola_vertex(0.0, 1.0, 0.0), 0.0);
        assert_eq!(parabola_vertex(10.0, 0.0, 0.0), 0.5);
    }

    #[test]
    fn argmin_skips_nan() {
        assert_eq!(argmin(&[(0.0, f64::NAN), (1.0, 2.0), (2.0, 1.0)]), 2);
        assert_eq!(argmin(&[(0.0, 1.0), (1.0, 1.0)]), 0);
    }
}
