//! The fused semantic map: a sparse voxel grid that keyframes leaving the BA window are
//! fused into (paper Sec. III-A item 8). Each voxel keeps the running sums of its
//! points' positions, colours, stabilities and (PCA-compressed) features, and how many
//! points and keyframes saw it. Points of low stability (ARK `S < θ_m`: people, moved
//! objects) are not fused. Each new keyframe also carves: a voxel that lies clearly in
//! front of what the keyframe sees along its ray (free space) gets a miss, and so do the
//! voxels it creates that lie in front of what the latest earlier keyframes saw (a
//! person fused now was seen through before, while standing elsewhere); voxels seen
//! through at least as often as seen are transient (a person who walked on, a chair
//! that was moved) and are left out of queries and metrics.
//!
//! Encodings: [`VoxelMap::encode`] gives the bytes of `map.bin` (little-endian: the
//! voxels and the PCA needed to decode their features, with a checksum),
//! [`VoxelMap::decode`] reads them back, and [`VoxelMap::ply`] gives an ASCII PLY (xyz,
//! rgb, optionally a per-voxel score). The core opens no file.

use crate::pca::Pca;
use crate::tracker::RetiredKeyframe;
use rvipe_calib::Pinhole;
use std::collections::HashMap;

mod carve;
mod codec;
mod prune;
use carve::CarveView;
pub use prune::Dropped;

/// Parameters of the fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapConfig {
    /// Voxel side, in the map's units (metres for metric poses).
    pub voxel: f64,
    /// Points with stability below this (ARK's θ_m) are not fused.
    pub min_stability: f64,
    /// Points farther than this (map units) are not fused.
    pub max_depth: f64,
    /// Points nearer than this are not fused.
    pub min_depth: f64,
    /// A voxel is carved by a keyframe when it lies nearer than `(1 − carve_margin)` of
    /// the depth the keyframe sees along its ray, minus one voxel; 0–1 (why 0.05:
    /// docs/design-notes.md).
    pub carve_margin: f64,
    /// How many of the latest fused keyframes a newly created voxel is also carved
    /// against (a person fused now was seen through by the keyframes before it, while
    /// they stood elsewhere). Fusion-time only: not kept in the saved map.
    pub carve_history: usize,
    /// A voxel whose misses outnumber its observing keyframes by this many is dropped
    /// from the map (0: never): the free space where a person stood or a chair was.
    /// Transient voxels short of this stay (left out of queries and metrics).
    /// Fusion-time only.
    pub drop_misses: u32,
    /// The most voxels the map keeps (0: no bound). Past it, the voxels with the least
    /// support are dropped down to 90% of it: first those no keyframe fused into during
    /// the last `carve_history` fusions, fewest observing keyframes first, then fewest
    /// points, the longest unseen first. Fusion-time only.
    pub max_voxels: usize,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            voxel: 0.05,
            min_stability: 0.35,
            max_depth: 8.0,
            min_depth: 0.1,
            carve_margin: 0.05,
            carve_history: 32,
            drop_misses: 2,
            max_voxels: 500_000,
        }
    }
}

/// Errors of map input.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// A keyframe whose buffers do not fit the grid or the map's feature dimension.
    #[error("keyframe at {timestamp_s:.6} s: {detail}")]
    Keyframe {
        /// The keyframe's timestamp.
        timestamp_s: f64,
        /// What does not fit.
        detail: String,
    },
}

/// One voxel as read out (means of what was fused into it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voxel {
    /// Integer voxel coordinates.
    pub key: [i32; 3],
    /// Mean position of its points.
    pub position: [f32; 3],
    /// Mean colour.
    pub colour: [u8; 3],
    /// Points fused.
    pub points: u32,
    /// Distinct keyframes that contributed.
    pub keyframes: u32,
    /// Mean stability of its points.
    pub stability: f32,
    /// Keyframes that saw through it (free space where it is).
    pub misses: u32,
}

impl Voxel {
    /// Seen through at least as often as seen: a transient (why not `misses >
    /// keyframes`: docs/design-notes.md).
    pub fn is_transient(&self) -> bool {
        self.misses > 0 && self.misses >= self.keyframes
    }
}

/// The voxel map. Storage is structure-of-arrays, indexed by voxel number.
#[derive(Debug, Clone, Default)]
pub struct VoxelMap {
    config: MapConfig,
    dim: usize,
    index: HashMap<[i32; 3], u32>,
    keys: Vec<[i32; 3]>,
    position_sum: Vec<[f32; 3]>,
    colour_sum: Vec<[u32; 3]>,
    points: Vec<u32>,
    keyframes: Vec<u32>,
    last_keyframe: Vec<u32>,
    misses: Vec<u32>,
    stability_sum: Vec<f32>,
    feature_sum: Vec<f32>,
    pca: Option<Pca>,
    features: String,
    fused_keyframes: u32,
    skipped_unstable: u64,
    dropped: Dropped,
    /// The latest fused keyframes' depth, for carving voxels created after them.
    history: std::collections::VecDeque<CarveView>,
}

impl VoxelMap {
    /// An empty map whose voxels carry `dim` feature values (0: none).
    pub fn new(config: MapConfig, dim: usize) -> Self {
        Self {
            config,
            dim,
            ..Self::default()
        }
    }

    /// The fusion parameters.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Feature values per voxel.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Voxels in the map.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether the map has no voxels.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Keyframes fused so far.
    pub fn fused_keyframes(&self) -> u32 {
        self.fused_keyframes
    }

    /// Points not fused because of low stability.
    pub fn skipped_unstable(&self) -> u64 {
        self.skipped_unstable
    }

    /// Voxels dropped so far (carved away, over the voxel budget).
    pub fn dropped(&self) -> Dropped {
        self.dropped
    }

    /// The PCA that decodes the voxel features, when they are compressed.
    pub fn pca(&self) -> Option<&Pca> {
        self.pca.as_ref()
    }

    /// What the voxel features are (e.g. "SIMULATED MiniLM class embeddings",
    /// "built-in descriptor": not language-aligned, "model: radio.onnx").
    pub fn features(&self) -> &str {
        &self.features
    }

    /// Names what the voxel features are (kept in the saved map).
    pub fn set_features(&mut self, what: &str) {
        self.features = what.to_string();
    }

    /// Sets the PCA the features are compressed with (kept in the saved map).
    pub fn set_pca(&mut self, pca: Option<Pca>) {
        self.pca = pca;
    }

    /// Heap bytes held by the map (capacity, not length).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        self.index.capacity() * (size_of::<[i32; 3]>() + size_of::<u32>() + 8)
            + self.keys.capacity() * size_of::<[i32; 3]>()
            + self.position_sum.capacity() * size_of::<[f32; 3]>()
            + self.colour_sum.capacity() * size_of::<[u32; 3]>()
            + (self.points.capacity()
                + self.keyframes.capacity()
                + self.last_keyframe.capacity()
                + self.misses.capacity())
                * size_of::<u32>()
            + self.stability_sum.capacity() * size_of::<f32>()
            + self
                .history
                .iter()
                .map(CarveView::memory_bytes)
                .sum::<usize>()
            + self.feature_sum.capacity() * size_of::<f32>()
            + self.pca.as_ref().map_or(0, |p| {
                (p.mean.len() + p.basis.len()) * 4 + p.variance.len() * 8
            })
    }

    /// Fuses a keyframe: every grid cell with a depth in range and enough stability
    /// becomes a point `world_from_camera · depth · K⁻¹ (x, y, 1)`, with `intrinsics`
    /// at the grid's resolution (cell `(x, y)` at pixel `(x, y)`). Returns the points
    /// fused.
    pub fn fuse(&mut self, kf: &RetiredKeyframe, intrinsics: &Pinhole) -> Result<usize, MapError> {
        let n = kf.disparity.len();
        let bad = |detail: String| MapError::Keyframe {
            timestamp_s: kf.timestamp_s,
            detail,
        };
        if kf.colour.len() != n || kf.stability.len() != n {
            return Err(bad(format!(
                "{n} disparities, {} colours, {} stabilities",
                kf.colour.len(),
                kf.stability.len()
            )));
        }
        let features = match (&kf.features, self.dim) {
            (_, 0) => None,
            (Some(f), d) if f.dim == d && f.data.len() == n * d => Some(f),
            (Some(f), d) => {
                return Err(bad(format!(
                    "features of {} values ({}-d), the map keeps {d}-d",
                    f.data.len(),
                    f.dim
                )));
            }
            (None, _) => None,
        };
        let width = kf.grid_width;
        if width == 0 || !n.is_multiple_of(width) {
            return Err(bad(format!("{n} cells do not make rows of {width}")));
        }
        let frame = self.fused_keyframes + 1;
        let view = CarveView::new(kf, self.config.min_stability);
        let existing = self.keys.len();
        for v in 0..existing {
            if view.sees_through(self.mean_position(v), intrinsics, &self.config) {
                self.misses[v] += 1;
            }
        }
        let mut fused = 0;
        for u in 0..n {
            let d = kf.disparity[u];
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            let z = 1.0 / d;
            if !(self.config.min_depth..=self.config.max_depth).contains(&z) {
                continue;
            }
            let s = kf.stability[u];
            if s.is_nan() || s < self.config.min_stability {
                self.skipped_unstable += 1;
                continue;
            }
            let (x, y) = ((u % width) as f64, (u / width) as f64);
            let p_cam = nalgebra::Vector3::new(
                (x - intrinsics.cx) / intrinsics.fx * z,
                (y - intrinsics.cy) / intrinsics.fy * z,
                z,
            );
            let p = kf.world_from_camera.transform_point(&p_cam);
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                continue;
            }
            let key = [
                (p.x / self.config.voxel).floor() as i32,
                (p.y / self.config.voxel).floor() as i32,
                (p.z / self.config.voxel).floor() as i32,
            ];
            let v = self.voxel_index(key);
            let sum = &mut self.position_sum[v];
            sum[0] += p.x as f32;
            sum[1] += p.y as f32;
            sum[2] += p.z as f32;
            let c = &mut self.colour_sum[v];
            c.iter_mut()
                .zip(kf.colour[u])
                .for_each(|(a, b)| *a += b as u32);
            self.points[v] += 1;
            self.stability_sum[v] += s as f32;
            if self.last_keyframe[v] != frame {
                self.last_keyframe[v] = frame;
                self.keyframes[v] += 1;
            }
            if let Some(f) = features {
                let src = &f.data[u * f.dim..][..self.dim];
                let dst = &mut self.feature_sum[v * self.dim..][..self.dim];
                dst.iter_mut().zip(src).for_each(|(a, b)| *a += b);
            }
            fused += 1;
        }
        // The voxels this keyframe created were never tested against the keyframes
        // before it.
        for v in existing..self.keys.len() {
            let p = self.mean_position(v);
            let seen_through = self
                .history
                .iter()
                .filter(|earlier| earlier.sees_through(p, intrinsics, &self.config))
                .count();
            self.misses[v] += seen_through as u32;
        }
        if self.config.carve_history > 0 {
            if self.history.len() >= self.config.carve_history {
                self.history.pop_front();
            }
            self.history.push_back(view);
        }
        self.fused_keyframes = frame;
        self.prune();
        Ok(fused)
    }

    fn voxel_index(&mut self, key: [i32; 3]) -> usize {
        if let Some(&v) = self.index.get(&key) {
            return v as usize;
        }
        let v = self.keys.len();
        self.index.insert(key, v as u32);
        self.keys.push(key);
        self.position_sum.push([0.0; 3]);
        self.colour_sum.push([0; 3]);
        self.points.push(0);
        self.keyframes.push(0);
        self.last_keyframe.push(0);
        self.misses.push(0);
        self.stability_sum.push(0.0);
        self.feature_sum
            .resize(self.feature_sum.len() + self.dim, 0.0);
        v
    }

    /// Voxel `v` (0-based, `< len()`).
    pub fn voxel(&self, v: usize) -> Voxel {
        let n = self.points[v].max(1) as f32;
        let p = self.position_sum[v];
        let c = self.colour_sum[v];
        Voxel {
            key: self.keys[v],
            position: [p[0] / n, p[1] / n, p[2] / n],
            colour: c.map(|x| (x as f32 / n).round().min(255.0) as u8),
            points: self.points[v],
            keyframes: self.keyframes[v],
            stability: self.stability_sum[v] / n,
            misses: self.misses[v],
        }
    }

    /// Every voxel.
    pub fn voxels(&self) -> impl Iterator<Item = Voxel> + '_ {
        (0..self.len()).map(|v| self.voxel(v))
    }

    /// The voxel at integer coordinates `key`, if any.
    pub fn find(&self, key: [i32; 3]) -> Option<usize> {
        self.index.get(&key).map(|&v| v as usize)
    }

    /// Voxel `v`'s mean feature (compressed when the map has a PCA) into `out` (`dim`).
    pub fn feature(&self, v: usize, out: &mut [f32]) {
        let n = self.points[v].max(1) as f32;
        for (o, s) in out
            .iter_mut()
            .zip(&self.feature_sum[v * self.dim..][..self.dim])
        {
            *o = s / n;
        }
    }
}

#[cfg(test)]
mod tests;
