//! Camera geometry for radio-vipe: rigid transforms SE(3), the pinhole camera with
//! inverse-depth points, and the analytic Jacobians of the reprojection used by dense
//! bundle adjustment, and the focal length a man-made scene's straight lines give
//! (line segments, Manhattan frames). Pure: no IO, no clocks.
//!
//! ```
//! use nalgebra::{Vector2, Vector6};
//! use rvipe_calib::{reproject, Pinhole, Se3};
//!
//! let camera = Pinhole::new(500.0, 500.0, 320.0, 240.0);
//! // Camera j sits 10 cm to the right of camera i.
//! let j_from_i = Se3::exp(&Vector6::new(-0.1, 0.0, 0.0, 0.0, 0.0, 0.0));
//! let r = reproject(&camera, &j_from_i, &Vector2::new(320.0, 240.0), 0.5).unwrap();
//! // A point 2 m away moves 500 · 0.1 / 2 = 25 px to the left.
//! assert!((r.uv_in_j.x - 295.0).abs() < 1e-9);
//! ```

pub mod line_focal;
pub mod lines;
pub mod manhattan;
pub mod pinhole;
pub mod se3;

pub use line_focal::{LineFocal, LineFocalConfig, LinesUnobserved, focal_from_lines};
pub use lines::{Gradients, Segment, SegmentConfig, SegmentDetector};
pub use pinhole::{Pinhole, Reprojection, reproject, unproject_depth};
pub use se3::{Se3, StampedPose, skew};
