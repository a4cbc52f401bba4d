//! Camera motions modelled on the TUM RGB-D fr3 family: `static`, `xyz`, `rpy`,
//! `halfsphere`. Smooth sums of sinusoids whose phases come from the seed.

use crate::rng::Rng;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rvipe_calib::Se3;
use std::f64::consts::TAU;

/// How the camera moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraMotion {
    /// Held still (millimetre jitter).
    Static,
    /// Translation along the three axes, orientation nearly fixed.
    Xyz,
    /// Rotation about roll, pitch and yaw, position nearly fixed.
    Rpy,
    /// The turn of [`CameraMotion::Rpy`] while the camera also translates ±2.5 cm per axis.
    RpyShift,
    /// Moving on a half sphere around the table, looking at it.
    Halfsphere,
}

/// A camera path, deterministic given its seed.
#[derive(Debug, Clone)]
pub struct CameraPath {
    motion: CameraMotion,
    phase: [f64; 6],
}

/// `world_from_camera` for a camera at `eye` looking at `target`, world `z` up; camera
/// `x` right, `y` down, `z` forward.
pub fn look_at(eye: Vector3<f64>, target: Vector3<f64>) -> Se3 {
    let forward = (target - eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let r = Matrix3::from_columns(&[right, down, forward]);
    Se3::new(
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        eye,
    )
}

impl CameraPath {
    /// A path of `motion` with phases drawn from `seed`.
    pub fn new(motion: CameraMotion, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, 2);
        let mut phase = [0.0; 6];
        phase.iter_mut().for_each(|p| *p = rng.range(0.0, TAU));
        Self { motion, phase }
    }

    /// `world_from_camera` at `t_s` seconds from the start.
    pub fn world_from_camera(&self, t_s: f64) -> Se3 {
        let p = &self.phase;
        let wave = |period: f64, k: usize| (TAU * t_s / period + p[k]).sin();
        let base_eye = Vector3::new(3.0, 0.7, 1.5);
        let base_target = Vector3::new(3.0, 3.7, 0.9);
        match self.motion {
            CameraMotion::Static => {
                let jitter = Vector3::new(wave(1.3, 0), wave(1.7, 1), wave(2.1, 2)) * 0.002;
                let look = Vector3::new(wave(1.9, 3), 0.0, wave(2.3, 4)) * 0.004;
                look_at(base_eye + jitter, base_target + look)
            }
            CameraMotion::Xyz => {
                let d = Vector3::new(0.4 * wave(9.0, 0), 0.3 * wave(13.0, 1), 0.25 * wave(7.0, 2));
                let wobble = Vector3::new(wave(5.0, 3), 0.0, wave(6.0, 4)) * 0.05;
                look_at(base_eye + d, base_target + d + wobble)
            }
            CameraMotion::Rpy | CameraMotion::RpyShift => {
                let base = look_at(base_eye, base_target);
                let (yaw, pitch, roll) = (
                    25f64.to_radians() * wave(8.0, 0),
                    15f64.to_radians() * wave(11.0, 1),
                    15f64.to_radians() * wave(6.0, 2),
                );
                // Camera axes: y down (yaw), x right (pitch), z forward (roll).
                let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw)
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
                let jitter = Vector3::new(wave(3.0, 3), wave(4.0, 4), wave(5.0, 5)) * 0.01;
                // ±2.5 cm per axis, periods 7–11 s: positions up to ~8 cm apart.
                let shift = match self.motion {
                    CameraMotion::RpyShift => {
                        Vector3::new(wave(7.0, 3), wave(9.0, 4), wave(11.0, 5)) * 0.025
                    }
                    _ => Vector3::zeros(),
                };
                Se3::new(base.rotation * turn, base_eye + jitter + shift)
            }
            CameraMotion::Halfsphere => {
                let center = Vector3::new(3.0, 3.2, 0.9);
                let radius = 1.8;
                let azimuth = -std::f64::consts::FRAC_PI_2 + 0.9 * wave(16.0, 0);
                let elevation = 0.35 + 0.25 * wave(11.0, 1);
                let eye = center
                    + Vector3::new(
                        elevation.cos() * azimuth.cos(),
                        elevation.cos() * azimuth.sin(),
                        elevation.sin(),
                    ) * radius;
                look_at(eye, center)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let eye = Vector3::new(1.0, 0.5, 1.4);
        let target = Vector3::new(2.0, 3.0, 0.5);
        let t = look_at(eye, target);
        let target_in_camera = t.inverse().transform_point(&target);
        assert!(target_in_camera.x.abs() < 1e-12 && target_in_camera.y.abs() < 1e-12);
        assert!(target_in_camera.z > 0.0);
        // Down in the image is down in the world.
        let below = t.inverse().transform_point(&(target - Vector3::z() * 0.1));
        assert!(below.y > 0.0);
    }

    #[test]
    fn every_motion_is_smooth_and_stays_in_the_room() {
        for m in [
            CameraMotion::Static,
            CameraMotion::Xyz,
            CameraMotion::Rpy,
            CameraMotion::RpyShift,
            CameraMotion::Halfsphere,
        ] {
            let path = CameraPath::new(m, 11);
            let mut prev = path.world_from_camera(0.0);
            for k in 1..900 {
                let t = path.world_from_camera(k as f64 / 30.0);
                let step = (prev.inverse() * t).log();
                assert!(step.norm() < 0.05, "{m:?} frame {k}: step {}", step.norm());
                let e = t.translation;
                assert!(e.x > 0.3 && e.x < 5.7 && e.y > 0.3 && e.y < 4.7 && e.z > 0.3 && e.z < 2.5);
                prev = t;
            }
        }
    }
}
