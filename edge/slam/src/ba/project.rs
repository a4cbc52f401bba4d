//! The reprojection of the BA hot loop: the same `μ_ij` and Jacobians as
//! [`rvipe_calib::reproject`], with the per-edge transform precomputed once and the
//! target-pose Jacobian written out in closed form. The source pose's Jacobian is
//! `−∂μ/∂ξ_j · Ad(T_ji)`, which BA applies once per edge, not per pixel.

use rvipe_calib::{Pinhole, Se3};

/// `T_j · T_i⁻¹` of one edge as a rotation matrix (row-major) and a translation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EdgeFrame {
    r: [f64; 9],
    t: [f64; 3],
}

impl EdgeFrame {
    pub(crate) fn new(camera_j_from_camera_i: &Se3) -> Self {
        let m = camera_j_from_camera_i.rotation_matrix();
        let t = camera_j_from_camera_i.translation;
        Self {
            r: [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ],
            t: [t.x, t.y, t.z],
        }
    }

    /// `R·(x, y, 1) + t·d`.
    #[inline]
    fn apply(&self, x: f64, y: f64, d: f64) -> [f64; 3] {
        let r = &self.r;
        [
            r[0] * x + r[1] * y + r[2] + self.t[0] * d,
            r[3] * x + r[4] * y + r[5] + self.t[1] * d,
            r[6] * x + r[7] * y + r[8] + self.t[2] * d,
        ]
    }
}

/// `μ` and its Jacobians for one pixel (left perturbations of `camera_from_world`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PixelJacobians {
    pub mu: [f64; 2],
    /// `∂μ/∂ξ_j`, rows `u`, `v`.
    pub jj: [[f64; 6]; 2],
    /// `∂μ/∂d_i`.
    pub jd: [f64; 2],
    /// `∂μ/∂(fx, fy, cx, cy)`.
    pub jk: [[f64; 4]; 2],
}

/// Whether a point with homogeneous depth `z` and disparity `d` lies more than
/// `min_depth_m` in front of the camera.
#[inline]
fn in_front(z: f64, d: f64, min_depth_m: f64) -> bool {
    z > 0.0 && z > min_depth_m * d.max(0.0)
}

/// Grid pixel `(u, v)` with disparity `d` into camera `j`: `None` unless the point
/// lies more than `min_depth_m` in front of camera `j`.
#[inline]
pub(crate) fn reproject_point(
    k: &Pinhole,
    f: &EdgeFrame,
    u: f64,
    v: f64,
    d: f64,
    min_depth_m: f64,
) -> Option<[f64; 2]> {
    let (x, y) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    let p = f.apply(x, y, d);
    if !in_front(p[2], d, min_depth_m) {
        return None;
    }
    let iz = 1.0 / p[2];
    Some([k.fx * p[0] * iz + k.cx, k.fy * p[1] * iz + k.cy])
}

/// [`reproject_point`] with every Jacobian. Inlined so the Jacobians go from registers
/// straight to where the caller keeps them (a returned copy is written and read back
/// at once, and the read waits for the writes).
#[inline(always)]
pub(crate) fn reproject_with_jacobians(
    k: &Pinhole,
    f: &EdgeFrame,
    u: f64,
    v: f64,
    d: f64,
    min_depth_m: f64,
) -> Option<PixelJacobians> {
    let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
    let (x, y) = ((u - k.cx) * ifx, (v - k.cy) * ify);
    let [px, py, pz] = f.apply(x, y, d);
    if !in_front(pz, d, min_depth_m) {
        return None;
    }
    let iz = 1.0 / pz;
    // Rows of ∂π/∂p: a = (fx/z, 0, −fx x/z²), b = (0, fy/z, −fy y/z²).
    let (a0, a2) = (k.fx * iz, -k.fx * px * iz * iz);
    let (b1, b2) = (k.fy * iz, -k.fy * py * iz * iz);
    // ∂p/∂ξ_j = [d·I | −[p]×].
    let jj = [
        [a0 * d, 0.0, a2 * d, a2 * py, a0 * pz - a2 * px, -a0 * py],
        [0.0, b1 * d, b2 * d, -b1 * pz + b2 * py, -b2 * px, b1 * px],
    ];
    // M = ∂π/∂p · R, for the unprojection's intrinsics Jacobian ∂x/∂K.
    let r = &f.r;
    let m0 = [
        a0 * r[0] + a2 * r[6],
        a0 * r[1] + a2 * r[7],
        a0 * r[2] + a2 * r[8],
    ];
    let m1 = [
        b1 * r[3] + b2 * r[6],
        b1 * r[4] + b2 * r[7],
        b1 * r[5] + b2 * r[8],
    ];
    let t = f.t;
    let jd = [a0 * t[0] + a2 * t[2], b1 * t[1] + b2 * t[2]];
    // Intrinsics: direct through π, and through the unprojection ∂x/∂K.
    let jk = [
        [
            px * iz - m0[0] * x * ifx,
            -m0[1] * y * ify,
            1.0 - m0[0] * ifx,
            -m0[1] * ify,
        ],
        [
            -m1[0] * x * ifx,
            py * iz - m1[1] * y * ify,
            -m1[0] * ifx,
            1.0 - m1[1] * ify,
        ],
    ];
    Some(PixelJacobians {
        mu: [k.fx * px * iz + k.cx, k.fy * py * iz + k.cy],
        jj,
        jd,
        jk,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector6};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn matches_the_reference_reprojection(
            t in prop::array::uniform3(-0.5..0.5f64), w in prop::array::uniform3(-0.4..0.4f64),
            u in 0.0..80.0f64, v in 0.0..60.0f64, d in 0.05..3.0f64,
            fx in 30.0..90.0f64, fy in 30.0..90.0f64, cx in 30.0..50.0f64, cy in 20.0..40.0f64) {
            let k = Pinhole::new(fx, fy, cx, cy);
            let tji = Se3::exp(&Vector6::new(t[0], t[1], t[2], w[0], w[1], w[2]));
            let reference = rvipe_calib::reproject(&k, &tji, &Vector2::new(u, v), d);
            prop_assume!(reference.is_some_and(|r| r.point_in_j.z > 0.2 * d.max(1.0)));
            let r = reference.expect("assumed");
            let fast = reproject_with_jacobians(&k, &EdgeFrame::new(&tji), u, v, d, 0.0).expect("in front");
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
            // What BA uses for the source pose: ∂μ/∂ξ_i = −∂μ/∂ξ_j · Ad(T_ji).
            let jj = nalgebra::Matrix2x6::from_fn(|row, c| fast.jj[row][c]);
            let ji = -jj * tji.adjoint();
            for row in 0..2 {
                prop_assert!(close(fast.mu[row], r.uv_in_j[row]));
                prop_assert!(close(fast.jd[row], r.d_uv_d_disparity[row]));
                for c in 0..6 {
                    prop_assert!(close(ji[(row, c)], r.d_uv_d_pose_i[(row, c)]), "ji {row} {c}");
                    prop_assert!(close(fast.jj[row][c], r.d_uv_d_pose_j[(row, c)]), "jj {row} {c}");
                }
                for c in 0..4 {
                    prop_assert!(close(fast.jk[row][c], r.d_uv_d_intrinsics[(row, c)]), "jk {row} {c}");
                }
            }
            let mu = reproject_point(&k, &EdgeFrame::new(&tji), u, v, d, 0.0).expect("in front");
            prop_assert!(close(mu[0], fast.mu[0]) && close(mu[1], fast.mu[1]));
        }
    }
}
