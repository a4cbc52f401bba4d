//! A camera that turns in place: its focal length again, from the full window's
//! correspondences under a rotation-only model.
//!
//! Between two views of a turning camera the flow is the homography `K R K⁻¹`, which
//! depends on the focal length but not on depth: per edge the best rotation between the
//! unit rays of its confident correspondences (Kabsch), scored by the trimmed mean
//! squared reprojection error, which also tells a rotation from a translation. Once the
//! window is full for the first time (nothing fused or written yet) the rotation-only
//! focal length replaces the swept one where the motion is a rotation, is refined by the
//! full window's BA score (translation and depth free: a turning camera that also
//! translates a few centimetres), and the window is solved again. Where the fit from
//! the sweep's intrinsics is no rotation it also starts from the prior's, and a fit
//! from there that is nearly a rotation is weighed against the sweep's estimate by the
//! window's BA score. Why, with the runs that showed it: `docs/rotation-check.md`.

use super::correspondence::MIN_WEIGHT;
use super::error::TrackError;
use super::input::GRID_CELL_PX;
use super::observability::score_sigma;
use super::search::{argmin, parabola_vertex, trimmed_mean};
use super::solver::WindowSolve;
use crate::ba::Graph;
use nalgebra::{Matrix3, Vector3};
use rvipe_calib::Pinhole;

/// The rotation-only score (grid pixels²) below which the motion counts as a rotation.
const ROTATION_SCORE_MAX: f64 = 0.01;
/// The rotation-only score (grid pixels²) below which the prior's fit, where the
/// sweep's was no rotation, is weighed against the sweep by the window's BA score.
const NEAR_ROTATION_SCORE_MAX: f64 = 0.05;
/// The step of `ln f` in the search.
const STEP_LOG_F: f64 = 0.01;
/// Correspondences per edge the score uses at most.
const RAYS_PER_EDGE: usize = 256;
/// Relative change of the focal length below which the window is left as it is.
const MIN_CHANGE: f64 = 0.003;
/// The turn (degrees) the window's largest edge rotation must reach: over a few
/// degrees the score hardly depends on the focal length.
const MIN_TURN_DEG: f64 = 5.0;
/// Steps of [`STEP_LOG_F`] either side of the fit whose scores give its `σ(ln f)`.
const SIGMA_STEPS: i32 = 5;

/// What the rotation-only check found once the window was first full.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RotationCheck {
    /// The focal length before it, full-resolution pixels.
    pub focal_before: f64,
    /// The rotation-only fit's best focal length, full-resolution pixels.
    pub focal_rotation: f64,
    /// The principal point before it, full-resolution pixels.
    pub principal_point_before: [f64; 2],
    /// The rotation-only fit's best principal point, full-resolution pixels.
    pub principal_point_rotation: [f64; 2],
    /// Its score: the trimmed mean squared residual, grid pixels².
    pub score: f64,
    /// The largest rotation between two keyframes of an edge under it, degrees.
    pub turn_deg: f64,
    /// Whether the motion counted as a rotation and its intrinsics replaced the sweep's.
    pub applied: bool,
    /// `σ(ln f)` of the fit from its score's curvature in `ln f`, the principal point
    /// held (as the sweep's: `observability::log_focal_sigma`); none where it does not
    /// curve.
    #[serde(default)]
    pub log_focal_sigma: Option<f64>,
    /// `[focal length, cx, cy, score]` (full-resolution pixels, grid pixels²) of every
    /// candidate of the BA refinement of the fit where it applied (`rotation_refine`);
    /// the window's intrinsics in the end are `intrinsics.json`'s.
    #[serde(default)]
    pub refinement: Vec<[f64; 4]>,
    /// Whether the fit started from the prior's intrinsics rather than the sweep's (the
    /// fit from the sweep's was no rotation, the prior's scored lower).
    #[serde(default)]
    pub from_prior: bool,
    /// The window's BA scores (the sweep's trimmed error, grid pixels²) at the sweep's
    /// intrinsics and at the prior's fit, where that fit was nearly a rotation (below
    /// [`NEAR_ROTATION_SCORE_MAX`]) and these decided; the fit applies where it scores
    /// lower.
    #[serde(default)]
    pub ba_scores: Option<[f64; 2]>,
}

/// Per edge, up to [`RAYS_PER_EDGE`] of its confident correspondences (evenly spread):
/// source cell and target, grid pixels. Chosen once per check; only their rays depend
/// on the intrinsics searched.
pub(super) type Samples = Vec<Vec<([f64; 2], [f32; 2])>>;

/// Source and target unit rays of an edge's samples.
type Rays = Vec<(Vector3<f64>, Vector3<f64>)>;

/// The samples of every edge of `graph`.
pub(super) fn sample(graph: &Graph) -> Samples {
    let confident = |w: &[f32; 2]| w[0].min(w[1]) > MIN_WEIGHT;
    graph
        .edges
        .iter()
        .map(|edge| {
            let count = edge.weight.iter().filter(|w| confident(w)).count();
            let stride = count.div_ceil(RAYS_PER_EDGE).max(1);
            let cells = edge.target.iter().zip(&edge.weight).enumerate();
            cells
                .filter(|(_, (_, w))| confident(w))
                .step_by(stride)
                .map(|(u, (t, _))| {
                    let (x, y) = ((u % graph.width) as f64, (u / graph.width) as f64);
                    ([x, y], *t)
                })
                .collect()
        })
        .collect()
}

/// The rays of one edge's samples at focal length `f` and principal point `(cx, cy)`
/// (grid pixels), into `rays`, and the rotation that best takes the source rays onto
/// the target ones (Kabsch); `None` with fewer than three.
fn edge_rotation(
    samples: &[([f64; 2], [f32; 2])],
    f: f64,
    (cx, cy): (f64, f64),
    rays: &mut Rays,
) -> Option<Matrix3<f64>> {
    let ray = |x: f64, y: f64| Vector3::new((x - cx) / f, (y - cy) / f, 1.0).normalize();
    rays.clear();
    rays.extend(
        samples
            .iter()
            .map(|([x, y], t)| (ray(*x, *y), ray(f64::from(t[0]), f64::from(t[1])))),
    );
    if rays.len() < 3 {
        return None;
    }
    let h: Matrix3<f64> = rays.iter().map(|(a, b)| a * b.transpose()).sum();
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Some(v_t.transpose() * d * u.transpose())
}

/// The largest angle (degrees) of the edges' best rotations at `[cx, cy, ln f]`.
fn largest_turn_deg(samples: &Samples, c: [f64; 3]) -> f64 {
    let mut rays = Vec::new();
    samples
        .iter()
        .filter_map(|e| edge_rotation(e, c[2].exp(), (c[0], c[1]), &mut rays))
        .map(|r| {
            ((r.trace() - 1.0) * 0.5)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        })
        .fold(0.0, f64::max)
}

/// The trimmed mean squared residual (grid pixels², the sweep's trim) of the best
/// rotation per edge between the rays of its samples at focal length `f` (grid pixels)
/// and principal point `(cx, cy)`; `squares` and `rays` are scratch.
fn rotation_score(
    samples: &Samples,
    f: f64,
    (cx, cy): (f64, f64),
    squares: &mut Vec<f64>,
    rays: &mut Rays,
) -> f64 {
    squares.clear();
    for edge in samples {
        let Some(rotation) = edge_rotation(edge, f, (cx, cy), rays) else {
            continue;
        };
        for ((a, _), (_, t)) in rays.iter().zip(edge) {
            let p = rotation * a;
            let r2 = if p.z > 1e-9 {
                let (x, y) = (f * p.x / p.z + cx, f * p.y / p.z + cy);
                (f64::from(t[0]) - x).powi(2) + (f64::from(t[1]) - y).powi(2)
            } else {
                f64::INFINITY
            };
            squares.push(r2);
        }
    }
    trimmed_mean(squares)
}

/// `σ(ln f)` of the rotation-only fit at `c` (`[cx, cy, ln f]`, grid pixels) from the
/// scores [`SIGMA_STEPS`] steps either side in `ln f`; infinite where they do not curve.
fn fit_log_focal_sigma(samples: &Samples, c: [f64; 3]) -> f64 {
    let (mut squares, mut rays) = (Vec::new(), Vec::new());
    let points: Vec<(f64, f64)> = (-SIGMA_STEPS..=SIGMA_STEPS)
        .map(|s| {
            let log_f = c[2] + f64::from(s) * STEP_LOG_F;
            let score = rotation_score(samples, log_f.exp(), (c[0], c[1]), &mut squares, &mut rays);
            (log_f, score)
        })
        .collect();
    score_sigma(&points, f64::from(SIGMA_STEPS) * STEP_LOG_F)
}

/// One axis of the coordinate search: `[cx, cy, ln f]` in grid pixels, its step and
/// the steps either side.
const AXES: [(f64, i32); 3] = [(0.4, 10), (0.4, 10), (STEP_LOG_F, 10)];
/// Rounds over the three axes at most.
const ROUNDS: usize = 4;

/// The rotation-only fit from `start` (`[cx, cy, ln f]`, grid pixels): the best
/// calibration, its score, and whether a line of the last round had its minimum on
/// its end (no minimum in reach).
fn fit_rotation(samples: &Samples, start: [f64; 3]) -> ([f64; 3], f64, bool) {
    let (mut squares, mut rays) = (Vec::new(), Vec::new());
    let mut score_at =
        |c: [f64; 3]| rotation_score(samples, c[2].exp(), (c[0], c[1]), &mut squares, &mut rays);
    let mut c = start;
    let mut score = score_at(c);
    let mut on_edge = false;
    for _ in 0..ROUNDS {
        let before = c;
        // Judged on the last round: an earlier line may end on its edge on the way.
        on_edge = false;
        for (axis, &(step, n)) in AXES.iter().enumerate() {
            let line: Vec<(f64, f64)> = (-n..=n)
                .map(|s| {
                    let mut at = c;
                    at[axis] = c[axis] + f64::from(s) * step;
                    (at[axis], score_at(at))
                })
                .collect();
            let best = argmin(&line);
            let mut value = line[best].0;
            if best > 0 && best + 1 < line.len() {
                let (a, b, cc) = (line[best - 1].1, line[best].1, line[best + 1].1);
                value += step * parabola_vertex(a, b, cc);
            } else {
                on_edge = true;
            }
            let mut at = c;
            at[axis] = value;
            let s = score_at(at);
            if s <= score {
                (c, score) = (at, s);
            }
        }
        if before == c {
            break;
        }
    }
    (c, score, on_edge)
}

impl WindowSolve<'_> {
    /// The rotation-only check (see the module): where the window's motion is a
    /// rotation, the focal length and principal point that fit it best (a coordinate
    /// search over `cx`, `cy`, `ln f`) replace the current ones and the window is
    /// solved again.
    pub(super) fn check_rotation(&mut self) -> Result<RotationCheck, TrackError> {
        let k = self.window.graph.intrinsics;
        let samples = sample(&self.window.graph);
        let (mut c, mut score, mut on_edge) = fit_rotation(&samples, [k.cx, k.cy, k.fx.ln()]);
        // A sweep that went wrong can leave the fit in a far minimum: where it is not a
        // rotation from there, the fit also starts from the prior; the better score wins.
        let mut from_prior = false;
        if on_edge || score >= ROTATION_SCORE_MAX {
            let [cx, cy, log_f] = self.prior_calibration();
            let prior = Pinhole::new(log_f.exp(), log_f.exp(), cx, cy).scaled(1.0 / GRID_CELL_PX);
            let again = fit_rotation(&samples, [prior.cx, prior.cy, prior.fx.ln()]);
            if again.1 < score {
                (c, score, on_edge, from_prior) = (again.0, again.1, again.2, true);
            }
        }
        let (focal, f0) = (c[2].exp(), k.fx);
        let changed = (focal / f0 - 1.0).abs() > MIN_CHANGE
            || (c[0] - k.cx).abs() > 0.1
            || (c[1] - k.cy).abs() > 0.1;
        let turn_deg = largest_turn_deg(&samples, c);
        let sigma = fit_log_focal_sigma(&samples, c);
        let fit_holds = !on_edge && turn_deg >= MIN_TURN_DEG && changed;
        let (before, fitted) = (
            k.scaled(GRID_CELL_PX),
            Pinhole::new(focal, focal, c[0], c[1]).scaled(GRID_CELL_PX),
        );
        // The prior's fit, nearly a rotation (the camera translates too), against the
        // sweep's estimate: the window's BA score decides.
        let near_rotation = (ROTATION_SCORE_MAX..NEAR_ROTATION_SCORE_MAX).contains(&score);
        let mut ba_scores = None;
        if fit_holds && from_prior && near_rotation {
            let current = [before.cx, before.cy, before.fx.ln()];
            ba_scores = Some(self.ba_scores(current, [fitted.cx, fitted.cy, fitted.fx.ln()])?);
        }
        let ba_prefers_fit = ba_scores.is_some_and(|[sweep, fit]| fit < sweep);
        let applied = fit_holds && (score < ROTATION_SCORE_MAX || ba_prefers_fit);
        let mut refinement = Vec::new();
        if applied {
            let ratio = focal / f0;
            self.window.graph.intrinsics = Pinhole::new(k.fx * ratio, k.fy * ratio, c[0], c[1]);
            self.solve_again()?;
            if self.config.calibration.rotation_refine {
                self.refine_rotation_fit([fitted.cx, fitted.cy, fitted.fx.ln()], &mut refinement)?;
            }
        }
        Ok(RotationCheck {
            focal_before: before.fx,
            focal_rotation: fitted.fx,
            principal_point_before: [before.cx, before.cy],
            principal_point_rotation: [fitted.cx, fitted.cy],
            score,
            turn_deg,
            applied,
            log_focal_sigma: sigma.is_finite().then_some(sigma),
            refinement,
            from_prior,
            ba_scores,
        })
    }

    /// The window's BA scores (the sweep's, grid pixels²) solved at `current` and at
    /// `fit` (`[cx, cy, ln f]`, full-resolution pixels) from its state now, which, with
    /// the intrinsics, it is left in.
    fn ba_scores(&mut self, current: [f64; 3], fit: [f64; 3]) -> Result<[f64; 2], TrackError> {
        let (state, intrinsics) = (self.snapshot(), self.window.graph.intrinsics);
        let iterations = self.config.calibration.sweep_iterations;
        let mut squares = Vec::new();
        let (at_current, _) = self.solve_at(current, &state, iterations, &mut squares)?;
        let (at_fit, _) = self.solve_at(fit, &state, iterations, &mut squares)?;
        self.restore(&state);
        self.window.graph.intrinsics = intrinsics;
        Ok([at_current, at_fit])
    }

    /// Refines the rotation-only fit's `[cx, cy, ln f]` (full-resolution pixels) by the
    /// full window's BA score, translation and depth free (the sweep's refinement, from
    /// the window solved at the fit), logging every candidate in `tried`, and solves the
    /// window again at the result.
    fn refine_rotation_fit(
        &mut self,
        fit: [f64; 3],
        tried: &mut Vec<[f64; 4]>,
    ) -> Result<(), TrackError> {
        let mut squares = Vec::new();
        let start = (fit, f64::INFINITY, self.snapshot());
        let iterations = self.config.calibration.sweep_iterations;
        let (calibration, _, state) =
            self.refine_calibration(start, iterations, &mut squares, tried)?;
        self.set_calibration(calibration);
        self.restore(&state);
        self.solve_again()
    }

    /// The window solved again at its current intrinsics: two rounds of a flow refresh
    /// and a 30-iteration solve.
    fn solve_again(&mut self) -> Result<(), TrackError> {
        for _ in 0..2 {
            self.refresh.run(self.window, 0)?;
            self.solve(self.request(30, 1))?;
        }
        Ok(())
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::ba::{Edge, Keyframe};
    use nalgebra::Vector6;
    use rvipe_calib::Se3;

    /// A 80×60 grid seeing a scene 2–4 m away from cameras turned by up to ~12° times
    /// `turn` (and moved by `step` m each), with every correspondence exact under
    /// `truth`.
    pub(in crate::tracker) fn window(truth: Pinhole, step: f64, turn: f64) -> Graph {
        let (w, h) = (80, 60);
        let poses: Vec<Se3> = (0..6)
            .map(|k| {
                let t = k as f64;
                Se3::exp(&Vector6::new(
                    step * t,
                    0.3 * step * t,
                    0.0,
                    0.02 * turn * t,
                    0.035 * turn * t,
                    0.01 * turn * t,
                ))
            })
            .collect();
        let depth = |u: usize| 2.0 + ((u * 37) % 100) as f64 / 50.0;
        let keyframes: Vec<Keyframe> = poses
            .iter()
            .map(|p| Keyframe {
                camera_from_world: *p,
                disparity: (0..w * h).map(|u| 1.0 / depth(u)).collect(),
                disparity_prior: None,
                embeddings: None,
            })
            .collect();
        let mut edges = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                if i == j {
                    continue;
                }
                let relative = poses[j] * poses[i].inverse();
                let mut target = vec![[0.0; 2]; w * h];
                let mut weight = vec![[0.0; 2]; w * h];
                for u in 0..w * h {
                    let (x, y) = ((u % w) as f64, (u / w) as f64);
                    let z = depth(u);
                    let p = Vector3::new(
                        (x - truth.cx) / truth.fx * z,
                        (y - truth.cy) / truth.fy * z,
                        z,
                    );
                    let q = relative.transform_point(&p);
                    let (tx, ty) = (
                        truth.fx * q.x / q.z + truth.cx,
                        truth.fy * q.y / q.z + truth.cy,
                    );
                    if q.z > 0.1 && tx >= 0.0 && ty >= 0.0 && tx < w as f64 && ty < h as f64 {
                        target[u] = [tx as f32, ty as f32];
                        weight[u] = [1.0, 1.0];
                    }
                }
                edges.push(Edge {
                    i,
                    j,
                    target,
                    weight,
                });
            }
        }
        Graph {
            width: w,
            height: h,
            intrinsics: truth,
            keyframes,
            edges,
        }
    }

    #[test]
    fn a_turning_camera_gives_its_focal_length_and_principal_point() {
        // walking_rpy's camera at grid scale: principal point 1.2 grid px from the
        // centre; the start 3% low at the centre.
        let truth = Pinhole::new(66.9, 66.9, 40.6, 28.2);
        let samples = sample(&window(truth, 0.0, 1.0));
        let start = [39.5, 29.5, (0.97 * truth.fx).ln()];
        assert!(
            rotation_score(
                &samples,
                truth.fx,
                (truth.cx, truth.cy),
                &mut Vec::new(),
                &mut Vec::new()
            ) < 1e-8
        );
        let (c, score, on_edge) = fit_rotation(&samples, start);
        // Keyframes 0 and 5 are (0.10, 0.175, 0.05) rad apart: 11.90°.
        let turn = largest_turn_deg(&samples, c);
        assert!((turn - 11.90).abs() < 0.02, "{turn}");
        assert!(!on_edge && score < 1e-4, "{score}");
        assert!(
            (c[2].exp() / truth.fx - 1.0).abs() < 0.003,
            "focal {}",
            c[2].exp()
        );
        assert!(
            (c[0] - truth.cx).abs() < 0.25 && (c[1] - truth.cy).abs() < 0.25,
            "{c:?}"
        );
    }

    /// Adds deterministic flow noise, uniform in ±`amplitude`/2 grid pixels per axis, to
    /// every target of `graph`.
    fn add_noise(graph: &mut Graph, amplitude: f32) {
        for (e, edge) in graph.edges.iter_mut().enumerate() {
            for (u, t) in edge.target.iter_mut().enumerate() {
                let x = ((u * 7919 + e * 104_729) % 1000) as f32 / 1000.0 - 0.5;
                let y = ((u * 6151 + e * 3571) % 1000) as f32 / 1000.0 - 0.5;
                t[0] += amplitude * x;
                t[1] += amplitude * y;
            }
        }
    }

    #[test]
    fn the_fit_says_how_well_the_turn_determines_the_focal_length() {
        let truth = Pinhole::new(66.9, 66.9, 40.6, 28.2);
        let start = [39.5, 29.5, (0.97 * truth.fx).ln()];
        let fit = |turn: f64| {
            let mut graph = window(truth, 0.0, turn);
            add_noise(&mut graph, 0.2);
            let samples = sample(&graph);
            let (c, _, _) = fit_rotation(&samples, start);
            (c[2] - truth.fx.ln(), fit_log_focal_sigma(&samples, c))
        };
        let (error, sigma) = fit(1.0);
        eprintln!("12° turn: error {error:.5}, σ {sigma:.5}");
        assert!(sigma.is_finite() && sigma < 0.1, "{sigma}");
        assert!(error.abs() <= 3.0 * sigma, "error {error}, σ {sigma}");
        // Half the turn determines it less well.
        let (error_half, sigma_half) = fit(0.5);
        eprintln!("6° turn: error {error_half:.5}, σ {sigma_half:.5}");
        assert!(sigma_half > 1.5 * sigma, "{sigma_half} against {sigma}");
        assert!(error_half.abs() <= 3.0 * sigma_half);
    }

    #[test]
    fn a_translating_camera_is_not_taken_for_a_turning_one() {
        let truth = Pinhole::new(66.9, 66.9, 40.6, 28.2);
        // 10 cm between keyframes (walking_xyz moves ~20 cm in 25 frames), a scene
        // 2–4 m away: parallax no rotation explains.
        let samples = sample(&window(truth, 0.1, 1.0));
        let (_, score, _) = fit_rotation(&samples, [39.5, 29.5, truth.fx.ln()]);
        assert!(score > 5.0 * ROTATION_SCORE_MAX, "{score}");
    }
}
