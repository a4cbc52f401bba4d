//! The ground-truth-pose map of a simulated scene (the paper's "RADIO-ViPE_GT" column):
//! keyframes every `stride` frames with the simulator's true poses and depth, the same
//! SIMULATED oracle features and PCA as the estimated run, fused with stability 1 (no
//! transient rejection). Written like a run's output (map.bin, trajectory.txt).

use crate::features::FeatureSource;
use crate::mapping::MapBuilder;
use anyhow::{Result, bail};
use rvipe_models::TextEncoder;
use rvipe_sim::{Image, SimConfig, Simulator};
use rvipe_slam::ba::Embeddings;
use rvipe_slam::pca::Pca;
use rvipe_slam::tracker::{RetiredKeyframe, cell_colours};
use std::path::Path;

/// Keyframes whose raw features the PCA is fitted on (as the tracker's warm-up).
const PCA_KEYFRAMES: usize = 6;

/// Builds and writes the ground-truth-pose map of `frames` frames of `config`.
pub fn gt_map(
    config: SimConfig,
    frames: usize,
    stride: usize,
    text: &mut TextEncoder,
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let (w, h) = (config.width, config.height);
    let (gw, gh) = (w / 8, h / 8);
    let mut sim = Simulator::new(config)?;
    let mut features = FeatureSource::oracle(config, text)?;
    let label = format!("{} (ground-truth poses and depth)", features.label());
    let mut image = Image::new(w, h);
    let grid_k = sim.intrinsics().scaled(1.0 / 8.0);
    let mut keyframes = Vec::new();
    for index in (0..frames).step_by(stride.max(1)) {
        sim.render(index, &mut image);
        let disparity: Vec<f64> = (0..gw * gh)
            .map(|c| {
                let (x0, y0) = (c % gw * 8, c / gw * 8);
                let z: f64 = [(3, 3), (4, 3), (3, 4), (4, 4)]
                    .iter()
                    .map(|(dx, dy)| image.depth_m[(y0 + dy) * w + x0 + dx] as f64 / 4.0)
                    .sum();
                if z > 0.0 && z.is_finite() {
                    1.0 / z
                } else {
                    0.0
                }
            })
            .collect();
        let colour = cell_colours(&image.rgb, w, h);
        let mut raw = Vec::new();
        let dim = features
            .compute(&image.rgb, w, h, index, &mut raw)
            .map_err(anyhow::Error::msg)?;
        keyframes.push((
            RetiredKeyframe {
                timestamp_s: sim.timestamp_us(index) as f64 * 1e-6,
                world_from_camera: sim.world_from_camera(index),
                grid_width: gw,
                disparity,
                colour,
                features: None,
                stability: vec![1.0; gw * gh],
                dynamic: None,
            },
            raw,
            dim,
        ));
    }
    if keyframes.is_empty() {
        bail!("no frames");
    }
    let dim = keyframes[0].2;
    let samples: Vec<f32> = keyframes
        .iter()
        .take(PCA_KEYFRAMES)
        .flat_map(|k| k.1.iter().copied())
        .collect();
    let pca = Pca::fit(&samples, dim, dim.min(256), 16384)?;
    let mut builder = MapBuilder::new(out, Some(0.05), &label, 0);
    let mut trajectory = Vec::new();
    for (mut kf, raw, _) in keyframes {
        let mut data = vec![0.0; gw * gh * pca.components()];
        pca.compress_all(&raw, &mut data)?;
        kf.features = Some(Embeddings {
            dim: pca.components(),
            data,
        });
        trajectory.push(rvipe_calib::StampedPose {
            timestamp_s: kf.timestamp_s,
            world_from_camera: kf.world_from_camera,
        });
        builder.fuse(&kf, &grid_k, Some(&pca))?;
    }
    builder.save()?;
    rvipe_formats::tum::write_trajectory(&out.join("trajectory.txt"), &trajectory)?;
    Ok(())
}
