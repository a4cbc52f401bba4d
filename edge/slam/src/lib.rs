//! The pure core of radio-vipe: geometry, estimation and evaluation. No IO, no clocks, no
//! threads of its own: data in, estimates out.
//!
//! ```
//! use rvipe_calib::Se3;
//! use rvipe_slam::eval::{evaluate, Alignment, StampedPose};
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

pub mod ba;
pub mod descriptor;
pub mod eval;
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
