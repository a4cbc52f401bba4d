//! `rvipe-bench semantic | query | map-memory`: the semantic map's accuracy (GT poses vs
//! estimated poses, SIMULATED oracle embeddings), the query latency on a 100k-voxel map,
//! and the map's memory over a long run.

use anyhow::{Context, Result};
use rvipe_daemon::depth_prior::DepthChoice;
use rvipe_daemon::pipeline::{RunOptions, run};
use rvipe_daemon::semantic_eval::{EvalParams, evaluate_run};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::ba::Embeddings;
use rvipe_slam::map::{MapConfig, VoxelMap};
use rvipe_slam::pca::Pca;
use rvipe_slam::query::{LanguageField, QueryConfig, Scoring, clusters, score};
use rvipe_slam::tracker::RetiredKeyframe;
use std::time::Instant;

/// GT-pose and estimated-pose maps of every scene, scored by the RayFronts protocol;
/// the estimated runs once for each of `depths` (no prior: what a user without a depth
/// model has; the SIMULATED oracle's metric depth), side by side. `keyframes.flow` is the
/// tracker's keyframe threshold at 640 pixels of width, `tracker` the runs' other
/// parameters.
pub fn semantic(
    scenes: &[String],
    frames: usize,
    (width, height): (usize, usize),
    min_keyframes: u32,
    keyframe_flow: f32,
    depths: &[DepthChoice],
    tracker: rvipe_slam::tracker::TrackerConfig,
) -> Result<serde_json::Value> {
    let root = std::env::temp_dir().join(format!("rvipe-bench-semantic-{}", std::process::id()));
    let mut text =
        rvipe_models::TextEncoder::minilm().context("MiniLM: bash scripts/setup.sh --deps")?;
    let mut rows = Vec::new();
    println!(
        "scene                depth prior   mIoU GT   mIoU est  ratio  (w/o bg: GT / est)   person share GT / est   ATE est"
    );
    for name in scenes {
        let scene: SceneName = name.parse()?;
        let config = SimConfig {
            width,
            height,
            frames,
            ..SimConfig::new(scene)
        };
        let seq = root.join(name).join("seq");
        std::fs::create_dir_all(&seq)?;
        let mut sim = Simulator::new(config)?;
        rvipe_sim::write_sequence(&seq, &mut sim, frames, |_| {})?;
        let gt = root.join(name).join("gt");
        rvipe_daemon::gt_map::gt_map(config, frames, 10, &mut text, &gt)?;
        let m = |v: &serde_json::Value, k: &str| v[k]["miou"].as_f64().unwrap_or(0.0);
        let mut estimated = serde_json::Map::new();
        let mut g_row = serde_json::Value::Null;
        for &depth in depths {
            let label = depth_label(depth);
            let params = EvalParams {
                min_keyframes,
                // The oracle's metric depth holds the estimated map at metric scale.
                metric: depth == DepthChoice::Oracle,
                ..EvalParams::default()
            };
            let g = evaluate_run(&seq, &gt, None, &params)?;
            let est = root.join(name).join(format!("est-{label}"));
            let mut opts = RunOptions::new(&format!("sim:{name}:{width}x{height}"), &est);
            opts.frames = Some(frames);
            opts.existing = rvipe_daemon::out_dir::Existing::Replace;
            opts.depth = depth;
            opts.tracker = tracker;
            crate::accuracy::scale_to_width(&mut opts, keyframe_flow, width);
            run(&opts)?;
            let e = match evaluate_run(&seq, &est, None, &params) {
                Ok(e) => e,
                Err(err) => {
                    // A still camera gives one keyframe: no map scale, no alignment.
                    println!(
                        "{name:<20} {label:<12} {:>8.3}       n/a   ({err:#})",
                        m(&g, "with_background")
                    );
                    estimated.insert(
                        label.into(),
                        serde_json::json!({"error": format!("{err:#}")}),
                    );
                    g_row = g;
                    continue;
                }
            };
            let ratio = m(&e, "with_background") / m(&g, "with_background").max(1e-9);
            let person = e["predicted_share"]["person"].as_f64().unwrap_or(0.0);
            let person_gt = g["predicted_share"]["person"].as_f64().unwrap_or(0.0);
            println!(
                "{name:<20} {label:<12} {:>8.3} {:>9.3} {ratio:>6.2}   ({:.3} / {:.3})     {:>5.2}% / {:>5.2}%     {:.3} m",
                m(&g, "with_background"),
                m(&e, "with_background"),
                m(&g, "without_background"),
                m(&e, "without_background"),
                100.0 * person_gt,
                100.0 * person,
                e["alignment"]["trajectory_ate_rmse_m"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
            );
            estimated.insert(
                label.into(),
                serde_json::json!({"map": e, "ratio_miou": ratio, "gt_poses": g}),
            );
            g_row = g;
        }
        rows.push(serde_json::json!({"scene": name, "gt_poses": g_row, "estimated": estimated}));
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(serde_json::json!({
        "bench": "semantic", "embeddings": "SIMULATED oracle (MiniLM class-name vectors)",
        "frames": frames, "size": [width, height], "min_keyframes": min_keyframes,
        "depth_priors": depths.iter().map(|&d| depth_label(d)).collect::<Vec<_>>(),
        "targets": {"ratio_miou_none": 0.85, "ratio_miou_oracle": 0.92, "person_share": 0.01},
        "scenes": rows,
    }))
}

/// The name a depth prior goes by in the bench's table and JSON.
fn depth_label(depth: DepthChoice) -> &'static str {
    match depth {
        DepthChoice::None => "none",
        DepthChoice::Oracle => "oracle",
        DepthChoice::Model => "model",
    }
}

/// A synthetic map of about `voxels` voxels with `components`-d features of a
/// `dim`-d PCA, and the query latency (field build once; scoring + clustering per query).
pub fn query(
    voxels: usize,
    dim: usize,
    components: usize,
    runs: usize,
) -> Result<serde_json::Value> {
    let mut rng = rvipe_sim::rng::Rng::new(3);
    let samples: Vec<f32> = (0..4096 * dim).map(|_| rng.gaussian() as f32).collect();
    let pca = Pca::fit(&samples, dim, components, 4096)?;
    let (gw, gh) = (80, 60);
    let mut map = VoxelMap::new(MapConfig::default(), components);
    map.set_pca(Some(pca));
    let k = rvipe_calib::Pinhole::new(40.0, 40.0, 39.5, 29.5);
    let mut shift = 0;
    while map.len() < voxels {
        // A fronto-parallel patch of 80×60 voxels, 5 cm apart, one slab further back
        // each time.
        let pose = rvipe_calib::Se3::new(
            nalgebra::UnitQuaternion::identity(),
            nalgebra::Vector3::new(0.0, 0.0, 0.05 * shift as f64),
        );
        let data: Vec<f32> = (0..gw * gh * components)
            .map(|_| rng.gaussian() as f32)
            .collect();
        map.fuse(
            &RetiredKeyframe {
                timestamp_s: shift as f64,
                world_from_camera: pose,
                grid_width: gw,
                disparity: vec![0.5; gw * gh],
                colour: vec![[128; 3]; gw * gh],
                features: Some(Embeddings {
                    dim: components,
                    data,
                }),
                stability: vec![1.0; gw * gh],
                dynamic: None,
            },
            &k,
        )?;
        shift += 1;
    }
    let t = Instant::now();
    let mut field = LanguageField::build(&map, None).map_err(anyhow::Error::msg)?;
    let d = field.dim;
    let mut q = vec![0.0; d];
    field.vector(0, &mut q);
    let mut negatives = vec![0.0; 4 * d];
    for (k, row) in negatives.chunks_mut(d).enumerate() {
        field.vector(k + 1, row);
    }
    field
        .set_negatives(&negatives)
        .map_err(anyhow::Error::msg)?;
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut scores = vec![0.0; field.len()];
    let config = QueryConfig::default();
    let (mut ms, mut score_ms) = (Vec::new(), Vec::new());
    for _ in 0..runs.max(1) + 2 {
        let t = Instant::now();
        let scoring = Scoring::Relevancy {
            temperature: config.temperature,
        };
        score(&field, &q, scoring, &mut scores).map_err(anyhow::Error::msg)?;
        score_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let hits = clusters(&map, &scores, &config);
        std::hint::black_box(hits);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut timed = ms.split_off(2);
    timed.sort_by(f64::total_cmp);
    let p50 = timed[timed.len() / 2];
    let mut score_timed = score_ms.split_off(2);
    score_timed.sort_by(f64::total_cmp);
    let score_p50 = score_timed[score_timed.len() / 2];
    println!(
        "map of {} voxels, {components}-d features of a {dim}-d PCA: field build + negatives {build_ms:.0} ms (once per map), query p50 {p50:.1} ms (scoring vs 4 negatives {score_p50:.1} ms, then clusters; target 50 ms, ratio {:.2})",
        map.len(),
        p50 / 50.0
    );
    Ok(serde_json::json!({
        "bench": "query", "voxels": map.len(), "input_dim": dim, "components": components,
        "field_build_ms": build_ms, "query_p50_ms": p50, "score_p50_ms": score_p50, "query_max_ms": timed.last(),
        "target_ms": 50.0, "threads": rayon::current_num_threads(),
    }))
}

/// Map memory over `minutes` at `fps` with a keyframe every `keyframe_every` frames:
/// the walking_halfsphere camera path, true depth, random 256-d features.
pub fn map_memory(
    minutes: f64,
    fps: f64,
    keyframe_every: usize,
    components: usize,
) -> Result<serde_json::Value> {
    let frames = (minutes * 60.0 * fps) as usize;
    let config = SimConfig {
        frames,
        fps,
        ..SimConfig::new(SceneName::WalkingHalfsphere)
    };
    let mut sim = Simulator::new(config)?;
    let (w, h) = (config.width, config.height);
    let (gw, gh) = (w / 8, h / 8);
    let k = sim.intrinsics().scaled(1.0 / 8.0);
    let mut map = VoxelMap::new(MapConfig::default(), components);
    let mut image = Image::new(w, h);
    let mut rng = rvipe_sim::rng::Rng::new(5);
    let mut peak = 0usize;
    let t = Instant::now();
    for index in (0..frames).step_by(keyframe_every.max(1)) {
        sim.render(index, &mut image);
        let disparity = (0..gw * gh)
            .map(|c| 1.0 / (image.depth_m[(c / gw * 8 + 4) * w + c % gw * 8 + 4] as f64).max(1e-3))
            .collect();
        let data = (0..gw * gh * components)
            .map(|_| rng.gaussian() as f32)
            .collect();
        map.fuse(
            &RetiredKeyframe {
                timestamp_s: index as f64 / fps,
                world_from_camera: sim.world_from_camera(index),
                grid_width: gw,
                disparity,
                colour: vec![[128; 3]; gw * gh],
                features: Some(Embeddings {
                    dim: components,
                    data,
                }),
                stability: vec![1.0; gw * gh],
                dynamic: None,
            },
            &k,
        )?;
        peak = peak.max(map.memory_bytes());
    }
    let mb = peak as f64 / (1024.0 * 1024.0);
    println!(
        "{minutes} min at {fps} FPS ({frames} frames, {} keyframes): {} voxels, map {mb:.1} MiB (target ≤ 1024 MiB, ratio {:.3}); fused in {:.1} s",
        map.fused_keyframes(),
        map.len(),
        mb / 1024.0,
        t.elapsed().as_secs_f64()
    );
    Ok(serde_json::json!({
        "bench": "map-memory", "minutes": minutes, "fps": fps, "frames": frames,
        "keyframes": map.fused_keyframes(), "voxels": map.len(), "peak_bytes": peak,
        "components": components, "target_bytes": 1u64 << 30,
    }))
}
