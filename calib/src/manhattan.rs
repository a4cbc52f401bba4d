//! The focal length from straight lines of a man-made scene: at the right focal length
//! the lines' directions fall on three orthogonal axes (a Manhattan frame, whose three
//! vanishing points are orthogonal). A line along axis `d` points, in the image, at
//! `d`'s vanishing point `K d`; a segment's residual is the sine of the angle between
//! its direction and the direction from its midpoint to the nearest axis's vanishing
//! point (the same measure at every focal length). The cost of a focal length is the
//! best frame's robust mean of the residuals²; its curve over the focal length says how
//! well the lines fix it (a view straight at a wall leaves it flat). Frames are drawn
//! from the segments' interpretation planes (through the camera centre and the
//! segment: a line along `d` has the plane's normal `n ⊥ d`).

use crate::lines::Segment;
use nalgebra::{Matrix3, Rotation3, Vector3};

/// A segment's residual (the sine of its angle to the direction towards a vanishing
/// point) beyond which it counts as on no axis: ~1.7°.
pub const INLIER_SINE: f64 = 0.03;
/// Segments longer than this many pixels count as this long in the cost's weights.
const MAX_WEIGHT_PX: f64 = 100.0;
/// The longest segments the frame hypotheses are drawn from.
const HYPOTHESIS_SEGMENTS: usize = 40;
/// First axes kept after scoring them alone; each is completed by each hypothesis
/// segment into a frame.
const FIRST_AXES: usize = 12;
/// Gauss–Newton rounds that refine the best frame (assignments redone each round).
const REFINE_ROUNDS: usize = 4;
/// Step of the numerical derivative of a residual by the frame's rotation, radians.
const DERIVATIVE_STEP: f64 = 1e-6;

/// A Manhattan frame: its three axes are the rotation's columns, camera coordinates.
pub type Frame = Rotation3<f64>;

/// One segment as the cost reads it.
#[derive(Debug, Clone, Copy)]
struct Line {
    /// Its interpretation plane's unit normal.
    normal: Vector3<f64>,
    /// Its midpoint, pixels.
    middle: [f64; 2],
    /// Its unit direction in the image.
    direction: [f64; 2],
    /// Its weight: its length, at most [`MAX_WEIGHT_PX`].
    weight: f64,
}

/// The lines of one image at one focal length, ready to score frames on.
#[derive(Debug, Clone)]
pub struct Lines {
    lines: Vec<Line>,
    focal: f64,
    principal_point: [f64; 2],
}

impl Lines {
    /// The lines of `segments` (full-image pixels) for the focal length `focal` and
    /// principal point `principal_point`, pixels.
    pub fn new(segments: &[Segment], focal: f64, principal_point: [f64; 2]) -> Self {
        let ray = |p: [f64; 2]| {
            Vector3::new(
                (p[0] - principal_point[0]) / focal,
                (p[1] - principal_point[1]) / focal,
                1.0,
            )
        };
        let lines = segments
            .iter()
            .filter_map(|s| {
                let normal = ray(s.a).cross(&ray(s.b)).try_normalize(1e-12)?;
                let length = s.length();
                (length > 0.0).then(|| Line {
                    normal,
                    middle: [0.5 * (s.a[0] + s.b[0]), 0.5 * (s.a[1] + s.b[1])],
                    direction: [(s.b[0] - s.a[0]) / length, (s.b[1] - s.a[1]) / length],
                    weight: length.min(MAX_WEIGHT_PX),
                })
            })
            .collect();
        Self {
            lines,
            focal,
            principal_point,
        }
    }

    /// How many segments.
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// `line`'s signed residual against axis `d` (camera coordinates): the sine of the
    /// angle from its direction to the direction from its midpoint to `d`'s vanishing
    /// point (0 where the vanishing point is the midpoint).
    fn residual(&self, line: &Line, d: &Vector3<f64>) -> f64 {
        let [cx, cy] = self.principal_point;
        let v = [
            self.focal * d.x + cx * d.z,
            self.focal * d.y + cy * d.z,
            d.z,
        ];
        let mut w = [v[0] - line.middle[0] * v[2], v[1] - line.middle[1] * v[2]];
        let [ux, uy] = line.direction;
        if ux * w[0] + uy * w[1] < 0.0 {
            w = [-w[0], -w[1]];
        }
        let norm = w[0].hypot(w[1]);
        if norm < 1e-12 {
            return 0.0;
        }
        (ux * w[1] - uy * w[0]) / norm
    }

    /// `line`'s axis of smallest residual in `frame` and that residual.
    fn nearest(&self, line: &Line, frame: &Matrix3<f64>) -> (usize, f64) {
        (0..3)
            .map(|k| (k, self.residual(line, &frame.column(k).into_owned())))
            .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .unwrap_or((0, 1.0))
    }

    /// Each segment's weight and its residual against the nearest of `frame`'s axes.
    fn nearest_residuals<'a>(&'a self, frame: &'a Frame) -> impl Iterator<Item = (f64, f64)> + 'a {
        let axes = frame.matrix();
        self.lines
            .iter()
            .map(move |line| (line.weight, self.nearest(line, axes).1))
    }

    /// The robust cost of `frame`: the weighted mean over segments of their smallest
    /// `min(residual², INLIER_SINE²)` over its axes, divided by `INLIER_SINE²` (0: every
    /// line on an axis, 1: none).
    pub fn cost(&self, frame: &Frame) -> f64 {
        let bound = INLIER_SINE * INLIER_SINE;
        let (sum, total) = self
            .nearest_residuals(frame)
            .fold((0.0, 0.0), |(s, t), (w, r)| {
                (s + w * (r * r).min(bound), t + w)
            });
        if total > 0.0 {
            sum / (total * bound)
        } else {
            1.0
        }
    }

    /// The weighted mean of the residuals² of the segments within [`INLIER_SINE`] of an
    /// axis of `frame` (sine², `INLIER_SINE²` where none is).
    pub fn inlier_residual(&self, frame: &Frame) -> f64 {
        let bound = INLIER_SINE * INLIER_SINE;
        let (sum, total) = self
            .nearest_residuals(frame)
            .filter(|&(_, r)| r.abs() < INLIER_SINE)
            .fold((0.0, 0.0), |(s, t), (w, r)| (s + w * r * r, t + w));
        if total > 0.0 { sum / total } else { bound }
    }

    /// The best frame and its cost: frames from pairs and triples of the longest
    /// segments (and `start`, a frame found at a nearby focal length), the best refined;
    /// without `search`, `start` refined alone (none without a start).
    pub fn best_frame(&self, start: Option<&Frame>, search: bool) -> Option<(Frame, f64)> {
        if !search {
            return start.map(|f| {
                let refined = self.refine(*f);
                (refined, self.cost(&refined))
            });
        }
        let mut order: Vec<usize> = (0..self.len()).collect();
        order.sort_by(|&a, &b| self.lines[b].weight.total_cmp(&self.lines[a].weight));
        order.truncate(HYPOTHESIS_SEGMENTS);
        let mut axes: Vec<(f64, Vector3<f64>)> = Vec::new();
        for (k, &i) in order.iter().enumerate() {
            for &j in &order[k + 1..] {
                let pair = self.lines[i].normal.cross(&self.lines[j].normal);
                if let Some(d) = pair.try_normalize(1e-6) {
                    axes.push((self.axis_support(&d), d));
                }
            }
        }
        axes.sort_by(|a, b| b.0.total_cmp(&a.0));
        axes.truncate(FIRST_AXES);
        let mut best: Option<(Frame, f64)> = start.map(|f| (*f, self.cost(f)));
        for (_, d1) in &axes {
            for &k in &order {
                let Some(d2) = self.lines[k].normal.cross(d1).try_normalize(1e-6) else {
                    continue;
                };
                let frame = frame_of(d1, &d2);
                let cost = self.cost(&frame);
                if best.as_ref().is_none_or(|b| cost < b.1) {
                    best = Some((frame, cost));
                }
            }
        }
        best.map(|(frame, cost)| {
            let refined = self.refine(frame);
            let refined_cost = self.cost(&refined);
            if refined_cost <= cost {
                (refined, refined_cost)
            } else {
                (frame, cost)
            }
        })
    }

    /// The weight of segments within [`INLIER_SINE`] of axis `d`.
    fn axis_support(&self, d: &Vector3<f64>) -> f64 {
        self.lines
            .iter()
            .filter(|l| self.residual(l, d).abs() < INLIER_SINE)
            .map(|l| l.weight)
            .sum()
    }

    /// Gauss–Newton on the frame's rotation over the segments within [`INLIER_SINE`] of
    /// an axis, each assigned to its nearest axis anew every round (the residuals'
    /// derivatives numerical).
    fn refine(&self, mut frame: Frame) -> Frame {
        for _ in 0..REFINE_ROUNDS {
            let axes = *frame.matrix();
            let (mut h, mut g) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
            for line in &self.lines {
                let (k, r) = self.nearest(line, &axes);
                if r.abs() >= INLIER_SINE {
                    continue;
                }
                let d = axes.column(k).into_owned();
                let mut j = Vector3::zeros();
                for a in 0..3 {
                    let mut omega = Vector3::zeros();
                    omega[a] = DERIVATIVE_STEP;
                    let moved = d + omega.cross(&d);
                    j[a] = (self.residual(line, &moved) - r) / DERIVATIVE_STEP;
                }
                h += line.weight * j * j.transpose();
                g += line.weight * j * r;
            }
            let Some(step) = (h + Matrix3::identity() * 1e-9).lu().solve(&(-g)) else {
                break;
            };
            frame = Rotation3::new(step) * frame;
        }
        frame
    }
}

/// The frame with first axis `d1` and second `d2` (orthogonal to it).
fn frame_of(d1: &Vector3<f64>, d2: &Vector3<f64>) -> Frame {
    let d3 = d1.cross(d2);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[*d1, *d2, d3]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The image segment of the 3D segment `p → q` (camera coordinates) for focal `f`
    /// and principal point `(cx, cy)`.
    fn project(p: Vector3<f64>, q: Vector3<f64>, f: f64, c: [f64; 2]) -> Segment {
        let uv = |x: Vector3<f64>| [f * x.x / x.z + c[0], f * x.y / x.z + c[1]];
        Segment { a: uv(p), b: uv(q) }
    }

    /// Edges of a box room seen by a camera turned by `turn`, in its image.
    fn room(turn: &Rotation3<f64>, f: f64, c: [f64; 2]) -> Vec<Segment> {
        let mut out = Vec::new();
        let place = |x: Vector3<f64>| turn * x + Vector3::new(0.0, 0.0, 4.0);
        for a in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            for b in [-1.0, 1.0] {
                let lines = [
                    (Vector3::new(-1.0, a, b), Vector3::new(1.0, a, b)),
                    (Vector3::new(a, -1.0, b), Vector3::new(a, 1.0, b)),
                    (Vector3::new(a, b, -1.0), Vector3::new(a, b, 1.0)),
                ];
                for (p, q) in lines {
                    let s = project(place(p), place(q), f, c);
                    if s.length() > 5.0 {
                        out.push(s);
                    }
                }
            }
        }
        out
    }

    #[test]
    fn the_cost_is_least_at_the_true_focal_length_of_a_turned_room() {
        let c = [320.0, 240.0];
        let turn = Rotation3::from_euler_angles(0.3, -0.5, 0.1);
        let segments = room(&turn, 500.0, c);
        let cost = |f: f64| {
            Lines::new(&segments, f, c)
                .best_frame(None, true)
                .map_or(1.0, |b| b.1)
        };
        let at_truth = cost(500.0);
        assert!(at_truth < 1e-3, "{at_truth}");
        for f in [350.0, 420.0, 600.0, 700.0] {
            assert!(cost(f) > at_truth + 0.05, "{f}: {} vs {at_truth}", cost(f));
        }
    }

    #[test]
    fn a_room_seen_straight_on_does_not_tell_the_focal_length() {
        let c = [320.0, 240.0];
        // Only a small turn about one axis: two vanishing points at or near infinity.
        let segments = room(&Rotation3::identity(), 500.0, c);
        for f in [350.0, 500.0, 700.0] {
            let cost = Lines::new(&segments, f, c)
                .best_frame(None, true)
                .map_or(1.0, |b| b.1);
            assert!(cost < 1e-3, "{f}: {cost}");
        }
    }
}
