//! `rvipe-bench models`: PCA fit time on SIMULATED embeddings of 12 keyframes
//! (per-model latencies join when the ONNX adapters land).

use anyhow::{Result, anyhow};
use rvipe_sim::oracle::{SimulatedEmbeddings, grid_size};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::pca::Pca;
use std::time::Instant;

/// Fits `components` (capped at C) on 12 keyframes × 4800 cells for every C.
pub fn run(dims: &[usize], components: usize, max_samples: usize) -> Result<serde_json::Value> {
    let mut sim = Simulator::new(SimConfig::new(SceneName::WalkingXyz))?;
    let mut images = Vec::new();
    for k in 0..12 {
        let mut img = Image::new(640, 480);
        sim.render(k * 10, &mut img);
        images.push(img);
    }
    let (gw, gh) = grid_size(640, 480);
    let cells = gw * gh;
    let mut rows = Vec::new();
    for &c in dims {
        let mut oracle = SimulatedEmbeddings::random(c, 7);
        let mut samples = vec![0f32; images.len() * cells * c];
        let mut chw = vec![0f32; c * cells];
        for (f, img) in images.iter().enumerate() {
            oracle.embed(img, f as u64, &mut chw)?;
            for u in 0..cells {
                for k in 0..c {
                    samples[(f * cells + u) * c + k] = chw[k * cells + u];
                }
            }
        }
        let d = components.min(c);
        let t = Instant::now();
        let pca = Pca::fit(&samples, c, d, max_samples).map_err(|e| anyhow!("{e}"))?;
        let fit_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut z = vec![0f32; cells * d];
        let t = Instant::now();
        pca.compress_all(&samples[..cells * c], &mut z)
            .map_err(|e| anyhow!("{e}"))?;
        let compress_ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "pca C={c} D={d}: fit {fit_ms:.0} ms on {} of {} samples (one thread), explained {:.4}; compress one keyframe {compress_ms:.1} ms",
            pca.samples_used,
            samples.len() / c,
            pca.explained()
        );
        rows.push(serde_json::json!({
            "input_dim": c, "components": d, "samples": samples.len() / c, "samples_used": pca.samples_used,
            "fit_ms": fit_ms, "explained": pca.explained(), "compress_keyframe_ms": compress_ms,
        }));
    }
    Ok(serde_json::json!({"bench": "models", "embeddings": "SIMULATED", "pca": rows, "models": []}))
}
