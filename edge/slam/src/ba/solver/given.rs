//! What the caller gives the adjuster on top of its own state: an ARK stability field
//! and per-cell weights on the residuals.

use super::BundleAdjuster;

impl BundleAdjuster {
    /// Uses `field` (per keyframe, per grid pixel, in `[0, 1]`) as the ARK stability
    /// instead of computing it from the embeddings; `None` returns to the embeddings.
    pub fn set_stability(&mut self, field: Option<Vec<Vec<f64>>>) {
        self.given_stability = field;
    }

    /// Multiplies every residual out of cell `u` of keyframe `k` by `weights[k][u]`
    /// (in `[0, 1]`; an empty entry: weight 1), on top of the robust kernel: how the
    /// tracker keeps what moves out. `None` removes them.
    pub fn set_cell_weights(&mut self, weights: Option<Vec<Vec<f32>>>) {
        self.cell_weights = weights;
    }

    /// The cell weights set, if any (to be refilled by the caller without allocating).
    pub fn take_cell_weights(&mut self) -> Option<Vec<Vec<f32>>> {
        self.cell_weights.take()
    }
}
