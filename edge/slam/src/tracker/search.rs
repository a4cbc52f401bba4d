//! Small numeric helpers of the focal and rotation searches: the trimmed mean that
//! scores a candidate, the best of a line of scores and the parabola through three.

/// The share of the confident correspondences whose reprojection error scores a
/// candidate (the smallest ones: moving people and bad flow fall in the rest).
pub(super) const TRIM: f64 = 0.5;

/// The mean of the smallest [`TRIM`] share of `squares` (reordered; NaN when empty).
pub(super) fn trimmed_mean(squares: &mut [f64]) -> f64 {
    let keep = ((squares.len() as f64 * TRIM) as usize).max(1);
    if squares.len() < keep {
        return f64::NAN;
    }
    squares.select_nth_unstable_by(keep - 1, f64::total_cmp);
    squares[..keep].iter().sum::<f64>() / keep as f64
}

/// The vertex of the parabola through `(-1, a)`, `(0, b)`, `(1, c)`, clamped to
/// `[-0.5, 0.5]` (0 where the three points do not curve upwards).
pub(super) fn parabola_vertex(a: f64, b: f64, c: f64) -> f64 {
    let curvature = a - 2.0 * b + c;
    if curvature > 0.0 && curvature.is_finite() {
        (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The index of the smallest score (the first of equals; NaN never wins).
pub(super) fn argmin(points: &[(f64, f64)]) -> usize {
    let mut best = 0;
    for (k, p) in points.iter().enumerate() {
        if p.1 < points[best].1 || points[best].1.is_nan() {
            best = k;
        }
    }
    best
}
