//! The pure core of radio-vipe: geometry and estimation. No IO, no clocks, no threads of
//! its own: data in, estimates out. Trajectory evaluation is `rvipe-eval`.

pub mod ba;
pub mod descriptor;
pub mod flow;
pub mod kernel;
pub mod map;
pub mod pca;
pub mod pool;
pub mod query;
pub mod semantic;
pub mod tracker;

/// Geometry shared with the camera models: SE(3) and the pinhole camera.
pub mod geometry {
    pub use rvipe_calib::{Pinhole, Reprojection, Se3, reproject, skew, unproject_depth};
}
