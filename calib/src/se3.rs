//! Rigid transforms SE(3) with the exponential map, logarithm, adjoint and the action on
//! homogeneous inverse-depth points.
//!
//! Tangent vectors are ordered `ξ = (ρ, φ)`: translation part first, rotation part
//! (axis–angle) second. Perturbations are applied on the left, `T ← exp(ξ) · T`, which is
//! the convention every Jacobian in this workspace uses.

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector4, Vector6};

/// Below this rotation angle (radians) the closed forms are replaced by Taylor series.
const SMALL_ANGLE: f64 = 1e-2;

/// A rigid transform `b_from_a`: maps points expressed in frame `a` into frame `b`.
///
/// The frames are named by the variable holding it (`world_from_camera`,
/// `camera_from_world`, …); the type itself does not know them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se3 {
    /// Rotation part.
    pub rotation: UnitQuaternion<f64>,
    /// Translation part (the origin of frame `a` expressed in frame `b`).
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

/// The skew-symmetric matrix `[v]×` with `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Left Jacobian of SO(3), `V(φ)`, with `t = V(φ) ρ` in the exponential map.
fn so3_left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let theta = theta2.sqrt();
    let w = skew(phi);
    let (a, b) = if theta < SMALL_ANGLE {
        (
            0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0,
            1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0,
        )
    } else {
        (
            (1.0 - theta.cos()) / theta2,
            (theta - theta.sin()) / (theta2 * theta),
        )
    };
    Matrix3::identity() + w * a + w * w * b
}

/// Inverse of [`so3_left_jacobian`].
fn so3_left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let theta = theta2.sqrt();
    let w = skew(phi);
    let c = if theta < SMALL_ANGLE {
        1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / theta2
    };
    Matrix3::identity() - w * 0.5 + w * w * c
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// Builds a transform from its rotation and translation.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// Builds a transform from a translation and a quaternion given as `(qx, qy, qz, qw)`,
    /// the order of the TUM trajectory format. The quaternion is normalised.
    pub fn from_translation_quaternion(t: [f64; 3], q_xyzw: [f64; 4]) -> Self {
        let q = nalgebra::Quaternion::new(q_xyzw[3], q_xyzw[0], q_xyzw[1], q_xyzw[2]);
        Self::new(UnitQuaternion::from_quaternion(q), Vector3::from(t))
    }

    /// The quaternion as `(qx, qy, qz, qw)`, the order of the TUM trajectory format.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let q = self.rotation.quaternion();
        [q.i, q.j, q.k, q.w]
    }

    /// The rotation as a 3×3 matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// Exponential map `exp(ξ)` with `ξ = (ρ, φ)`.
    pub fn exp(xi: &Vector6<f64>) -> Self {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        Self {
            rotation: UnitQuaternion::from_scaled_axis(phi),
            translation: so3_left_jacobian(&phi) * rho,
        }
    }

    /// Logarithm, the inverse of [`Se3::exp`], with the rotation angle in `[0, π]`.
    pub fn log(&self) -> Vector6<f64> {
        let phi = self.rotation.scaled_axis();
        let rho = so3_left_jacobian_inverse(&phi) * self.translation;
        Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
    }

    /// The inverse transform: `a_from_b` for a `b_from_a`.
    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        Self {
            rotation,
            translation: -(rotation * self.translation),
        }
    }

    /// Composition `self · other`: for `c_from_b` and `b_from_a`, returns `c_from_a`.
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The adjoint `Ad_T`, with `T · exp(ξ) = exp(Ad_T ξ) · T`.
    pub fn adjoint(&self) -> Matrix6<f64> {
        let r = self.rotation_matrix();
        let mut ad = Matrix6::zeros();
        ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        ad.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(skew(&self.translation) * r));
        ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        ad
    }

    /// The transform a fraction `s` (clamped to `[0, 1]`) of the way from `self` to
    /// `other` along the geodesic, as a left increment: `exp(s · log(other · self⁻¹))`,
    /// so that `s = 1` gives `other · self⁻¹`.
    pub fn fraction_towards(&self, other: &Self, s: f64) -> Self {
        Self::exp(&(s.clamp(0.0, 1.0) * (*other * self.inverse()).log()))
    }

    /// Transforms a Euclidean point.
    pub fn transform_point(&self, point: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * point + self.translation
    }

    /// Acts on a homogeneous point `X = (x, y, z, w)`: returns `(R·(x, y, z) + t·w, w)`.
    ///
    /// With inverse-depth points `X = (x/z, y/z, 1, 1/z)` this is the same ray as the
    /// transformed Euclidean point, and it stays finite for points at infinity (`w = 0`).
    pub fn act_homogeneous(&self, point: &Vector4<f64>) -> Vector4<f64> {
        let xyz = self.rotation * point.xyz() + self.translation * point.w;
        Vector4::new(xyz.x, xyz.y, xyz.z, point.w)
    }

    /// Jacobian of `exp(ξ) · X` with respect to `ξ` at `ξ = 0`, for a homogeneous point
    /// `X = (y, w)` already expressed in the target frame: `[w·I, −[y]×]` (4×6, last row 0).
    pub fn act_jacobian_left(point: &Vector4<f64>) -> nalgebra::Matrix4x6<f64> {
        let mut j = nalgebra::Matrix4x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * point.w));
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-skew(&point.xyz())));
        j
    }
}

/// A pose with its timestamp, one line of a TUM trajectory file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// Seconds, on whatever clock the sequence uses.
    pub timestamp_s: f64,
    /// Camera-to-world, as in TUM `groundtruth.txt`.
    pub world_from_camera: Se3,
}

impl std::ops::Mul for Se3 {
    type Output = Se3;
    fn mul(self, rhs: Se3) -> Se3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn vec6(max_rot: f64) -> impl Strategy<Value = Vector6<f64>> {
        (
            prop::array::uniform3(-3.0..3.0f64),
            prop::array::uniform3(-1.0..1.0f64),
            0.0..max_rot,
        )
            .prop_map(|(rho, axis, angle)| {
                let a = Vector3::from(axis);
                let phi = if a.norm() > 1e-9 {
                    a.normalize() * angle
                } else {
                    Vector3::zeros()
                };
                Vector6::new(rho[0], rho[1], rho[2], phi.x, phi.y, phi.z)
            })
    }

    fn close(a: &Se3, b: &Se3, tol: f64) -> bool {
        (a.translation - b.translation).norm() < tol && a.rotation.angle_to(&b.rotation) < tol
    }

    proptest! {
        #[test]
        fn half_the_way_twice_is_the_whole_way(xi in vec6(2.0), d in vec6(1.0)) {
            let a = Se3::exp(&xi);
            let b = Se3::exp(&d) * a;
            let close = |x: Se3, y: Se3| (x * y.inverse()).log().norm() < 1e-9;
            prop_assert!(close(a.fraction_towards(&b, 0.0), Se3::identity()));
            prop_assert!(close(a.fraction_towards(&b, 1.0) * a, b));
            prop_assert!(close(a.fraction_towards(&b, 3.0), a.fraction_towards(&b, 1.0)));
            let half = a.fraction_towards(&b, 0.5);
            prop_assert!(close(half * half * a, b));
        }

        #[test]
        fn log_of_exp_round_trips(xi in vec6(3.1)) {
            let back = Se3::exp(&xi).log();
            prop_assert!((back - xi).norm() < 1e-9 * (1.0 + xi.norm()), "{xi} -> {back}");
        }

        #[test]
        fn log_of_exp_round_trips_near_zero(xi in vec6(1e-4)) {
            let back = Se3::exp(&xi).log();
            prop_assert!((back - xi).norm() < 1e-12 * (1.0 + xi.norm()));
        }

        #[test]
        fn exp_of_log_round_trips(xi in vec6(std::f64::consts::PI - 1e-3)) {
            let t = Se3::exp(&xi);
            prop_assert!(close(&Se3::exp(&t.log()), &t, 1e-9));
        }

        #[test]
        fn inverse_composes_to_identity(xi in vec6(3.0)) {
            let t = Se3::exp(&xi);
            prop_assert!(close(&(t * t.inverse()), &Se3::identity(), 1e-12));
            prop_assert!(close(&(t.inverse() * t), &Se3::identity(), 1e-12));
        }

        #[test]
        fn adjoint_moves_perturbations_across(xi in vec6(2.0), d in vec6(0.5)) {
            let t = Se3::exp(&xi);
            let lhs = t * Se3::exp(&d);
            let rhs = Se3::exp(&(t.adjoint() * d)) * t;
            prop_assert!(close(&lhs, &rhs, 1e-9));
        }

        #[test]
        fn homogeneous_action_matches_euclidean(xi in vec6(3.0),
            p in prop::array::uniform3(-5.0..5.0f64), z in 0.2..10.0f64) {
            let t = Se3::exp(&xi);
            let euclid = Vector3::new(p[0], p[1], z);
            let inv_depth = Vector4::new(p[0] / z, p[1] / z, 1.0, 1.0 / z);
            let h = t.act_homogeneous(&inv_depth);
            let e = t.transform_point(&euclid);
            prop_assert!((h.xyz() / h.w - e).norm() < 1e-9 * (1.0 + e.norm()));
        }

        #[test]
        fn left_action_jacobian_matches_finite_differences(xi in vec6(3.0),
            p in prop::array::uniform4(-2.0..2.0f64)) {
            let t = Se3::exp(&xi);
            let x = Vector4::from(p);
            let y = t.act_homogeneous(&x);
            let analytic = Se3::act_jacobian_left(&y);
            let h = 1e-6;
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = h;
                let plus = (Se3::exp(&d) * t).act_homogeneous(&x);
                d[k] = -h;
                let minus = (Se3::exp(&d) * t).act_homogeneous(&x);
                let numeric = (plus - minus) / (2.0 * h);
                let err = (numeric - analytic.column(k)).norm();
                prop_assert!(err <= 1e-5 * numeric.norm().max(1e-3), "col {k}: {err}");
            }
        }
    }

    #[test]
    fn tum_quaternion_order_round_trips() {
        let t = Se3::exp(&Vector6::new(0.1, 0.2, 0.3, 0.4, -0.5, 0.6));
        let back = Se3::from_translation_quaternion(t.translation.into(), t.quaternion_xyzw());
        assert!(close(&t, &back, 1e-15));
    }
}
