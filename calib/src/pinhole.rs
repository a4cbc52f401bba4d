//! The pinhole camera with inverse-depth points and the analytic Jacobians of the
//! reprojection `μ_ij = Π(T_j · T_i⁻¹ · Π⁻¹(u, d))` (paper Eq. 2).

use crate::se3::Se3;
use nalgebra::{Matrix2x4, Matrix2x6, Matrix3x4, Vector2, Vector3, Vector4};

/// Points whose homogeneous `z` (in the target camera) is not above this are not
/// projected: they lie on or behind the image plane.
pub const MIN_HOMOGENEOUS_Z: f64 = 1e-9;

/// Pinhole intrinsics in pixels. The image is `u` right, `v` down; the camera looks
/// along `+z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along `u`, pixels.
    pub fx: f64,
    /// Focal length along `v`, pixels.
    pub fy: f64,
    /// Principal point `u`, pixels.
    pub cx: f64,
    /// Principal point `v`, pixels.
    pub cy: f64,
}

impl Pinhole {
    /// Builds intrinsics from `(fx, fy, cx, cy)`.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// `(fx, fy, cx, cy)` as an array, the order of every intrinsics Jacobian.
    pub fn to_array(&self) -> [f64; 4] {
        [self.fx, self.fy, self.cx, self.cy]
    }

    /// Inverse of [`Pinhole::to_array`].
    pub fn from_array(k: [f64; 4]) -> Self {
        Self::new(k[0], k[1], k[2], k[3])
    }

    /// The same camera for an image scaled by `s` (e.g. `1/8` for the flow grid), with
    /// pixel centres at integer coordinates: `c' = (c + 0.5)·s − 0.5`.
    pub fn scaled(&self, s: f64) -> Self {
        Self::new(
            self.fx * s,
            self.fy * s,
            (self.cx + 0.5) * s - 0.5,
            (self.cy + 0.5) * s - 0.5,
        )
    }

    /// Projects a homogeneous point `(x, y, z, w)` in the camera frame. Returns `None`
    /// when `z ≤ MIN_HOMOGENEOUS_Z` (behind the camera or on its plane).
    pub fn project(&self, point_in_camera: &Vector4<f64>) -> Option<Vector2<f64>> {
        let p = point_in_camera;
        if p.z <= MIN_HOMOGENEOUS_Z {
            return None;
        }
        Some(Vector2::new(
            self.fx * p.x / p.z + self.cx,
            self.fy * p.y / p.z + self.cy,
        ))
    }

    /// Jacobian of [`Pinhole::project`] with respect to the homogeneous point (2×4; the
    /// `w` column is zero because a ray's image does not depend on its depth).
    pub fn project_jacobian_point(&self, point_in_camera: &Vector4<f64>) -> Matrix2x4<f64> {
        let p = point_in_camera;
        let iz = 1.0 / p.z;
        Matrix2x4::new(
            self.fx * iz,
            0.0,
            -self.fx * p.x * iz * iz,
            0.0,
            0.0,
            self.fy * iz,
            -self.fy * p.y * iz * iz,
            0.0,
        )
    }

    /// Jacobian of [`Pinhole::project`] with respect to `(fx, fy, cx, cy)` at a fixed
    /// point (2×4).
    pub fn project_jacobian_intrinsics(&self, point_in_camera: &Vector4<f64>) -> Matrix2x4<f64> {
        let p = point_in_camera;
        Matrix2x4::new(p.x / p.z, 0.0, 1.0, 0.0, 0.0, p.y / p.z, 0.0, 1.0)
    }

    /// The inverse-depth point `X = ((u − cx)/fx, (v − cy)/fy, 1, d)` of pixel `uv` with
    /// disparity `d` (inverse depth, 1/m).
    pub fn unproject(&self, uv: &Vector2<f64>, disparity: f64) -> Vector4<f64> {
        Vector4::new(
            (uv.x - self.cx) / self.fx,
            (uv.y - self.cy) / self.fy,
            1.0,
            disparity,
        )
    }

    /// Jacobian of [`Pinhole::unproject`] with respect to `(fx, fy, cx, cy)` (4×4; only
    /// the first two rows are non-zero).
    pub fn unproject_jacobian_intrinsics(&self, uv: &Vector2<f64>) -> nalgebra::Matrix4<f64> {
        let mut j = nalgebra::Matrix4::zeros();
        j[(0, 0)] = -(uv.x - self.cx) / (self.fx * self.fx);
        j[(0, 2)] = -1.0 / self.fx;
        j[(1, 1)] = -(uv.y - self.cy) / (self.fy * self.fy);
        j[(1, 3)] = -1.0 / self.fy;
        j
    }
}

/// One reprojected pixel with its Jacobians.
///
/// Poses are `camera_from_world` (world-to-camera, as in the paper) and are perturbed on
/// the left: `T ← exp(ξ) · T`, `ξ = (ρ, φ)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reprojection {
    /// `μ_ij(u)`: the pixel in image `j`.
    pub uv_in_j: Vector2<f64>,
    /// The point in camera `j`, homogeneous with inverse depth: `(x, y, z, d)`; its depth
    /// in metres is `z / d`.
    pub point_in_j: Vector4<f64>,
    /// `∂μ/∂ξ_i` for `camera_i_from_world ← exp(ξ_i) · camera_i_from_world`.
    pub d_uv_d_pose_i: Matrix2x6<f64>,
    /// `∂μ/∂ξ_j` for `camera_j_from_world ← exp(ξ_j) · camera_j_from_world`.
    pub d_uv_d_pose_j: Matrix2x6<f64>,
    /// `∂μ/∂d_i`, the derivative with respect to the source pixel's disparity.
    pub d_uv_d_disparity: Vector2<f64>,
    /// `∂μ/∂(fx, fy, cx, cy)` with one camera shared by both frames (it enters through
    /// the unprojection in `i` and the projection in `j`).
    pub d_uv_d_intrinsics: Matrix2x4<f64>,
}

/// Reprojects pixel `uv_in_i` with disparity `disparity_i` from camera `i` into camera
/// `j`, where `camera_j_from_camera_i = T_j · T_i⁻¹`. Returns `None` when the point does
/// not land in front of camera `j`.
pub fn reproject(
    camera: &Pinhole,
    camera_j_from_camera_i: &Se3,
    uv_in_i: &Vector2<f64>,
    disparity_i: f64,
) -> Option<Reprojection> {
    let x_i = camera.unproject(uv_in_i, disparity_i);
    let y = camera_j_from_camera_i.act_homogeneous(&x_i);
    let uv_in_j = camera.project(&y)?;

    let j_point = camera.project_jacobian_point(&y);
    let d_uv_d_pose_j: Matrix2x6<f64> = j_point * Se3::act_jacobian_left(&y);
    // T_j T_i⁻¹ exp(−ξ_i) = exp(−Ad(T_ji) ξ_i) T_j T_i⁻¹.
    let d_uv_d_pose_i = -d_uv_d_pose_j * camera_j_from_camera_i.adjoint();
    let d_uv_d_disparity = j_point.fixed_columns::<3>(0) * camera_j_from_camera_i.translation;

    let rotation = camera_j_from_camera_i.rotation_matrix();
    let d_xyz_d_k: Matrix3x4<f64> = rotation
        * camera
            .unproject_jacobian_intrinsics(uv_in_i)
            .fixed_rows::<3>(0);
    let d_uv_d_intrinsics =
        camera.project_jacobian_intrinsics(&y) + j_point.fixed_columns::<3>(0) * d_xyz_d_k;

    Some(Reprojection {
        uv_in_j,
        point_in_j: y,
        d_uv_d_pose_i,
        d_uv_d_pose_j,
        d_uv_d_disparity,
        d_uv_d_intrinsics,
    })
}

/// The Euclidean point of pixel `uv` at depth `depth_m` (metres along the optical axis).
pub fn unproject_depth(camera: &Pinhole, uv: &Vector2<f64>, depth_m: f64) -> Vector3<f64> {
    let x = camera.unproject(uv, 1.0);
    Vector3::new(x.x * depth_m, x.y * depth_m, depth_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Vector6};
    use proptest::prelude::*;

    const H: f64 = 1e-6;
    const TOL: f64 = 1e-5;

    /// Relative error of an analytic Jacobian against a central difference, column by
    /// column, each column's scale floored so exact zeros compare absolutely.
    fn check(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>) -> Result<(), TestCaseError> {
        let scale = numeric.norm().max(1e-6);
        for c in 0..numeric.ncols() {
            let err = (analytic.column(c) - numeric.column(c)).norm();
            prop_assert!(
                err <= TOL * scale,
                "column {c}: err {err} scale {scale}\n{analytic}\n{numeric}"
            );
        }
        Ok(())
    }

    fn numeric_jacobian(n: usize, f: impl Fn(&[f64]) -> Vector2<f64>) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(2, n);
        for k in 0..n {
            let mut d = vec![0.0; n];
            d[k] = H;
            let plus = f(&d);
            d[k] = -H;
            let minus = f(&d);
            j.set_column(k, &((plus - minus) / (2.0 * H)));
        }
        j
    }

    fn small_pose() -> impl Strategy<Value = Se3> {
        (
            prop::array::uniform3(-0.5..0.5f64),
            prop::array::uniform3(-0.4..0.4f64),
        )
            .prop_map(|(t, r)| Se3::exp(&Vector6::new(t[0], t[1], t[2], r[0], r[1], r[2])))
    }

    fn camera() -> impl Strategy<Value = Pinhole> {
        (
            300.0..700.0f64,
            300.0..700.0f64,
            280.0..360.0f64,
            200.0..280.0f64,
        )
            .prop_map(|(fx, fy, cx, cy)| Pinhole::new(fx, fy, cx, cy))
    }

    fn pixel() -> impl Strategy<Value = Vector2<f64>> {
        (0.0..640.0f64, 0.0..480.0f64).prop_map(|(u, v)| Vector2::new(u, v))
    }

    proptest! {
        #[test]
        fn project_unproject_round_trips(k in camera(), uv in pixel(), d in 0.05..5.0f64) {
            let back = k.project(&k.unproject(&uv, d)).expect("z = 1");
            prop_assert!((back - uv).norm() < 1e-9);
        }

        #[test]
        fn point_jacobian_matches_finite_differences(k in camera(), uv in pixel(),
            d in 0.05..5.0f64, t in small_pose()) {
            let p = t.act_homogeneous(&k.unproject(&uv, d));
            prop_assume!(p.z > 0.2);
            let numeric = numeric_jacobian(4, |e| {
                k.project(&(p + Vector4::new(e[0], e[1], e[2], e[3]))).expect("in front")
            });
            check(&DMatrix::from_column_slice(2, 4, k.project_jacobian_point(&p).as_slice()), &numeric)?;
        }

        #[test]
        fn reprojection_jacobians_match_finite_differences(k in camera(), uv in pixel(),
            d in 0.05..3.0f64, ti in small_pose(), tj in small_pose()) {
            let tji = tj * ti.inverse();
            let r = reproject(&k, &tji, &uv, d);
            prop_assume!(r.is_some_and(|r| r.point_in_j.z > 0.2));
            let r = r.expect("assumed");

            let at = |k: &Pinhole, ti: &Se3, tj: &Se3, d: f64| {
                reproject(k, &(*tj * ti.inverse()), &uv, d).expect("in front").uv_in_j
            };
            let xi = |e: &[f64]| Vector6::from_column_slice(e);

            let num_i = numeric_jacobian(6, |e| at(&k, &(Se3::exp(&xi(e)) * ti), &tj, d));
            check(&DMatrix::from_column_slice(2, 6, r.d_uv_d_pose_i.as_slice()), &num_i)?;

            let num_j = numeric_jacobian(6, |e| at(&k, &ti, &(Se3::exp(&xi(e)) * tj), d));
            check(&DMatrix::from_column_slice(2, 6, r.d_uv_d_pose_j.as_slice()), &num_j)?;

            let num_d = numeric_jacobian(1, |e| at(&k, &ti, &tj, d + e[0]));
            check(&DMatrix::from_column_slice(2, 1, r.d_uv_d_disparity.as_slice()), &num_d)?;

            let num_k = numeric_jacobian(4, |e| {
                let mut a = k.to_array();
                a.iter_mut().zip(e).for_each(|(a, e)| *a += e);
                at(&Pinhole::from_array(a), &ti, &tj, d)
            });
            check(&DMatrix::from_column_slice(2, 4, r.d_uv_d_intrinsics.as_slice()), &num_k)?;
        }
    }

    #[test]
    fn behind_the_camera_is_not_projected() {
        let k = Pinhole::new(500.0, 500.0, 320.0, 240.0);
        assert!(k.project(&Vector4::new(0.0, 0.0, -1.0, 1.0)).is_none());
        assert!(k.project(&Vector4::new(0.0, 0.0, 0.0, 1.0)).is_none());
    }

    #[test]
    fn scaling_keeps_pixel_centres() {
        let k = Pinhole::new(500.0, 500.0, 319.5, 239.5);
        let s = k.scaled(1.0 / 8.0);
        assert!((s.cx - 39.5).abs() < 1e-12 && (s.cy - 29.5).abs() < 1e-12);
    }
}
