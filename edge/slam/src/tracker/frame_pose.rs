//! The pose solve of one frame between keyframes: Gauss–Newton with LM damping on the
//! Huber-reweighted flow residuals of its correspondences against the keyframes'
//! fixed poses and disparities (`frames.rs` decides which frames and when).

use super::correspondence::{Correspondence, MIN_CELLS};
use crate::ba::project::{EdgeFrame, reproject_point, reproject_with_jacobians};
use crate::kernel::huber_weight;
use nalgebra::{Matrix6, Vector6};
use rvipe_calib::{Pinhole, Se3};

/// Minimum depth (map units × disparity) a reprojected point must keep in front of the
/// frame.
const MIN_DEPTH: f64 = 0.05;
/// Gauss–Newton iterations per frame solve.
const ITERATIONS: usize = 10;

/// One keyframe's fixed state as a frame's pose solve sees it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Anchor<'a> {
    pub camera_from_world: Se3,
    pub disparity: &'a [f64],
    pub cells: &'a [Correspondence],
    /// Per keyframe cell, the evidence that it moves (`dynamic.rs`), if weighed by it.
    pub evidence: Option<&'a [f32]>,
}

/// Calls `visit` with each anchor's frame-from-keyframe transform and every
/// correspondence whose cell has a disparity, as `(x, y, d, correspondence)`.
fn for_each_cell(
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    mut visit: impl FnMut(&EdgeFrame, f64, f64, f64, &Correspondence, f64),
) {
    for a in anchors {
        let frame = EdgeFrame::new(&(*camera_from_world * a.camera_from_world.inverse()));
        for c in a.cells {
            let u = c.cell as usize;
            let weight = a.evidence.map_or(1.0, |e| {
                e.get(u)
                    .map_or(1.0, |&d| f64::from(super::dynamic::static_weight(d)))
            });
            if let Some(&d) = a.disparity.get(u)
                && weight > 0.0
            {
                let (x, y) = ((u % grid_width) as f64, (u / grid_width) as f64);
                visit(&frame, x, y, d, c, weight);
            }
        }
    }
}

/// The residual `target − μ` of `c` and its Huber weight.
fn residual(c: &Correspondence, mu: [f64; 2], delta_px: f64) -> ([f64; 2], f64) {
    let r = [
        f64::from(c.target[0]) - mu[0],
        f64::from(c.target[1]) - mu[1],
    ];
    (r, huber_weight(r[0].hypot(r[1]), delta_px))
}

/// The weighted, Huber-reweighted squared flow error of the frame pose
/// `camera_from_world` and its normal equations (`H`, `g` with the step `H⁻¹g`, left
/// perturbation); `None` when too few cells project.
fn linearize(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    delta_px: f64,
) -> Option<(f64, Matrix6<f64>, Vector6<f64>)> {
    let (mut h, mut g, mut energy, mut used) = (Matrix6::zeros(), Vector6::zeros(), 0.0, 0);
    for_each_cell(
        grid_width,
        anchors,
        camera_from_world,
        |frame: &EdgeFrame, x, y, d, c: &Correspondence, moving: f64| {
            let Some(p) = reproject_with_jacobians(k, frame, x, y, d, MIN_DEPTH) else {
                return;
            };
            let (r, robust) = residual(c, p.mu, delta_px);
            let robust = robust * moving;
            for ((r, jacobian), weight) in r.iter().zip(&p.jj).zip(c.weight) {
                let w = robust * f64::from(weight);
                let j = Vector6::from_row_slice(jacobian);
                h += w * j * j.transpose();
                g += w * r * j;
                energy += w * r * r;
            }
            used += 1;
        },
    );
    (used >= MIN_CELLS).then_some((energy, h, g))
}

/// The energy of `camera_from_world` with the same robust weights as [`linearize`].
fn energy(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    camera_from_world: &Se3,
    delta_px: f64,
) -> f64 {
    let mut e = 0.0;
    for_each_cell(
        grid_width,
        anchors,
        camera_from_world,
        |frame: &EdgeFrame, x, y, d, c: &Correspondence, moving: f64| {
            let Some(mu) = reproject_point(k, frame, x, y, d, MIN_DEPTH) else {
                // A point that leaves the frame costs what an outlier costs.
                e += 4.0 * delta_px * delta_px * moving;
                return;
            };
            let (r, robust) = residual(c, mu, delta_px);
            let robust = robust * moving;
            e += robust
                * (f64::from(c.weight[0]) * r[0] * r[0] + f64::from(c.weight[1]) * r[1] * r[1]);
        },
    );
    e
}

/// Solves a frame's `camera_from_world` from `start` against the fixed keyframes in
/// `anchors` (grid intrinsics `k`). `None` when too few cells give a constraint.
pub(super) fn solve_pose(
    k: &Pinhole,
    grid_width: usize,
    anchors: &[Anchor],
    start: Se3,
    delta_px: f64,
) -> Option<Se3> {
    let mut pose = start;
    let mut lambda = 1e-4;
    for _ in 0..ITERATIONS {
        let (e0, h, g) = linearize(k, grid_width, anchors, &pose, delta_px)?;
        let mut accepted = false;
        for _ in 0..6 {
            let mut damped = h;
            for i in 0..6 {
                damped[(i, i)] += lambda * (h[(i, i)] + 1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&g)) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = Se3::exp(&step) * pose;
            if energy(k, grid_width, anchors, &candidate, delta_px) <= e0 {
                pose = candidate;
                lambda = (lambda * 0.3).max(1e-7);
                accepted = true;
                if step.norm() < 1e-8 {
                    return Some(pose);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    pose.translation
        .iter()
        .chain(pose.rotation.coords.iter())
        .all(|v| v.is_finite())
        .then_some(pose)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Correspondences of a 40×30 grid with disparities 0.2–0.7 seen from `truth`
    /// (`camera_from_world` of the frame; the keyframe at the identity); every 5th one
    /// moved 6 px away when `outliers`.
    fn cells(k: &Pinhole, disparity: &[f64], truth: &Se3, outliers: bool) -> Vec<Correspondence> {
        let frame = EdgeFrame::new(truth);
        (0..disparity.len())
            .filter_map(|u| {
                let (x, y) = ((u % 40) as f64, (u / 40) as f64);
                let mu = reproject_point(k, &frame, x, y, disparity[u], 0.0)?;
                let off = if outliers && u % 5 == 0 { 6.0 } else { 0.0 };
                Some(Correspondence {
                    cell: u as u32,
                    target: [(mu[0] + off) as f32, mu[1] as f32],
                    weight: [1.0, 1.0],
                })
            })
            .collect()
    }

    #[test]
    fn a_frame_pose_is_recovered_from_its_keyframes_correspondences() {
        let k = Pinhole::new(35.0, 35.0, 19.5, 14.5);
        let disparity: Vec<f64> = (0..1200)
            .map(|u| 0.2 + 0.5 * ((u * 37) % 101) as f64 / 100.0)
            .collect();
        let truth = Se3::exp(&Vector6::new(0.05, -0.03, 0.08, 0.02, -0.03, 0.01));
        for outliers in [false, true] {
            let c = cells(&k, &disparity, &truth, outliers);
            let anchors = [Anchor {
                camera_from_world: Se3::identity(),
                disparity: &disparity,
                cells: &c,
                evidence: None,
            }];
            let pose = solve_pose(&k, 40, &anchors, Se3::identity(), 0.05).unwrap();
            let error = (pose * truth.inverse()).log().norm();
            // f32 targets: ~1e-6 px; outliers are held off by the Huber weights.
            let bound = if outliers { 1e-3 } else { 1e-5 };
            assert!(error < bound, "outliers {outliers}: error {error}");
        }
        // Too few cells: no pose.
        let c = cells(&k, &disparity, &truth, false);
        let few = [Anchor {
            camera_from_world: Se3::identity(),
            disparity: &disparity,
            cells: &c[..5],
            evidence: None,
        }];
        assert!(solve_pose(&k, 40, &few, Se3::identity(), 0.05).is_none());
    }
}
