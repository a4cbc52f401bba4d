//! A keyframe that left the window, with what a map needs.

use crate::ba::Embeddings;
use rvipe_calib::Se3;

/// A keyframe that left the window, with what a map needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RetiredKeyframe {
    /// Timestamp, seconds.
    pub timestamp_s: f64,
    /// Final pose estimate.
    pub world_from_camera: Se3,
    /// Cells per grid row.
    pub grid_width: usize,
    /// Disparity per grid cell (1/m in the map's units), row-major: the BA's, or the
    /// depth prior's where `priors.map_prior` takes it.
    pub disparity: Vec<f64>,
    /// Mean RGB of each grid cell.
    pub colour: Vec<[u8; 3]>,
    /// Features per cell: PCA-compressed once the PCA exists (see [`Tracker::pca`](crate::tracker::Tracker::pca)).
    pub features: Option<Embeddings>,
    /// Stability `S(u)` per cell (paper Eq. 8); 0.5 where unknown; NaN where no edge
    /// of the keyframe weighed the cell when it left the window and no depth prior
    /// gave it a disparity (its disparity is the one it started from, not estimated).
    pub stability: Vec<f64>,
    /// Evidence per cell in `[0, 1]` that it moved against the camera
    /// (`ba.dynamic_cells`; `None` when off).
    pub dynamic: Option<Vec<f32>>,
}
