//! The scale of an estimated monocular map against a labelled sequence's true depth:
//! what determines it for any motion, where the keyframe positions of a camera that
//! turns in place do not.

use anyhow::{Result, bail};
use rvipe_calib::{Pinhole, StampedPose};
use rvipe_slam::map::VoxelMap;
use std::path::Path;

/// Keyframes looked at, at most (spread over the trajectory).
const MAX_VIEWS: usize = 24;
/// Side of the z-buffer's cells, pixels: the nearest voxel per cell is the visible one.
const ZBUFFER_CELL_PX: usize = 8;
/// Depth ratios needed for a scale.
const MIN_RATIOS: usize = 100;

/// Half-width of the band around the median depth ratio that [`DepthScale::within_10pct`]
/// counts, a fraction.
const AGREEMENT_BAND: f64 = 0.1;

/// An estimated map's depths against the true ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthScale {
    /// `s` with true depth ≈ `s` · map depth (the median ratio).
    pub scale: f64,
    /// Share of the depth ratios within ±10 % of the median, 0–1: how much of the map
    /// lies at the right depth once scaled.
    pub within_10pct: f64,
    /// Depth ratios measured.
    pub ratios: usize,
}

/// The median, over the keyframes `est` (poses in the map's frame, stamps of `seq`'s
/// frames) and the map's visible voxels from each (the nearest per z-buffer cell,
/// transient ones left out), of the sequence's depth at the voxel's pixel over the
/// voxel's depth, and the ratios' spread about it. `intrinsics` are the run's, pixels
/// of `seq`'s frames.
pub fn depth_scale(
    seq: &Path,
    est: &[StampedPose],
    map: &VoxelMap,
    intrinsics: &Pinhole,
) -> Result<DepthScale> {
    let sequence = rvipe_formats::tum::TumSequence::open(seq)?;
    let frames = sequence.frames(0.02);
    let voxels: Vec<[f32; 3]> = map
        .voxels()
        .filter(|v| !v.is_transient())
        .map(|v| v.position)
        .collect();
    let stride = est.len().div_ceil(MAX_VIEWS).max(1);
    let mut ratios = Vec::new();
    for pose in est.iter().step_by(stride) {
        let Some(frame) = frames
            .iter()
            .filter(|f| (f.timestamp_s - pose.timestamp_s).abs() < 0.02)
            .min_by(|a, b| {
                let d =
                    |f: &&rvipe_formats::tum::TumFrame| (f.timestamp_s - pose.timestamp_s).abs();
                d(a).total_cmp(&d(b))
            })
        else {
            continue;
        };
        let Some(depth_path) = &frame.depth else {
            continue;
        };
        let depth = rvipe_formats::tum::read_depth(depth_path)?;
        let (w, h) = (depth.width, depth.height);
        let (cw, ch) = (w.div_ceil(ZBUFFER_CELL_PX), h.div_ceil(ZBUFFER_CELL_PX));
        // Per cell: (map depth, pixel index) of the nearest voxel.
        let mut nearest: Vec<Option<(f64, usize)>> = vec![None; cw * ch];
        let camera_from_world = pose.world_from_camera.inverse();
        for p in &voxels {
            let q = camera_from_world.transform_point(&nalgebra::Vector3::new(
                p[0] as f64,
                p[1] as f64,
                p[2] as f64,
            ));
            if !(q.z > 0.0 && q.z.is_finite()) {
                continue;
            }
            let u = intrinsics.fx * q.x / q.z + intrinsics.cx;
            let v = intrinsics.fy * q.y / q.z + intrinsics.cy;
            if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
                continue;
            }
            let (x, y) = (u as usize, v as usize);
            let cell = &mut nearest[(y / ZBUFFER_CELL_PX) * cw + x / ZBUFFER_CELL_PX];
            if cell.is_none_or(|(z, _)| q.z < z) {
                *cell = Some((q.z, y * w + x));
            }
        }
        for (z, pixel) in nearest.into_iter().flatten() {
            let truth = depth.data[pixel] as f64;
            if truth.is_finite() && truth > 0.0 {
                ratios.push(truth / z);
            }
        }
    }
    if ratios.len() < MIN_RATIOS {
        bail!(
            "{} depth ratios between the map and {}: too few for its scale",
            ratios.len(),
            seq.display()
        );
    }
    ratios.sort_by(f64::total_cmp);
    let scale = ratios[ratios.len() / 2];
    let near = ratios
        .iter()
        .filter(|&&r| (r / scale - 1.0).abs() <= AGREEMENT_BAND)
        .count();
    Ok(DepthScale {
        scale,
        within_10pct: near as f64 / ratios.len() as f64,
        ratios: ratios.len(),
    })
}

#[cfg(all(test, feature = "sim"))]
mod tests {
    use super::*;
    use rvipe_slam::map::MapConfig;
    use rvipe_slam::tracker::RetiredKeyframe;

    #[test]
    fn a_map_at_half_scale_measures_two() {
        let dir = std::env::temp_dir().join(format!("rvipe-map-scale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let config = rvipe_sim::SimConfig {
            width: 160,
            height: 120,
            frames: 40,
            ..rvipe_sim::SimConfig::new(rvipe_sim::SceneName::WalkingRpy)
        };
        let mut sim = rvipe_sim::Simulator::new(config).expect("simulator");
        rvipe_sim::write_sequence(&dir, &mut sim, 40, |_| {}).expect("sequence");
        let frames = rvipe_formats::tum::TumSequence::open(&dir)
            .expect("sequence")
            .frames(0.02);
        // The map and its keyframes in half metres: every depth and position halved.
        let half = |p: rvipe_calib::Se3| rvipe_calib::Se3::new(p.rotation, p.translation * 0.5);
        let (w, h) = (config.width, config.height);
        let (gw, gh) = (w / 8, h / 8);
        let mut map = VoxelMap::new(
            MapConfig {
                voxel: 0.025,
                ..MapConfig::default()
            },
            0,
        );
        let mut image = rvipe_sim::Image::new(w, h);
        let mut est = Vec::new();
        for index in (0..40).step_by(8) {
            sim.render(index, &mut image);
            let world_from_camera = half(sim.world_from_camera(index));
            let disparity = (0..gw * gh)
                .map(|c| 2.0 / image.depth_m[(c / gw * 8 + 4) * w + c % gw * 8 + 4] as f64)
                .collect();
            let keyframe = RetiredKeyframe {
                timestamp_s: frames[index].timestamp_s,
                world_from_camera,
                grid_width: gw,
                disparity,
                colour: vec![[128; 3]; gw * gh],
                features: None,
                stability: vec![1.0; gw * gh],
                dynamic: None,
            };
            map.fuse(&keyframe, &sim.intrinsics().scaled(1.0 / 8.0))
                .expect("fused");
            est.push(StampedPose {
                timestamp_s: frames[index].timestamp_s,
                world_from_camera,
            });
        }
        let s = depth_scale(&dir, &est, &map, &sim.intrinsics()).expect("a scale");
        assert!((s.scale - 2.0).abs() < 0.1, "scale {s:?}");
        // True depths at the cells' centres: most voxels at the right depth (those
        // straddling a depth edge project onto the other side of it).
        assert!(s.within_10pct > 0.8, "{s:?}");
        // Too little seen for a scale: an error, not a number.
        let empty = VoxelMap::new(MapConfig::default(), 0);
        assert!(depth_scale(&dir, &est, &empty, &sim.intrinsics()).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
