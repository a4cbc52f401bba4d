//! The intrinsics floor: the ATE that a wrong `K` alone leaves a camera that keeps its
//! orientation, which no flow or metric depth prior can remove.

use nalgebra::Matrix3;
use rvipe_calib::{Pinhole, Se3, StampedPose};

/// The trajectory a tracker exact in everything but its intrinsics (`estimated` where
/// the camera has `truth`) gives a camera that keeps `reference`'s first orientation `R₀`.
/// Each camera-frame point maps by `A = K_est⁻¹·K_true` (depth kept: a principal point
/// off by `δ` shears by `δ/f` of the depth, a focal length off by `e` scales across the
/// view by `1/(1+e)`), so the world maps by `R₀·A·R₀ᵀ` about the first camera centre,
/// and every correspondence reprojects as the true scene's does: neither flow nor a
/// metric depth prior can tell the two apart. Its ATE against `reference` is the floor
/// that intrinsics error leaves such a camera; for a camera that turns, where the
/// ambiguity breaks, an estimate of the figure only.
pub fn at_intrinsics(
    reference: &[StampedPose],
    truth: &Pinhole,
    estimated: &Pinhole,
) -> Vec<StampedPose> {
    let Some(first) = reference.first() else {
        return Vec::new();
    };
    let a = Matrix3::new(
        truth.fx / estimated.fx,
        0.0,
        (truth.cx - estimated.cx) / estimated.fx,
        0.0,
        truth.fy / estimated.fy,
        (truth.cy - estimated.cy) / estimated.fy,
        0.0,
        0.0,
        1.0,
    );
    let r0 = first.world_from_camera.rotation.to_rotation_matrix();
    let world = r0.matrix() * a * r0.matrix().transpose();
    let c0 = first.world_from_camera.translation;
    reference
        .iter()
        .map(|p| StampedPose {
            timestamp_s: p.timestamp_s,
            world_from_camera: Se3::new(
                p.world_from_camera.rotation,
                c0 + world * (p.world_from_camera.translation - c0),
            ),
        })
        .collect()
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Alignment, evaluate};
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn a_scene_mapped_at_the_wrong_intrinsics_reprojects_as_the_true_one() {
        // A camera that translates and keeps its orientation, a few scene points.
        let turn = UnitQuaternion::from_euler_angles(-1.4, 0.05, 0.3);
        let reference: Vec<StampedPose> = (0..20)
            .map(|k| {
                let t = k as f64 * 0.1;
                let c = Vector3::new(0.4 * t.sin(), 0.3 * (1.3 * t).cos(), 0.25 * t);
                StampedPose {
                    timestamp_s: t,
                    world_from_camera: Se3::new(turn, c),
                }
            })
            .collect();
        let truth = Pinhole::new(535.4, 539.2, 329.1, 229.9);
        let estimated = Pinhole::new(538.2, 538.2, 319.5, 239.5);
        let moved = at_intrinsics(&reference, &truth, &estimated);
        let (r0, c0) = (
            turn.to_rotation_matrix(),
            reference[0].world_from_camera.translation,
        );
        let matrix = |k: &Pinhole| Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let a = matrix(&estimated).try_inverse().expect("invertible") * matrix(&truth);
        let world = r0.matrix() * a * r0.matrix().transpose();
        let points = [
            Vector3::new(0.3, -0.2, 2.5),
            Vector3::new(-1.0, 0.7, 4.0),
            Vector3::new(0.1, 0.1, 1.2),
        ];
        for (p, q) in reference.iter().zip(&moved) {
            for x in points {
                // The point in front of the first camera, in world coordinates.
                let x = reference[0].world_from_camera.transform_point(&x);
                let seen = |pose: &Se3, k: &Pinhole, x: &Vector3<f64>| {
                    let c = pose.inverse().transform_point(x);
                    k.project(&c.push(1.0)).expect("in front")
                };
                let x_moved = c0 + world * (x - c0);
                let (u, v) = (
                    seen(&p.world_from_camera, &truth, &x),
                    seen(&q.world_from_camera, &estimated, &x_moved),
                );
                assert!((u - v).norm() < 1e-9, "{u} vs {v}");
            }
        }
        // A shear (1.8% of the depth motion, 0.14 m RMS, across the view) is no
        // similarity: part of it stays (0.7 mm here).
        let floor = evaluate(&reference, &moved, Alignment::Sim3, 1e-6).expect("aligned");
        assert!(floor.ate_m.rmse > 3e-4, "{}", floor.ate_m.rmse);
        let exact = at_intrinsics(&reference, &truth, &truth);
        let none = evaluate(&reference, &exact, Alignment::Sim3, 1e-6).expect("aligned");
        assert!(none.ate_m.rmse < 1e-12, "{}", none.ate_m.rmse);
    }
}
