//! Free-space carving: a voxel lying clearly in front of the surface a keyframe sees
//! where the voxel projects gets a miss (the keyframe saw through it).

use super::{MapConfig, VoxelMap};
use crate::tracker::RetiredKeyframe;
use nalgebra::Vector3;
use rvipe_calib::{Pinhole, Se3};

/// What carving needs of a fused keyframe: its pose and the depth of every cell it can
/// vouch for (0 where the depth is unknown or unstable: nothing is carved there).
#[derive(Debug, Clone)]
pub(super) struct CarveView {
    camera_from_world: Se3,
    width: usize,
    depth: Vec<f32>,
}

impl CarveView {
    pub(super) fn new(kf: &RetiredKeyframe, min_stability: f64) -> Self {
        let depth = kf
            .disparity
            .iter()
            .zip(&kf.stability)
            .map(|(&d, &s)| {
                if d.is_finite() && d > 0.0 && s >= min_stability {
                    (1.0 / d) as f32
                } else {
                    0.0
                }
            })
            .collect();
        Self {
            camera_from_world: kf.world_from_camera.inverse(),
            width: kf.grid_width,
            depth,
        }
    }

    pub(super) fn memory_bytes(&self) -> usize {
        self.depth.capacity() * std::mem::size_of::<f32>()
    }

    /// Whether world point `p` lies clearly in front of what this view sees around its
    /// projection (`k` at the grid's resolution).
    pub(super) fn sees_through(&self, p: Vector3<f64>, k: &Pinhole, config: &MapConfig) -> bool {
        let height = self.depth.len() / self.width.max(1);
        let q = self.camera_from_world.transform_point(&p);
        if q.z < config.min_depth {
            return false;
        }
        let (xi, yi) = (
            (k.fx * q.x / q.z + k.cx).round(),
            (k.fy * q.y / q.z + k.cy).round(),
        );
        if !(xi >= 0.0 && yi >= 0.0 && xi < self.width as f64 && yi < height as f64) {
            return false;
        }
        // The nearest surface seen in the 3×3 cells around the projection: a voxel at
        // an object's edge must not be carved by the background beside it.
        let (xc, yc) = (xi as usize, yi as usize);
        let mut nearest = f64::INFINITY;
        for yy in yc.saturating_sub(1)..(yc + 2).min(height) {
            for xx in xc.saturating_sub(1)..(xc + 2).min(self.width) {
                nearest = nearest.min(self.depth[yy * self.width + xx] as f64);
            }
        }
        q.z < nearest * (1.0 - config.carve_margin) - config.voxel
    }
}

impl VoxelMap {
    /// Voxel `v`'s mean position.
    pub(super) fn mean_position(&self, v: usize) -> Vector3<f64> {
        let n = self.points[v].max(1) as f64;
        let s = self.position_sum[v];
        Vector3::new(s[0] as f64 / n, s[1] as f64 / n, s[2] as f64 / n)
    }
}
