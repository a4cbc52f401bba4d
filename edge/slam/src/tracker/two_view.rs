//! The two-view criterion for the focal length, measured beside the warm-up's BA sweep
//! (the calibration-free start may use either; this one is recorded, not applied).
//!
//! Per edge of the warm-up window, at a candidate focal length (principal point where
//! the sweep holds it, the image centre), the normalised rays of its confident
//! correspondences give an essential matrix by the linear eight-point fit, projected
//! onto the essential manifold (two equal singular values, one zero) and refitted twice
//! on the better half of its Sampson distances; the candidate's score is the trimmed
//! mean squared Sampson distance (grid pixels², the sweep's trim) over every edge. A
//! wrong focal length bends the epipolar geometry of a camera that turns while it
//! moves, so the score has its minimum at the truth. It has none where the camera only
//! translates (the epipolar lines through the epipole stay lines through it at any
//! focal length) or only turns (a homography fits every candidate): the BA sweep
//! resolves the first from the window's small turns and the rotation check the second.

use super::rotation::{Samples, sample};
use super::search::{argmin, parabola_vertex, trimmed_mean};
use crate::ba::Graph;
use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

/// Candidates of the coarse sweep (log-spaced over the BA sweep's field of view).
const COARSE: usize = 40;
/// The fine sweep divides a coarse step into this many, on either side of the best.
const FINE: usize = 8;
/// Eight-point fits per edge and candidate: the first on every sample, then on the
/// better half of the previous fit's distances.
const FITS: usize = 3;
/// Samples an edge needs for a fit.
const MIN_SAMPLES: usize = 16;

/// The two-view criterion's choice.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TwoViewFocal {
    /// Its focal length, full-resolution pixels.
    pub focal: f64,
    /// Its score: the trimmed mean squared Sampson distance, grid pixels².
    pub score: f64,
    /// `(focal length, score)` of every candidate in the order tried (full-resolution
    /// pixels; grid pixels²).
    pub candidates: Vec<(f64, f64)>,
}

/// Scratch of one edge's fits: rays, per-sample distances and their sorted copy.
#[derive(Default)]
struct Scratch {
    rays: Vec<(Vector3<f64>, Vector3<f64>)>,
    distances: Vec<f64>,
    sorted: Vec<f64>,
}

/// The essential matrix of the rays whose weight is on, by the linear eight-point fit
/// projected onto the essential manifold (`None` if the fit degenerates).
fn fit_essential(
    rays: &[(Vector3<f64>, Vector3<f64>)],
    keep: impl Fn(usize) -> bool,
) -> Option<Matrix3<f64>> {
    let mut m = SMatrix::<f64, 9, 9>::zeros();
    for (k, (p, q)) in rays.iter().enumerate() {
        if !keep(k) {
            continue;
        }
        // qᵀ E p = Σ q_r E_rc p_c with E row-major.
        let a = SMatrix::<f64, 9, 1>::from_fn(|n, _| q[n / 3] * p[n % 3]);
        m += a * a.transpose();
    }
    let eigen = SymmetricEigen::new(m);
    let (smallest, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eigen.eigenvectors.column(smallest);
    let e = Matrix3::from_fn(|r, c| v[3 * r + c]);
    let svd = e.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let e = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0)) * v_t;
    e.iter().all(|x| x.is_finite()).then_some(e)
}

/// The squared Sampson distance of `(p, q)` from `e`, in the rays' units.
fn sampson_sq(e: &Matrix3<f64>, p: &Vector3<f64>, q: &Vector3<f64>) -> f64 {
    let (ep, etq) = (e * p, e.transpose() * q);
    let algebraic = q.dot(&ep);
    let norm = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
    if norm > 0.0 {
        algebraic * algebraic / norm
    } else {
        f64::INFINITY
    }
}

/// The squared Sampson distances (grid pixels²) of one edge's samples under its best
/// essential matrix at focal length `f` and principal point `(cx, cy)` (grid pixels),
/// appended to `squares`; nothing where the edge has too few samples or the fit fails.
fn edge_distances(
    samples: &[([f64; 2], [f32; 2])],
    f: f64,
    (cx, cy): (f64, f64),
    s: &mut Scratch,
    squares: &mut Vec<f64>,
) {
    if samples.len() < MIN_SAMPLES {
        return;
    }
    let ray = |x: f64, y: f64| Vector3::new((x - cx) / f, (y - cy) / f, 1.0);
    s.rays.clear();
    s.rays.extend(
        samples
            .iter()
            .map(|([x, y], t)| (ray(*x, *y), ray(f64::from(t[0]), f64::from(t[1])))),
    );
    let mut threshold = f64::INFINITY;
    for _ in 0..FITS {
        let distances = &s.distances;
        let Some(e) = fit_essential(&s.rays, |k| {
            threshold.is_infinite() || distances[k] <= threshold
        }) else {
            return;
        };
        s.distances.clear();
        s.distances
            .extend(s.rays.iter().map(|(p, q)| f * f * sampson_sq(&e, p, q)));
        s.sorted.clear();
        s.sorted.extend_from_slice(&s.distances);
        let half = s.sorted.len() / 2;
        s.sorted.select_nth_unstable_by(half, f64::total_cmp);
        threshold = s.sorted[half];
    }
    squares.extend_from_slice(&s.distances);
}

/// The criterion's score at focal length `f` and principal point `(cx, cy)`, grid pixels.
fn score(samples: &Samples, f: f64, c: (f64, f64), s: &mut Scratch, squares: &mut Vec<f64>) -> f64 {
    squares.clear();
    for edge in samples {
        edge_distances(edge, f, c, s, squares);
    }
    trimmed_mean(squares)
}

/// The two-view criterion's focal length over the edges of `graph` with the principal
/// point held at `centre` (grid pixels), swept over the focal lengths `[wide, narrow]`
/// (full-resolution pixels); `None` where no edge has enough confident correspondences.
pub(super) fn two_view_focal(
    graph: &Graph,
    [wide, narrow]: [f64; 2],
    centre: (f64, f64),
) -> Option<TwoViewFocal> {
    let samples = sample(graph);
    let (mut s, mut squares) = (Scratch::default(), Vec::new());
    // Candidates in full-resolution pixels, the graph's grid an eighth of them.
    let mut at = |log_f: f64| score(&samples, log_f.exp() / 8.0, centre, &mut s, &mut squares);
    let step = (narrow / wide).ln() / (COARSE - 1) as f64;
    let mut points: Vec<(f64, f64)> = (0..COARSE)
        .map(|n| wide.ln() + n as f64 * step)
        .map(|log_f| (log_f, at(log_f)))
        .collect();
    if points.iter().all(|p| p.1.is_nan()) {
        return None;
    }
    let centre = points[argmin(&points)].0;
    let fine = step / FINE as f64;
    for n in (1..FINE as i32).flat_map(|n| [-n, n]) {
        let log_f = centre + f64::from(n) * fine;
        points.push((log_f, at(log_f)));
    }
    let mut near: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| (p.0 - centre).abs() <= step + 1e-9)
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let b = argmin(&near);
    let mut best = near[b];
    if b > 0 && b + 1 < near.len() {
        let gap = near[b + 1].0 - near[b].0;
        let vertex = parabola_vertex(near[b - 1].1, near[b].1, near[b + 1].1);
        let log_f = best.0 + gap * vertex;
        let value = at(log_f);
        points.push((log_f, value));
        if value <= best.1 {
            best = (log_f, value);
        }
    }
    Some(TwoViewFocal {
        focal: best.0.exp(),
        score: best.1,
        candidates: points.iter().map(|p| (p.0.exp(), p.1)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracker::rotation::tests::window;
    use rvipe_calib::Pinhole;

    /// walking_rpy's camera at grid scale (as the rotation check's tests).
    fn truth() -> Pinhole {
        Pinhole::new(66.9, 66.9, 40.6, 28.2)
    }

    #[test]
    fn exact_correspondences_have_no_sampson_distance_at_the_truth() {
        let graph = window(truth(), 0.1, 1.0);
        let samples = sample(&graph);
        let t = truth();
        let (mut s, mut squares) = (Scratch::default(), Vec::new());
        let at_truth = score(&samples, t.fx, (t.cx, t.cy), &mut s, &mut squares);
        assert!(at_truth < 1e-10, "{at_truth}");
        let off = score(&samples, 0.8 * t.fx, (t.cx, t.cy), &mut s, &mut squares);
        assert!(off > 1e3 * at_truth.max(1e-12), "{off}");
    }

    #[test]
    fn a_camera_that_turns_while_it_moves_gives_its_focal_length() {
        let graph = window(truth(), 0.1, 1.0);
        let full = truth().scaled(8.0).fx;
        // The sweep's range around the truth: 30°–120° at 640 pixels of width.
        let range = [184.8, 1194.3];
        let t = truth();
        let found = two_view_focal(&graph, range, (t.cx, t.cy)).expect("edges with samples");
        assert!(
            (found.focal / full - 1.0).abs() < 0.005,
            "{} against {full}",
            found.focal
        );
        // Held at the image centre, 1.2 grid pixels from the truth's principal point
        // (as the sweep holds it), it stays within the bootstrap's 2%.
        let centred = two_view_focal(&graph, range, (39.5, 29.5)).expect("edges with samples");
        assert!(
            (centred.focal / full - 1.0).abs() < 0.02,
            "{} against {full}",
            centred.focal
        );
    }

    #[test]
    fn a_camera_that_only_translates_leaves_the_focal_length_open() {
        let graph = window(truth(), 0.1, 0.0);
        let samples = sample(&graph);
        let t = truth();
        let (mut s, mut squares) = (Scratch::default(), Vec::new());
        for ratio in [0.6, 1.0, 1.6] {
            let value = score(&samples, ratio * t.fx, (t.cx, t.cy), &mut s, &mut squares);
            assert!(value < 1e-10, "{ratio}: {value}");
        }
    }
}
