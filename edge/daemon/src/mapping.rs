//! Building the fused map from the tracker's retired keyframes, and writing it.

use anyhow::Result;
use rvipe_slam::map::{MapConfig, VoxelMap};
use rvipe_slam::tracker::{RetiredKeyframe, Tracker};
use std::path::{Path, PathBuf};

/// The median depth, metres, that [`MapConfig::default`]'s metric sizes (voxel side,
/// depth range) are meant for. A map without a given voxel side has the monocular
/// map's arbitrary scale: its sizes are the defaults times the first fused keyframe's
/// median depth over this (the voxel 2.5% of that median, the depth range 0.05–4×).
pub const TYPICAL_DEPTH_M: f64 = 2.0;

/// Voxel side, metres, when not given and a metric depth prior fixes the map's scale:
/// the ground truth's (`rvipe eval semantic`; why: docs/tracker-parameters.md).
pub const METRIC_VOXEL_M: f64 = 0.05;

/// Collects retired keyframes into a [`VoxelMap`] and writes it periodically.
#[derive(Debug)]
pub struct MapBuilder {
    map: Option<VoxelMap>,
    voxel: Option<f64>,
    label: String,
    out: PathBuf,
    /// Save after this many fused keyframes (0: only at the end).
    pub save_every: usize,
    /// The most voxels the map keeps (`MapConfig::max_voxels`; set before the first
    /// keyframe).
    pub max_voxels: usize,
    since_save: usize,
    /// Keyframes whose fusion failed (counted, logged, skipped).
    pub failures: usize,
    /// Periodic saves that failed (counted, logged, tried again).
    pub save_failures: usize,
    /// The keyframe count at the last save of the window's map.
    previewed_at: Option<usize>,
    /// The retired keyframes' dynamic-region masks.
    pub masks: crate::masks::DynamicMasks,
}

fn median_depth(kf: &RetiredKeyframe) -> Option<f64> {
    let mut z: Vec<f64> = kf
        .disparity
        .iter()
        .filter(|d| d.is_finite() && **d > 0.0)
        .map(|d| 1.0 / d)
        .collect();
    if z.is_empty() {
        return None;
    }
    z.sort_by(f64::total_cmp);
    Some(z[z.len() / 2])
}

impl MapBuilder {
    /// A builder writing into `out`; `voxel` fixes the voxel side (map units).
    pub fn new(out: &Path, voxel: Option<f64>, label: &str, save_every: usize) -> Self {
        Self {
            map: None,
            voxel,
            label: label.to_string(),
            out: out.to_path_buf(),
            save_every,
            max_voxels: MapConfig::default().max_voxels,
            since_save: 0,
            failures: 0,
            save_failures: 0,
            previewed_at: None,
            masks: crate::masks::DynamicMasks::default(),
        }
    }

    /// The map so far.
    pub fn map(&self) -> Option<&VoxelMap> {
        self.map.as_ref()
    }

    /// Fuses one keyframe with `intrinsics` at grid resolution and the tracker's PCA.
    pub fn fuse(
        &mut self,
        kf: &RetiredKeyframe,
        intrinsics: &rvipe_calib::Pinhole,
        pca: Option<&rvipe_slam::pca::Pca>,
    ) -> Result<()> {
        if self.map.is_none() {
            let metric = MapConfig::default();
            // The map's units per metre of the defaults' typical scene.
            let scale = match self.voxel {
                Some(_) => 1.0,
                None => median_depth(kf).unwrap_or(TYPICAL_DEPTH_M) / TYPICAL_DEPTH_M,
            };
            let voxel = self.voxel.unwrap_or(metric.voxel * scale);
            let dim = pca
                .map(|p| p.components())
                .or(kf.features.as_ref().map(|f| f.dim))
                .unwrap_or(0);
            let mut map = VoxelMap::new(
                MapConfig {
                    voxel,
                    min_depth: metric.min_depth * scale,
                    max_depth: metric.max_depth * scale,
                    max_voxels: self.max_voxels,
                    ..metric
                },
                dim,
            );
            map.set_pca(pca.cloned());
            map.set_features(&self.label);
            self.map = Some(map);
        }
        let Some(map) = self.map.as_mut() else {
            return Ok(());
        };
        if let Err(e) = map.fuse(kf, intrinsics) {
            self.failures += 1;
            tracing::warn!("map: keyframe skipped: {e}");
        }
        self.since_save += 1;
        if self.save_every > 0 && self.since_save >= self.save_every {
            // A periodic save that fails (a full disk) is counted and tried again at
            // the next; the map on disk stays the last complete one.
            if let Err(e) = self.save() {
                self.save_failures += 1;
                tracing::warn!(
                    "map: not saved ({e:#}); {} failed saves",
                    self.save_failures
                );
            }
        }
        Ok(())
    }

    /// Fuses everything the tracker retired since the last call. Until a keyframe has
    /// left the window, every `save_every` keyframes saves a map of the window's
    /// keyframes as they stand (not kept): a run stopped early still has a map.
    pub fn fuse_retired(&mut self, tracker: &mut Tracker) -> Result<()> {
        let k = tracker.grid_intrinsics();
        let retired = tracker.take_retired();
        for kf in &retired {
            self.masks.record(kf);
            self.fuse(kf, &k, tracker.pca())?;
        }
        let keyframes = tracker.keyframe_count();
        if self.map.is_none()
            && self.save_every > 0
            && tracker.initialised()
            && keyframes.is_multiple_of(self.save_every)
            && self.previewed_at != Some(keyframes)
        {
            self.previewed_at = Some(keyframes);
            let window = tracker.window_records();
            let mut preview = Self::new(&self.out, self.voxel, &self.label, 0);
            preview.max_voxels = self.max_voxels;
            for kf in &window {
                preview.fuse(kf, &k, tracker.pca())?;
            }
            if let Err(e) = preview.save() {
                self.save_failures += 1;
                tracing::warn!("map: window map not saved ({e:#})");
            }
        }
        Ok(())
    }

    /// Writes `map.bin` and `map.ply` (atomic renames).
    pub fn save(&mut self) -> Result<()> {
        self.since_save = 0;
        if let Some(map) = &self.map {
            crate::map_files::save_map(&self.out.join("map.bin"), map)?;
            crate::map_files::save_ply(&self.out.join("map.ply"), map, None)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rvipe_capture::FrameSource;
    use rvipe_slam::tracker::{KeyframeConfig, TrackerConfig};

    #[test]
    fn a_map_is_saved_before_any_keyframe_leaves_the_window() {
        let dir = std::env::temp_dir().join(format!("rvipe-window-map-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (w, h) = (160, 120);
        let config = rvipe_sim::SimConfig {
            width: w,
            height: h,
            ..rvipe_sim::SimConfig::new(rvipe_sim::SceneName::StaticXyz)
        };
        let tracker_config = TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 0.5,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::new(tracker_config, w, h);
        let mut source = rvipe_capture::SimSource::new(config).unwrap();
        let mut pixels = vec![0u8; 3 * w * h];
        let mut builder = MapBuilder::new(&dir, None, "test", 2);
        let mut saved_before_retiring = false;
        for _ in 0..400 {
            let meta = source.next_frame(&mut pixels).unwrap().unwrap();
            tracker
                .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
                .unwrap();
            builder.fuse_retired(&mut tracker).unwrap();
            if builder.map().is_some() {
                break;
            }
            if dir.join("map.bin").exists() {
                saved_before_retiring = true;
                let map = crate::map_files::load_map(&dir.join("map.bin")).unwrap();
                assert!(
                    !map.is_empty() && map.fused_keyframes() >= 2,
                    "{} voxels",
                    map.len()
                );
            }
        }
        assert!(
            saved_before_retiring,
            "no map saved while the window filled"
        );
        assert!(builder.map().is_some(), "a keyframe left the window");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
