//! Trajectory evaluation: timestamp association, Umeyama alignment (SE(3) or Sim(3)),
//! absolute trajectory error (ATE) and relative pose error (RPE).
//!
//! The conventions are those of the `evo` package (`evo_ape` / `evo_rpe` with the TUM
//! format), so figures agree with it to rounding: association walks the trajectory with
//! fewer poses and takes the nearest stamp of the other within `max_diff` (a stamp of the
//! longer one may serve twice); the estimate is aligned onto the reference; ATE is the
//! translation error after alignment; RPE compares consecutive associated poses,
//! `E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)` with `Q` the reference and `P` the aligned estimate.
//!
//! ```
//! use rvipe_calib::Se3;
//! use rvipe_eval::{evaluate, Alignment, StampedPose};
//!
//! let gt: Vec<StampedPose> = (0..10)
//!     .map(|k| StampedPose {
//!         timestamp_s: k as f64,
//!         world_from_camera: Se3::new(Default::default(), [k as f64, (k * k) as f64, 0.0].into()),
//!     })
//!     .collect();
//! let errors = evaluate(&gt, &gt, Alignment::Sim3, 0.02).unwrap();
//! assert!(errors.ate_m.rmse < 1e-12);
//! ```

use nalgebra::{Matrix3, Vector3};

mod intrinsics_floor;
pub use intrinsics_floor::at_intrinsics;
use rvipe_calib::Se3;
pub use rvipe_calib::StampedPose;

/// Which similarity the estimate is aligned with before the errors are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// Rotation and translation (`evo_ape -a`).
    Se3,
    /// Rotation, translation and scale (`evo_ape -as`).
    Sim3,
}

/// Evaluation failures.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// No timestamp of one trajectory lies within `max_diff` of the other's.
    #[error(
        "no matching timestamps within {max_diff_s} s ({reference} reference poses, {estimate} estimated poses)"
    )]
    NoMatches {
        /// The association window.
        max_diff_s: f64,
        /// Reference pose count.
        reference: usize,
        /// Estimate pose count.
        estimate: usize,
    },
    /// Too few or collinear positions: the alignment is not determined.
    #[error("degenerate point sets ({pairs} associated poses): alignment is not determined")]
    Degenerate {
        /// Associated pairs.
        pairs: usize,
    },
}

/// A similarity transform `reference_from_estimate`: `p ↦ scale · R p + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Rotation.
    pub rotation: Matrix3<f64>,
    /// Translation.
    pub translation: Vector3<f64>,
    /// Scale (1 for SE(3) alignment).
    pub scale: f64,
}

impl Similarity {
    /// Applies the similarity to a point.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }
}

/// Summary of a set of non-negative errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// Maximum.
    pub max: f64,
}

impl ErrorStats {
    /// Statistics of `errors`; all zero for an empty slice.
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return Self::default();
        }
        let n = errors.len() as f64;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let m = sorted.len();
        let median = if m % 2 == 1 {
            sorted[m / 2]
        } else {
            0.5 * (sorted[m / 2 - 1] + sorted[m / 2])
        };
        Self {
            rmse: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            mean: errors.iter().sum::<f64>() / n,
            median,
            max: sorted[m - 1],
        }
    }
}

/// The result of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryErrors {
    /// Associated pose pairs.
    pub pairs: usize,
    /// `reference_from_estimate` found by Umeyama.
    pub alignment: Similarity,
    /// Absolute translation error after alignment, metres.
    pub ate_m: ErrorStats,
    /// Translational relative error between consecutive associated poses, metres.
    pub rpe_trans_m: ErrorStats,
    /// Rotational relative error between consecutive associated poses, degrees.
    pub rpe_rot_deg: ErrorStats,
    /// Orientation drift, degrees: per associated pose, the angle between its rotation
    /// from the first associated pose in the estimate and in the reference. Independent
    /// of the alignment, so it shows what ATE cannot where the camera barely translates
    /// (a camera turning in place: ATE aligns positions only).
    pub rotation_drift_deg: ErrorStats,
}

/// Associates two sorted or unsorted stamp lists the way `evo` does; returns index pairs
/// `(reference, estimate)` in the order of the shorter list (the estimate when equal).
pub fn associate(reference_s: &[f64], estimate_s: &[f64], max_diff_s: f64) -> Vec<(usize, usize)> {
    let estimate_is_short = estimate_s.len() <= reference_s.len();
    let (short, long) = if estimate_is_short {
        (estimate_s, reference_s)
    } else {
        (reference_s, estimate_s)
    };
    let matches = nearest_matches(short, long, max_diff_s);
    matches
        .into_iter()
        .map(|(s, l)| if estimate_is_short { (l, s) } else { (s, l) })
        .collect()
}

/// For each stamp of `a`, the nearest stamp of `b` within `max_diff`.
fn nearest_matches(a: &[f64], b: &[f64], max_diff: f64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    if b.is_empty() {
        return out;
    }
    let sorted = b.windows(2).all(|w| w[1] >= w[0]);
    for (ia, &sa) in a.iter().enumerate() {
        if !sorted {
            // Linear scan: the first minimum, as numpy's argmin.
            let (ib, diff) = b.iter().map(|sb| (sb - sa).abs()).enumerate().fold(
                (0, f64::INFINITY),
                |best, (i, d)| if d < best.1 { (i, d) } else { best },
            );
            if diff <= max_diff {
                out.push((ia, ib));
            }
            continue;
        }
        if sa < b[0] - max_diff || sa > b[b.len() - 1] + max_diff {
            continue;
        }
        // Insertion point to the right of equal stamps (numpy searchsorted side="right").
        let upper = b.partition_point(|&sb| sb <= sa).min(b.len() - 1);
        let diff_ub = b[upper] - sa;
        let diff_lb = if upper > 0 {
            sa - b[upper - 1]
        } else {
            f64::INFINITY
        };
        if diff_ub <= max_diff && diff_ub < diff_lb {
            out.push((ia, upper));
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            out.push((ia, upper - 1));
        }
    }
    out
}

/// Least-squares `target ≈ scale · R · source + t` (Umeyama 1991). `scale` is fixed at 1
/// unless `with_scale`.
pub fn umeyama(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Similarity, EvalError> {
    let n = source.len().min(target.len());
    let degenerate = EvalError::Degenerate { pairs: n };
    if n < 2 {
        return Err(degenerate);
    }
    let inv_n = 1.0 / n as f64;
    let mean_s = source[..n].iter().sum::<Vector3<f64>>() * inv_n;
    let mean_t = target[..n].iter().sum::<Vector3<f64>>() * inv_n;
    let mut sigma_s = 0.0;
    let mut cov = Matrix3::zeros();
    for (s, t) in source[..n].iter().zip(&target[..n]) {
        let ds = s - mean_s;
        sigma_s += ds.norm_squared();
        cov += (t - mean_t) * ds.transpose();
    }
    sigma_s *= inv_n;
    cov *= inv_n;

    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(degenerate);
    };
    let d = svd.singular_values;
    if d.iter().filter(|&&x| x > f64::EPSILON).count() < 2 {
        return Err(degenerate);
    }
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        // Flip the axis of the smallest singular value to get a proper rotation.
        s[d.imin()] = -1.0;
    }
    let rotation = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = if with_scale {
        if sigma_s <= 0.0 {
            return Err(degenerate);
        }
        d.component_mul(&s).sum() / sigma_s
    } else {
        1.0
    };
    let translation = mean_t - rotation * mean_s * scale;
    Ok(Similarity {
        rotation,
        translation,
        scale,
    })
}

/// The (reference, estimate) index pairs whose stamps associate within `max_diff_s`;
/// an error when none do.
fn matched_pairs(
    reference: &[StampedPose],
    estimate: &[StampedPose],
    max_diff_s: f64,
) -> Result<Vec<(usize, usize)>, EvalError> {
    let stamps = |t: &[StampedPose]| t.iter().map(|p| p.timestamp_s).collect::<Vec<_>>();
    let pairs = associate(&stamps(reference), &stamps(estimate), max_diff_s);
    if pairs.is_empty() {
        return Err(EvalError::NoMatches {
            max_diff_s,
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    Ok(pairs)
}

/// The ATE of `estimate` under a given `alignment` (estimate → reference), e.g. the one
/// [`evaluate`] fitted to a longer trajectory of which `estimate` is a subset: the
/// keyframes' errors under the full-rate trajectory's alignment, which a fit to few,
/// barely moving keyframes cannot absorb.
pub fn ate_under(
    reference: &[StampedPose],
    estimate: &[StampedPose],
    alignment: &Similarity,
    max_diff_s: f64,
) -> Result<ErrorStats, EvalError> {
    let pairs = matched_pairs(reference, estimate, max_diff_s)?;
    let ate: Vec<f64> = pairs
        .iter()
        .map(|&(r, e)| {
            let p = alignment.apply(&estimate[e].world_from_camera.translation);
            (reference[r].world_from_camera.translation - p).norm()
        })
        .collect();
    Ok(ErrorStats::of(&ate))
}

/// Associates, aligns the estimate onto the reference and measures ATE and RPE.
pub fn evaluate(
    reference: &[StampedPose],
    estimate: &[StampedPose],
    alignment: Alignment,
    max_diff_s: f64,
) -> Result<TrajectoryErrors, EvalError> {
    let pairs = matched_pairs(reference, estimate, max_diff_s)?;
    let q: Vec<Se3> = pairs
        .iter()
        .map(|&(r, _)| reference[r].world_from_camera)
        .collect();
    let p_raw: Vec<Se3> = pairs
        .iter()
        .map(|&(_, e)| estimate[e].world_from_camera)
        .collect();
    let positions = |poses: &[Se3]| poses.iter().map(|p| p.translation).collect::<Vec<_>>();
    let sim = umeyama(
        &positions(&p_raw),
        &positions(&q),
        alignment == Alignment::Sim3,
    )?;

    let rotation = nalgebra::UnitQuaternion::from_matrix(&sim.rotation);
    let p: Vec<Se3> = p_raw
        .iter()
        .map(|pose| Se3::new(rotation * pose.rotation, sim.apply(&pose.translation)))
        .collect();

    let ate: Vec<f64> = q
        .iter()
        .zip(&p)
        .map(|(q, p)| (q.translation - p.translation).norm())
        .collect();
    let drift: Vec<f64> = q
        .iter()
        .zip(&p)
        .map(|(qk, pk)| {
            let turned_q = q[0].rotation.inverse() * qk.rotation;
            let turned_p = p[0].rotation.inverse() * pk.rotation;
            (turned_q.inverse() * turned_p).angle().to_degrees()
        })
        .collect();
    let (mut rpe_t, mut rpe_r) = (Vec::new(), Vec::new());
    for k in 1..q.len() {
        let rel_q = q[k - 1].inverse() * q[k];
        let rel_p = p[k - 1].inverse() * p[k];
        let e = rel_q.inverse() * rel_p;
        rpe_t.push(e.translation.norm());
        rpe_r.push(e.rotation.angle().to_degrees());
    }
    Ok(TrajectoryErrors {
        pairs: pairs.len(),
        alignment: sim,
        ate_m: ErrorStats::of(&ate),
        rpe_trans_m: ErrorStats::of(&rpe_t),
        rpe_rot_deg: ErrorStats::of(&rpe_r),
        rotation_drift_deg: ErrorStats::of(&drift),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector6};

    fn trajectory(n: usize) -> Vec<StampedPose> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.1;
                let xi = Vector6::new(t.sin(), (1.3 * t).cos(), 0.3 * t, 0.2 * t, 0.1, -0.3 * t);
                StampedPose {
                    timestamp_s: 100.0 + t,
                    world_from_camera: Se3::exp(&xi),
                }
            })
            .collect()
    }

    #[test]
    fn sim3_alignment_recovers_a_known_similarity() {
        let gt = trajectory(50);
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let offset = Vector3::new(1.0, -2.0, 0.5);
        let scale = 0.37;
        // estimate = (reference_from_estimate)⁻¹ applied to the ground truth
        let est: Vec<StampedPose> = gt
            .iter()
            .map(|p| StampedPose {
                timestamp_s: p.timestamp_s + 0.004,
                world_from_camera: Se3::new(
                    r * p.world_from_camera.rotation,
                    r * p.world_from_camera.translation * scale + offset,
                ),
            })
            .collect();
        let e = evaluate(&gt, &est, Alignment::Sim3, 0.02).expect("aligned");
        assert_eq!(e.pairs, 50);
        assert!((e.alignment.scale - 1.0 / scale).abs() < 1e-9);
        assert!(e.ate_m.max < 1e-9, "{:?}", e.ate_m);
        assert!(e.rpe_trans_m.max < 1e-9 && e.rpe_rot_deg.max < 1e-6);
        assert!(
            e.rotation_drift_deg.max < 1e-6,
            "{:?}",
            e.rotation_drift_deg
        );

        let se3 = evaluate(&gt, &est, Alignment::Se3, 0.02).expect("aligned");
        assert!(
            se3.ate_m.rmse > 0.1,
            "wrong scale must show: {:?}",
            se3.ate_m
        );
    }

    #[test]
    fn ate_under_an_alignment_is_evaluates_under_its_own_and_worse_under_a_wrong_one() {
        let gt = trajectory(40);
        // A noisy estimate: every third pose off by a few millimetres.
        let est: Vec<StampedPose> = gt
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let mut pose = p.world_from_camera;
                if k % 3 == 0 {
                    pose.translation += Vector3::new(0.004, -0.002, 0.003);
                }
                StampedPose {
                    timestamp_s: p.timestamp_s,
                    world_from_camera: pose,
                }
            })
            .collect();
        let e = evaluate(&gt, &est, Alignment::Sim3, 1e-6).expect("aligned");
        let same = ate_under(&gt, &est, &e.alignment, 1e-6).expect("matched");
        assert!((same.rmse - e.ate_m.rmse).abs() < 1e-12 && same.rmse > 1e-3);
        // A subset under the whole trajectory's alignment, and under a shifted one.
        let subset: Vec<StampedPose> = est.iter().step_by(4).copied().collect();
        let under = ate_under(&gt, &subset, &e.alignment, 1e-6).expect("matched");
        assert!(under.rmse > 0.0 && under.rmse < 0.01);
        let shifted = Similarity {
            translation: e.alignment.translation + Vector3::new(0.05, 0.0, 0.0),
            ..e.alignment
        };
        let off = ate_under(&gt, &subset, &shifted, 1e-6).expect("matched");
        assert!(off.rmse > 0.04, "{off:?}");
        assert!(matches!(
            ate_under(&gt[..2], &subset[5..], &e.alignment, 1e-6),
            Err(EvalError::NoMatches { .. })
        ));
    }

    #[test]
    fn rotation_drift_shows_an_over_rotated_turn_that_ate_cannot() {
        // A camera turning 40° about its vertical axis in place (1 mm of jitter), and an
        // estimate that turns 10% too far: positions agree, orientations drift to 4°.
        let turn = |k: usize, gain: f64| {
            let t = k as f64 / 99.0;
            StampedPose {
                timestamp_s: k as f64 * 0.1,
                world_from_camera: Se3::new(
                    UnitQuaternion::from_euler_angles(0.0, gain * 40f64.to_radians() * t, 0.0),
                    Vector3::new(0.001 * (7.0 * t).sin(), 0.001 * (5.0 * t).cos(), 0.0),
                ),
            }
        };
        let gt: Vec<StampedPose> = (0..100).map(|k| turn(k, 1.0)).collect();
        let est: Vec<StampedPose> = (0..100).map(|k| turn(k, 1.1)).collect();
        let e = evaluate(&gt, &est, Alignment::Sim3, 0.02).expect("aligned");
        assert!(e.ate_m.max < 1e-9, "{:?}", e.ate_m);
        assert!(
            (e.rotation_drift_deg.max - 4.0).abs() < 1e-6,
            "{:?}",
            e.rotation_drift_deg
        );
        assert!(e.rotation_drift_deg.median > 1.9 && e.rotation_drift_deg.median < 2.1);
    }

    #[test]
    fn association_follows_evo() {
        let reference = [0.0, 0.25, 0.5, 0.75, 1.0];
        let estimate = [0.125, 0.52, 2.0];
        // The shorter list (estimate) is walked; 0.125 ties between 0.0 and 0.25 and evo
        // takes the lower one; 2.0 is farther than 0.13 from every reference stamp.
        let pairs = associate(&reference, &estimate, 0.13);
        assert_eq!(pairs, vec![(0, 0), (2, 1)]);
        assert!(associate(&reference, &[9.0], 0.02).is_empty());
        // Unsorted input takes the linear path and finds the same neighbours.
        assert_eq!(associate(&[0.2, 0.0, 0.1], &[0.09], 0.02), vec![(2, 0)]);
    }

    #[test]
    fn noise_gives_the_expected_rmse() {
        let gt = trajectory(200);
        let est: Vec<StampedPose> = gt
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let mut q = *p;
                // ±1 cm along x, alternating: mean-free, RMSE 1 cm before alignment.
                q.world_from_camera.translation.x += if k % 2 == 0 { 0.01 } else { -0.01 };
                q
            })
            .collect();
        let e = evaluate(&gt, &est, Alignment::Se3, 0.02).expect("aligned");
        assert!((e.ate_m.rmse - 0.01).abs() < 2e-4, "{:?}", e.ate_m);
    }

    #[test]
    fn no_overlap_is_an_error() {
        let gt = trajectory(10);
        let mut est = trajectory(10);
        est.iter_mut().for_each(|p| p.timestamp_s += 50.0);
        assert!(matches!(
            evaluate(&gt, &est, Alignment::Se3, 0.02),
            Err(EvalError::NoMatches { .. })
        ));
        assert!(matches!(
            evaluate(&gt[..1], &gt[..1], Alignment::Se3, 0.02),
            Err(EvalError::Degenerate { .. })
        ));
    }
}
