//! The focal length a few images' straight lines give, with its uncertainty: the
//! Manhattan cost ([`crate::manhattan`]) over a log grid of focal lengths with the
//! principal point at the image centre, averaged over the images, then a grid a
//! quarter as fine about its minimum, the minimum and the curvature there. An estimate
//! at the range's end, from a flat cost or from too few lines is unobserved.

use crate::lines::Segment;
use crate::manhattan::{Frame, INLIER_SINE, Lines};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The search and the rule that calls an estimate observed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFocalConfig {
    /// Narrowest horizontal field of view searched, degrees.
    pub min_fov_deg: f64,
    /// Widest, degrees.
    pub max_fov_deg: f64,
    /// Coarse grid step of `ln f`.
    pub log_step: f64,
    /// Largest `σ(ln f)` of an estimate called observed.
    pub max_log_sigma: f64,
    /// Fewest segments an image needs to take part.
    pub min_segments: usize,
    /// Smallest [`LineFocal::prominence`] of an estimate called observed.
    pub min_prominence: f64,
}

impl Default for LineFocalConfig {
    fn default() -> Self {
        Self {
            min_fov_deg: 30.0,
            max_fov_deg: 120.0,
            log_step: 0.04,
            max_log_sigma: 0.1,
            min_segments: 20,
            min_prominence: 30.0,
        }
    }
}

/// Why the lines' estimate is not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinesUnobserved {
    /// No image had enough segments.
    TooFewLines,
    /// The cost is least at an end of the searched range.
    RangeEnd,
    /// The cost does not curve enough: `σ(ln f)` above the configured bound.
    FlatCost,
    /// The minimum does not stand out of the cost curve's roughness by
    /// [`LineFocalConfig::min_prominence`] (a chance alignment of a few lines).
    NoClearMinimum,
}

/// What the lines say of the focal length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineFocal {
    /// The focal length of least cost, pixels (none: no image took part).
    pub focal: Option<f64>,
    /// `σ(ln f)` from the cost's curvature (none: it does not curve).
    pub log_focal_sigma: Option<f64>,
    /// Why the estimate is not taken (none: it is).
    pub unobserved: Option<LinesUnobserved>,
    /// `(focal length, mean cost)` of every coarse grid point.
    pub candidates: Vec<(f64, f64)>,
    /// Images that took part.
    pub images: usize,
    /// Their segments, the median over them.
    pub segments: usize,
    /// How far the coarse minimum lies below the grid's median cost, in units of the
    /// cost curve's roughness (its median absolute second difference).
    pub prominence: f64,
}

impl LineFocal {
    /// The focal length where the lines determine it.
    pub fn observed(&self) -> Option<f64> {
        self.focal.filter(|_| self.unobserved.is_none())
    }
}

/// The smallest `σ(ln f)` reported (the segments' own noise is not independent).
const MIN_LOG_SIGMA: f64 = 0.01;
/// `σ` of a principal-point coordinate about the image centre, a share of the image's
/// width (cx) or height (cy): the tracker's prior.
pub const PRIOR_PRINCIPAL_POINT_SHARE: f64 = 0.02;

/// One grid point: `ln f`, the mean cost over the images, and the mean inlier
/// residual² (sine²) at their best frames.
#[derive(Debug, Clone, Copy)]
struct GridPoint {
    log_focal: f64,
    cost: f64,
    residual: f64,
}

/// The focal length the segments of `images` (each `width × height` pixels) give.
pub fn focal_from_lines(
    images: &[Vec<Segment>],
    width: usize,
    height: usize,
    config: &LineFocalConfig,
) -> LineFocal {
    let centre = [0.5 * (width as f64 - 1.0), 0.5 * (height as f64 - 1.0)];
    let focal_of = |fov: f64| 0.5 * width as f64 / (0.5 * fov.to_radians()).tan();
    let (lo, hi) = (
        focal_of(config.max_fov_deg).ln(),
        focal_of(config.min_fov_deg).ln(),
    );
    let used: Vec<&[Segment]> = images
        .iter()
        .filter(|s| s.len() >= config.min_segments)
        .map(|s| s.as_slice())
        .collect();
    let mut counts: Vec<usize> = used.iter().map(|s| s.len()).collect();
    counts.sort_unstable();
    let mut result = LineFocal {
        focal: None,
        log_focal_sigma: None,
        unobserved: Some(LinesUnobserved::TooFewLines),
        candidates: Vec::new(),
        images: used.len(),
        segments: counts.get(counts.len() / 2).copied().unwrap_or(0),
        prominence: 0.0,
    };
    if used.is_empty() || hi <= lo || config.log_step <= 0.0 {
        return result;
    }
    let steps = ((hi - lo) / config.log_step).ceil().max(2.0) as usize;
    let step = (hi - lo) / steps as f64;
    let coarse: Vec<f64> = (0..=steps).map(|k| lo + step * k as f64).collect();
    let mut frames: Vec<Option<Frame>> = vec![None; used.len()];
    let grid = evaluate(&used, &coarse, centre, &mut frames, true);
    result.candidates = grid.iter().map(|g| (g.log_focal.exp(), g.cost)).collect();
    let coarse_best = argmin(&grid);
    if coarse_best == 0 || coarse_best == steps {
        result.focal = Some(grid[coarse_best].log_focal.exp());
        result.unobserved = Some(LinesUnobserved::RangeEnd);
        return result;
    }
    result.prominence = prominence(&grid, coarse_best);
    // About the coarse minimum, a grid a quarter as fine, each point refining the coarse
    // minimum's frames.
    let mut start: Vec<Option<Frame>> = vec![None; used.len()];
    evaluate(
        &used,
        &[grid[coarse_best].log_focal],
        centre,
        &mut start,
        true,
    );
    let fine = fine_grid(&used, grid[coarse_best].log_focal, step, centre, &start);
    let best = argmin(&fine);
    let at = vertex(&fine, best).unwrap_or(fine[best].log_focal);
    // The principal point is held at the centre; moved by its prior's σ along each axis
    // the minimum moves by what that uncertainty adds to ln f's.
    let mut pp_variance = 0.0;
    for (axis, size) in [(0, width), (1, height)] {
        let shift = PRIOR_PRINCIPAL_POINT_SHARE * size as f64;
        let moved = [-1.0, 1.0].map(|sign| {
            let mut pp = centre;
            pp[axis] += sign * shift;
            let g = fine_grid(&used, at, step, pp, &start);
            let b = argmin(&g);
            vertex(&g, b).unwrap_or(g[b].log_focal)
        });
        pp_variance += (0.5 * (moved[1] - moved[0])).powi(2);
    }
    let sigma = log_sigma(&fine, best, result.segments)
        .map(|s| (s * s + pp_variance).sqrt().max(MIN_LOG_SIGMA));
    result.log_focal_sigma = sigma;
    result.focal = Some(at.exp());
    result.unobserved = if sigma.is_none_or(|s| s > config.max_log_sigma) {
        Some(LinesUnobserved::FlatCost)
    } else if result.prominence < config.min_prominence {
        Some(LinesUnobserved::NoClearMinimum)
    } else {
        None
    };
    result
}

/// The grid a quarter of `step` fine over `centre_x ± step` with the principal point
/// at `pp`, every point refining the frames of `start` (no new search).
fn fine_grid(
    images: &[&[Segment]],
    centre_x: f64,
    step: f64,
    pp: [f64; 2],
    start: &[Option<Frame>],
) -> Vec<GridPoint> {
    (-4..=4)
        .map(|k| {
            let x = centre_x + step * f64::from(k) / 4.0;
            evaluate(images, &[x], pp, &mut start.to_vec(), false)[0]
        })
        .collect()
}

/// The grid points at `points` (`ln f`) over `images` with the principal point at
/// `centre`, each image's best frame carried in `frames` from one point to the next
/// (searched anew at every point where `search`, else only refined).
fn evaluate(
    images: &[&[Segment]],
    points: &[f64],
    centre: [f64; 2],
    frames: &mut [Option<Frame>],
    search: bool,
) -> Vec<GridPoint> {
    points
        .iter()
        .map(|&x| {
            let (mut cost, mut residual) = (0.0, 0.0);
            for (segments, frame) in images.iter().zip(frames.iter_mut()) {
                let lines = Lines::new(segments, x.exp(), centre);
                let (best, c) = lines
                    .best_frame(frame.as_ref(), search)
                    .unwrap_or((Frame::identity(), 1.0));
                cost += c;
                residual += lines.inlier_residual(&best);
                *frame = Some(best);
            }
            let n = images.len() as f64;
            GridPoint {
                log_focal: x,
                cost: cost / n,
                residual: residual / n,
            }
        })
        .collect()
}

/// The depth of the minimum at `best` below the median cost over the roughness of the
/// curve (median of `|c_k − (c_{k−1} + c_{k+1}) / 2|`).
fn prominence(grid: &[GridPoint], best: usize) -> f64 {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let costs: Vec<f64> = grid.iter().map(|g| g.cost).collect();
    let rough = median(
        costs
            .windows(3)
            .map(|w| (w[1] - 0.5 * (w[0] + w[2])).abs())
            .collect(),
    );
    (median(costs.clone()) - costs[best]) / rough.max(1e-6)
}

/// The index of the least cost.
fn argmin(grid: &[GridPoint]) -> usize {
    (0..grid.len())
        .min_by(|&a, &b| grid[a].cost.total_cmp(&grid[b].cost))
        .unwrap_or(0)
}

/// `σ(ln f)` from the cost's parabola about `best`: the cost is a mean of `segments`
/// residuals² over `INLIER_SINE²`, each with the inlier residual² at the minimum as its
/// variance, so `χ² = segments · INLIER_SINE² · cost / residual²` and `σ² = 2 / χ²''`.
fn log_sigma(grid: &[GridPoint], best: usize, segments: usize) -> Option<f64> {
    let [a, _, _] = parabola(grid, best)?;
    let residual = grid[best].residual.max(1e-8);
    let curvature = 2.0 * a * segments as f64 * INLIER_SINE * INLIER_SINE / residual;
    (curvature > 0.0).then(|| (2.0 / curvature).sqrt())
}

/// The parabola's vertex about `best`, where it lies within a grid step of it.
fn vertex(grid: &[GridPoint], best: usize) -> Option<f64> {
    let [a, b, _] = parabola(grid, best)?;
    let t = -b / (2.0 * a);
    let step = (grid[1].log_focal - grid[0].log_focal).abs();
    (a > 0.0 && t.abs() <= step).then_some(grid[best].log_focal + t)
}

/// Least-squares `[a, b, c]` of `a t² + b t + c` (t: ln f − the best's) over the grid
/// points within two of `best`.
fn parabola(grid: &[GridPoint], best: usize) -> Option<[f64; 3]> {
    let from = best.saturating_sub(2);
    let to = (best + 3).min(grid.len());
    if to - from < 3 {
        return None;
    }
    let (mut m, mut v) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for g in &grid[from..to] {
        let t = g.log_focal - grid[best].log_focal;
        let row = Vector3::new(t * t, t, 1.0);
        m += row * row.transpose();
        v += row * g.cost;
    }
    let s = m.lu().solve(&v)?;
    Some([s[0], s[1], s[2]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// A box room's edges seen by a camera turned by `turn` at focal `f`, with every
    /// end moved by up to `noise` pixels (a fixed pattern).
    fn room(turn: &Rotation3<f64>, f: f64, noise: f64) -> Vec<Segment> {
        let c = [319.5, 239.5];
        let uv = |x: Vector3<f64>| [f * x.x / x.z + c[0], f * x.y / x.z + c[1]];
        let place = |x: Vector3<f64>| turn * x + Vector3::new(0.0, 0.0, 4.0);
        let mut out = Vec::new();
        let mut k = 0.0_f64;
        for a in [-1.0, -0.6, -0.2, 0.2, 0.6, 1.0] {
            for b in [-1.0, 1.0] {
                for (p, q) in [
                    (Vector3::new(-1.0, a, b), Vector3::new(1.0, a, b)),
                    (Vector3::new(a, -1.0, b), Vector3::new(a, 1.0, b)),
                    (Vector3::new(a, b, -1.0), Vector3::new(a, b, 1.0)),
                ] {
                    k += 1.0;
                    let (mut sa, mut sb) = (uv(place(p)), uv(place(q)));
                    sa[0] += noise * (1.7 * k).sin();
                    sb[1] += noise * (2.3 * k).cos();
                    out.push(Segment { a: sa, b: sb });
                }
            }
        }
        out
    }

    #[test]
    fn a_turned_room_gives_its_focal_length_within_its_sigma() {
        let turn = Rotation3::from_euler_angles(0.25, -0.45, 0.05);
        let images = vec![room(&turn, 520.0, 0.5)];
        let r = focal_from_lines(&images, 640, 480, &LineFocalConfig::default());
        let f = r.observed().expect("observed");
        let error = (f / 520.0).ln();
        let sigma = r.log_focal_sigma.expect("σ");
        assert!(error.abs() < 0.02, "{f} ({sigma})");
        assert!(
            error.abs() < 3.0 * sigma && sigma < 0.05,
            "{error} vs σ {sigma}"
        );
    }

    #[test]
    fn a_room_seen_straight_on_is_unobserved() {
        let images = vec![room(&Rotation3::identity(), 520.0, 0.5)];
        let r = focal_from_lines(&images, 640, 480, &LineFocalConfig::default());
        assert!(r.unobserved.is_some(), "{r:?}");
        let none = focal_from_lines(&[Vec::new()], 640, 480, &LineFocalConfig::default());
        assert_eq!(none.unobserved, Some(LinesUnobserved::TooFewLines));
        assert_eq!(none.focal, None);
    }
}
