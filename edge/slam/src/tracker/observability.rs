//! How well the warm-up's motion determines the focal length: the uncertainty of
//! `ln f` from the focal sweep's score curvature, and the rule that calls an estimate
//! unobserved (it then falls back to the prior). Calibration: docs/intrinsics.md.

use serde::{Deserialize, Serialize};

/// The relative rise of the sweep's score taken as one standard deviation of `ln f`:
/// `σ = sqrt(SCORE_RISE_PER_SIGMA · s₀ / a)` for a score `a (ln f − x₀)² + s₀`.
pub const SCORE_RISE_PER_SIGMA: f64 = 0.25;
/// The largest `σ(ln f)` of an estimate called observed (0.2: ±20 % at 1σ), below the
/// prior's.
pub const MAX_LOG_FOCAL_SIGMA: f64 = 0.2;
/// `σ(ln f)` of the prior, the default 60° field of view: cameras' span about 40°–100°
/// (focal lengths −35 % to +65 % of the prior's), 2σ.
pub const PRIOR_LOG_FOCAL_SIGMA: f64 = 0.25;

/// `σ` of a principal-point coordinate the prior keeps at the image centre, as a share
/// of the image's width (cx) or height (cy): principal points lie within a few percent
/// of the centre.
pub use rvipe_calib::line_focal::PRIOR_PRINCIPAL_POINT_SHARE;

/// What determined the focal length.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservedBy {
    /// The warm-up window's motion (the focal sweep).
    #[default]
    Motion,
    /// The rotation-only check of a turning camera.
    Rotation,
    /// The warm-up keyframes' straight lines (orthogonal vanishing points), where the
    /// motion did not determine it.
    Lines,
    /// Nothing: the prior, kept.
    Prior,
}

impl ObservedBy {
    /// Its name in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Motion => "motion",
            Self::Rotation => "rotation",
            Self::Lines => "lines",
            Self::Prior => "prior",
        }
    }
}

/// Why the sweep's estimate was not taken (none: it was).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unobserved {
    /// The sweep's best coarse candidate is an end of its range.
    RangeEnd,
    /// The score is too flat: `σ(ln f)` above [`MAX_LOG_FOCAL_SIGMA`].
    FlatScore,
}

/// `σ` of a calibration coordinate from points `(coordinate, score)` within `reach` of
/// the best one (`ln f` for the focal sweep, pixels for the principal point): a least
/// squares parabola through them; infinite where it does not curve upwards or fewer
/// than three points are in reach.
pub fn score_sigma(points: &[(f64, f64)], reach: f64) -> f64 {
    let Some(best) = points
        .iter()
        .filter(|p| p.1.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return f64::INFINITY;
    };
    let near: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.1.is_finite() && (p.0 - best.0).abs() <= reach + 1e-9)
        .map(|p| (p.0 - best.0, p.1))
        .collect();
    let Some([a, b, c]) = fit_parabola(&near) else {
        return f64::INFINITY;
    };
    if a <= 0.0 {
        return f64::INFINITY;
    }
    // The vertex's score, never below half the best point's (a steep fit's overshoot).
    let s0 = (c - b * b / (4.0 * a)).max(0.5 * best.1);
    (SCORE_RISE_PER_SIGMA * s0 / a).sqrt()
}

/// `σ` of principal-point coordinate `axis` (0: cx, 1: cy), pixels, from the
/// refinement's candidates `[f, cx, cy, score]` that share the `chosen` `[f, cx, cy]`'s
/// other two coordinates, within `reach` pixels (see [`score_sigma`]).
pub fn principal_point_sigma(tried: &[[f64; 4]], chosen: [f64; 3], axis: usize, reach: f64) -> f64 {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
    let other = 2 - axis;
    let points: Vec<(f64, f64)> = tried
        .iter()
        .filter(|t| same(t[0], chosen[0]) && same(t[other], chosen[other]))
        .map(|t| (t[1 + axis], t[3]))
        .collect();
    score_sigma(&points, reach)
}

/// `[a, b, c]` of `a x² + b x + c` fitted to `points` by least squares (none with fewer
/// than three points or a singular system).
fn fit_parabola(points: &[(f64, f64)]) -> Option<[f64; 3]> {
    if points.len() < 3 {
        return None;
    }
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut v = nalgebra::Vector3::<f64>::zeros();
    for &(x, y) in points {
        let row = nalgebra::Vector3::new(x * x, x, 1.0);
        m += row * row.transpose();
        v += row * y;
    }
    let s = m.lu().solve(&v)?;
    Some([s[0], s[1], s[2]])
}

/// Why a sweep's estimate is unobserved, if it is: the best coarse candidate, index
/// `best` of `coarse`, at an end, or `sigma` (of `ln f`) too large.
pub fn unobserved(best: usize, coarse: usize, sigma: f64) -> Option<Unobserved> {
    if best == 0 || best + 1 >= coarse {
        Some(Unobserved::RangeEnd)
    } else if sigma.is_nan() || sigma > MAX_LOG_FOCAL_SIGMA {
        Some(Unobserved::FlatScore)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_follows_the_curvature() {
        // score = 4 (x - 0.1)² + 1: σ = sqrt(0.25 · 1 / 4) = 0.25.
        let points: Vec<(f64, f64)> = (-3..=3)
            .map(|k| {
                let x = 0.1 + 0.1 * f64::from(k);
                (x, 4.0 * (x - 0.1).powi(2) + 1.0)
            })
            .collect();
        let s = score_sigma(&points, 0.2);
        assert!((s - 0.25).abs() < 1e-9, "{s}");
        // Four times the curvature: half the σ.
        let steep: Vec<(f64, f64)> = points.iter().map(|p| (p.0, 4.0 * p.1 - 3.0)).collect();
        assert!((score_sigma(&steep, 0.2) - 0.125).abs() < 1e-9);
    }

    #[test]
    fn a_flat_or_falling_score_has_no_finite_sigma() {
        let flat: Vec<(f64, f64)> = (0..5).map(|k| (f64::from(k), 2.0)).collect();
        assert!(score_sigma(&flat, 10.0).is_infinite());
        let falling: Vec<(f64, f64)> = (0..5).map(|k| (f64::from(k), -f64::from(k))).collect();
        assert!(score_sigma(&falling, 10.0).is_infinite());
        assert!(score_sigma(&[(0.0, 1.0), (1.0, 2.0)], 10.0).is_infinite());
    }

    #[test]
    fn the_principal_point_sigma_reads_the_candidates_along_its_axis() {
        // Along cx at f = 500, cy = 240: score 1 + (cx − 320)² / 100; the cy and
        // other-focal candidates must not enter.
        let along = |cx: f64| [500.0, cx, 240.0, 1.0 + (cx - 320.0).powi(2) / 100.0];
        let mut tried: Vec<[f64; 4]> = [310.0, 320.0, 330.0].map(along).to_vec();
        tried.push([500.0, 320.0, 250.0, 0.1]);
        tried.push([510.0, 330.0, 240.0, 0.1]);
        let s = principal_point_sigma(&tried, [500.0, 320.0, 240.0], 0, 15.0);
        // a = 1/100, s₀ = 1: σ = sqrt(0.25 · 100) = 5 px.
        assert!((s - 5.0).abs() < 1e-6, "{s}");
        // Along cy only two candidates share f and cx: unknown.
        assert!(principal_point_sigma(&tried, [500.0, 320.0, 240.0], 1, 15.0).is_infinite());
    }

    #[test]
    fn the_rule_names_the_first_reason() {
        assert_eq!(unobserved(0, 10, 0.01), Some(Unobserved::RangeEnd));
        assert_eq!(unobserved(9, 10, 0.01), Some(Unobserved::RangeEnd));
        assert_eq!(unobserved(5, 10, 0.3), Some(Unobserved::FlatScore));
        assert_eq!(unobserved(5, 10, f64::NAN), Some(Unobserved::FlatScore));
        assert_eq!(unobserved(5, 10, 0.05), None);
    }
}
